"""Figures of a simulated flight (matplotlib, PNG with provenance)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def episode_figure(t: Any, h_ref: Any, h: Any, alt: Any, u: Any, metrics: dict[str, Any],
                   kind: str, path: Path) -> None:
    """Like the paper's Fig. 6: altitude and reference on top, motor commands below."""
    from nbcore.errors import require

    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import savefig

    fig, (ax, bx) = plt.subplots(2, 1, sharex=True, figsize=(8, 5),
                                 gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(t, alt, color="0.7", lw=0.6, label="radar (simulated)")
    ax.plot(t, h, color="tab:blue", lw=1.2, label=r"$h$")
    ax.step(t, h_ref, where="post", color="k", ls="--", lw=1, label=r"$h_{ref}$")
    ax.set_ylabel("altitude [m]")
    ax.set_title(f"{kind.upper()}: RMSAE {metrics['rmsae']:.3f} m", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    bx.step(t, u, where="post", color="tab:purple", lw=0.8)
    bx.set_ylabel("u [V]")
    bx.set_xlabel("time [s]")
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)
