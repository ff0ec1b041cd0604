"""The controller protocol every executor follows, and its shared bookkeeping.

    reset()                 state back to zero
    step(error) -> u        one control step (NaN or Inf error raises ValueError)
    run(errors) -> u[T]     many steps
    run_record(errors)      {"u": (T,), and for an SNN "spikes": (T, H) booleans}
    counters() -> dict      SPEC's op counters, summed since the last reset
    step_counters() -> dict the op counters of the last step
    latency                 steps between an error and the u it produces (0 unless pipelined)

`StepController` gives the Python executors (reference, fixed reference, torch, NIR) all but
`reset` and `step`: a subclass's `step` calls `check_error`, computes u, and reports the step's
counts with `count()` and its spikes in `last_spikes`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: SPEC.md's op counters, in the order reports list them.
COUNTERS: tuple[str, ...] = (
    "steps", "input_spikes", "synaptic_events", "neuron_updates", "spikes",
    "float_add", "float_mul", "int_add", "int_mul", "int_shift", "compare",
    "transcendental", "mem_reads",
)


def check_error(error: Any) -> float:
    e = float(error)
    if not np.isfinite(e):
        raise ValueError(f"error must be finite, got {e!r}")
    return e


class StepController:
    """run / run_record / counters / step_counters on top of a subclass's reset and step."""

    latency = 0
    last_spikes: np.ndarray | None = None

    def reset_counters(self) -> None:
        self._total = dict.fromkeys(COUNTERS, 0)
        self._last = dict.fromkeys(COUNTERS, 0)
        self.last_spikes = None

    def count(self, counts: dict[str, int]) -> None:
        self._last = counts
        for k, v in counts.items():
            self._total[k] += v

    def step(self, error: float) -> float:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def run(self, errors: Any) -> np.ndarray:
        e = np.asarray(errors, dtype=np.float64).ravel()
        bad = ~np.isfinite(e)
        if bad.any():
            raise ValueError(f"error must be finite, got {e[bad][0]!r}")
        return np.array([self.step(x) for x in e])

    def run_record(self, errors: Any) -> dict[str, np.ndarray]:
        """u per step, and for an SNN the hidden spikes per step (T, H) as booleans."""
        us, spikes = [], []
        for e in np.asarray(errors, dtype=np.float64).ravel():
            us.append(self.step(e))
            if self.last_spikes is not None:
                spikes.append(self.last_spikes)
        out = {"u": np.array(us)}
        if spikes:
            out["spikes"] = np.array(spikes, dtype=bool).reshape(len(us), -1)
        return out

    def counters(self) -> dict[str, int]:
        return dict(self._total)

    def step_counters(self) -> dict[str, int]:
        return dict(self._last)
