"""The paper's figures that the demo sets its own beside (docs/REFERENCES.md#paper).

They are real flights; everything the demo measures is a simulation, and the report says so
next to every pair.
"""

from __future__ import annotations

#: The controllers of the paper, in the order every table lists them.
CONTROLLERS: tuple[str, ...] = ("snn", "ann", "pid")

#: RMSAE [m] of the authors' real flights over the evaluation waypoints.
PAPER_REAL_FLIGHT_RMSAE: dict[str, float] = {"pid": 0.29, "ann": 0.27, "snn": 0.27}

#: Targets of issue 14 that the report checks for the default recipe beside the paper preset:
#: (claim, controller, kind of check, bound). "abs": RMSAE [m] in fly --sim <= bound;
#: "vs_pid": RMSAE <= bound x the PID's of the same recipe.
RECIPE_CLAIMS: tuple[tuple[str, str, str, float], ...] = (
    ("recipe SNN RMSAE in fly --sim <= 0.45 m", "snn", "abs", 0.45),
    ("recipe SNN RMSAE <= 1.10 x the recipe PID's (fly --sim)", "snn", "vs_pid", 1.10),
)
