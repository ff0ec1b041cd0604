"""The paper's figures that the demo sets its own beside (docs/REFERENCES.md#paper).

They are real flights; everything the demo measures is a simulation, and the report says so
next to every pair.
"""

from __future__ import annotations

#: The controllers of the paper, in the order every table lists them.
CONTROLLERS: tuple[str, ...] = ("snn", "ann", "pid")

#: RMSAE [m] of the authors' real flights over the evaluation waypoints.
PAPER_REAL_FLIGHT_RMSAE: dict[str, float] = {"pid": 0.29, "ann": 0.27, "snn": 0.27}
