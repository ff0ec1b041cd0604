"""The paper's protocol as constants: topology, encoder edges, schedules, scales.

Defined once here, and imported wherever a default means "the paper's" (the IR builders, the
genome layouts, the evaluators, the CLIs). Plain Python, no numpy: the command line reads
these for its `--help` defaults without importing numpy (it matters on a Pi Zero).
"""

from __future__ import annotations

#: Encoder edges of the 10-input position code: ]-inf, -0.4[, eight 0.1 m bins, [0.4, inf[.
#: Explicit float64 literals (SPEC section 9: -0.3 is not -0.4 + 0.1).
PAPER_EDGES: tuple[float, ...] = (-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4)

#: Hidden sizes: the SNN's H (10-5-1) and the ANN's hidden widths (1-3-2-1).
SNN_HIDDEN = 5
ANN_HIDDEN: tuple[int, ...] = (3, 2)

U_MAX = 3.3   # V, full-scale motor command
DT = 0.2      # s, the 5 Hz control loop

#: Training schedule: set-points drawn uniformly in SETPOINT_RANGE [m], each held HOLD_S s.
TRAIN_SETPOINTS = 10
TRAIN_HOLD_S = 15.0
SETPOINT_RANGE: tuple[float, float] = (0.0, 3.0)

#: Evaluation schedule: these waypoints [m], each held PAPER_HOLD_S seconds.
PAPER_WAYPOINTS: tuple[float, ...] = (3.0, 2.0, 1.0, 2.5, 1.5)
PAPER_HOLD_S = 60.0


def waypoints_text(waypoints: tuple[float, ...] = PAPER_WAYPOINTS) -> str:
    """'3,2,1,2.5,1.5': the form `--waypoints` takes."""
    return ",".join(f"{w:g}" for w in waypoints)
