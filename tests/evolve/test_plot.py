"""The run folder's fitness plot: its ticks fixed to those matplotlib draws, the same
pixels as matplotlib's own tick placement."""

from __future__ import annotations

import numpy as np
import pytest


def _pixels(scale: str, lo: float, hi: float, fix: bool) -> tuple[np.ndarray, int]:
    pytest.importorskip("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from evolve.runner import _ticks_in_view

    fig = Figure(figsize=(4, 3))
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.linspace(0.0, 300.0, 60)
    y = np.geomspace(lo, hi, 60) if scale == "log" else np.linspace(lo, hi, 60)
    ax.plot(x, y, lw=1)
    ax.plot(x, y[::-1], lw=0.6, ls=":")
    ax.set_yscale(scale)
    ax.set_xlabel("generation")
    ax.set_ylabel("RMSAE [m]")
    fig.subplots_adjust(left=0.15, right=0.97, top=0.91, bottom=0.15)
    if fix:
        _ticks_in_view(ax)
    canvas.draw()
    ticks = len(ax.yaxis.get_majorticklocs()) + len(ax.yaxis.get_minorticklocs())
    return np.asarray(canvas.buffer_rgba()).copy(), ticks


@pytest.mark.parametrize("scale, lo, hi", [("log", 0.3, 25.0), ("log", 0.52, 0.9),
                                           ("log", 1e-4, 1e4), ("linear", -3.0, 310.0)])
def test_ticks_fixed_in_view_draw_the_same_pixels(scale, lo, hi):
    """Log axes over two decades, less than one (minor ticks labelled) and eight; linear."""
    ours, fixed = _pixels(scale, lo, hi, True)
    theirs, located = _pixels(scale, lo, hi, False)
    assert ours.shape == theirs.shape and np.array_equal(ours, theirs)
    assert fixed <= located
