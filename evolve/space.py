"""What CMA-ES searches (`--space`): the genome itself, or the gains of the run's template.

    genome  every gene of the layout, normalized to its SPEC search domain (`snnir.genome`)
    gains   the few gains of the `--template` SNN (`snnir.templates.GAINS`: kp, lead gain,
            slow decay, ki), normalized to their boxes; each candidate is the template built
            with its gains, so the search keeps the template's structure (thresholds, trace
            pairs, integrators) and tunes the control law in the flight world

Why the gains: a search over the genome from a template moves the boundary genes the template
is built on (tau_v = 0, alpha_v = 1, W in {0, 1}) off their values at its first step, and on
every seed measured it flew worse than its start (BENCHMARKS.md, "Control ablation"); four
gains are a space CMA-ES searches in a few hundred evaluations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

SPACES = ("genome", "gains")


@dataclass(frozen=True)
class GenomeSpace:
    """The layout's genes in [0, 1] (the boundary transform of `evolve.cmaes.to_domain`)."""

    layout: Any

    @property
    def size(self) -> int:
        return int(self.layout.size)

    def decode(self, x: np.ndarray) -> np.ndarray:
        from evolve.cmaes import to_domain

        return to_domain(x, self.layout.low, self.layout.high)

    def encode(self, genome: np.ndarray) -> np.ndarray:
        from evolve.cmaes import from_domain

        return from_domain(genome, self.layout.low, self.layout.high)

    def describe(self, x: np.ndarray) -> dict[str, Any] | None:
        return None


@dataclass(frozen=True)
class GainSpace:
    """The gains of template `kind` on the layout's encoder and H, in their boxes."""

    layout: Any
    kind: str

    @property
    def names(self) -> tuple[str, ...]:
        from snnir.templates import GAINS

        return tuple(GAINS[self.kind])

    @property
    def size(self) -> int:
        return len(self.names)

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        from snnir.templates import GAINS

        box = GAINS[self.kind]
        return (np.array([box[n][0] for n in self.names]),
                np.array([box[n][1] for n in self.names]))

    def gains(self, x: np.ndarray) -> dict[str, float]:
        from evolve.cmaes import to_domain

        low, high = self._box()
        return dict(zip(self.names, (float(v) for v in to_domain(np.asarray(x), low, high))))

    def decode(self, x: np.ndarray) -> np.ndarray:
        from snnir.genome import to_genome
        from snnir.templates import from_gains

        lay = self.layout
        rows = [np.clip(to_genome(from_gains(self.kind, lay.edges, lay.hidden[0],
                                             self.gains(xi), u_max=lay.u_max, dt=lay.dt)),
                        lay.low, lay.high) for xi in np.atleast_2d(x)]
        out = np.vstack(rows)
        return out if np.ndim(x) == 2 else out[0]

    def encode_gains(self, gains: dict[str, float]) -> np.ndarray:
        from evolve.cmaes import from_domain
        from snnir.templates import DEFAULTS

        low, high = self._box()
        g = {**DEFAULTS[self.kind], **gains}
        return from_domain(np.array([g[n] for n in self.names]), low, high)

    def describe(self, x: np.ndarray) -> dict[str, Any] | None:
        return {"kind": self.kind, "gains": self.gains(x)}


def space_of(config: Any, layout: Any) -> GenomeSpace | GainSpace:
    """The space `config.space` names on `layout`."""
    if config.space == "gains":
        return GainSpace(layout, config.template)
    return GenomeSpace(layout)


__all__ = ["SPACES", "GainSpace", "GenomeSpace", "space_of"]
