"""Self-calibration: a running background of the static near-range clutter, from the flight.

The DC offset and the reflections of gondola and envelope are rigid with the radar: they keep
their phase from frame to frame. The floor's phase turns by 4 pi / lambda per metre (a full
turn per 6.25 mm at 24 GHz) with every motion of the blimp. So the mean of the frames over a
few seconds holds the clutter and (when the blimp moves) little of the floor: that mean is
the background the pipeline subtracts (`AltitudePipeline(background="self")`).

The running mean (per RX and sample, of the chirp mean of each frame):

    B <- (1 - a) B + a (xbar - F),    a = frame_period / tau     (tau: `tau`, 1.5 s)

normalised by the sum of the weights, so it is a mean from the first frame on. F is the floor
(and its multipath) as this frame's fit found it: the fit of the frame minus the background
once there is one (valid or not: a floor the fit has found is no clutter), the joint fit of
the frame alone while warming up when that reading is valid; otherwise 0 (the floor then
averages out by its own motion). Taking the floor out keeps the background from taking in
more of a floor it sees during a slow dwell, which would pull the floor's reading at the
next altitude, within a resolution cell (c/2B = 0.75 m), by up to 20 cm (issue 16, 0.3-0.8
m). What it cannot undo: the part of the floor learned while cold (no fit yet) that the floor
tones of later altitudes also span stays in (the fit takes it for floor, so what is learned
keeps it); it fades only as slowly as later floors, at other ranges, leave it unexplained.

- Warm-up: the background is used after `warm_frames` frames have gone into it (10: 1.5 s at
  150 ms). Before, and whenever it cannot help, the pipeline works without one (the joint fit
  of floor and near-range components), so a floor beyond about 0.8 m is measured from the
  first frame on; a lower one reads "warming_up" or "no_detection" (invalid) until then. The
  on-board loop starts in its "wait" mode (motors off until `resume_valid` valid readings in
  a row), so warm-up is never a stale radar in flight (tests/hardware/test_fly_sim.py).
  While cold and with no floor fitted, it learns only from frames whose chirp mean changed
  far above noise over `motion_lag` frames (`motion_ratio`, `motion_share`): the floor moved.
- Still hover: a blimp that hovers still (bob under ~1 mm) shows a floor that keeps its phase
  too, and then a floor fitted slightly off would be learned as a fixed "correction" that
  keeps the next readings off by as much. So the background learns only while the floor
  moves: the clutter is rigid, so the change of the chirp mean over `motion_lag` (5) frames
  (and over one, whichever is larger) is the floor's (and noise's); when it is less than
  `motion_floor` (0.3) of twice the fitted floor's energy (a phase turn of under 46 degrees,
  about 0.8 mm of motion, in 0.75 s) the background holds what it had (state "frozen").
  This test needs no background, so a background that is wrong cannot keep itself from
  being corrected (the fitted amplitude of a floor seen through a wrong background keeps
  the wrong part's phase: a coherence of it reads "still" for ever). A held background stays
  right for as long as the hover lasts. Without a floor fitted in the last `hold_frames` (10)
  frames a warm background holds too (a floor that is not measured cannot be told from
  clutter, so nothing is learned that might be floor).
- Reset: the background must explain the near-range cells. When the frame minus the
  background, after the floor's fit, leaves more than `reset_db` (10 dB) above noise in the
  near-range subspace (0..near_range, `radar.pipeline`) for `reset_frames` (5) frames in a
  row, it is forgotten and learned again (state "cold"): the gondola was touched, the radar
  re-mounted. The blimp's own motion never resets it (the floor is fitted out first). Until
  then such frames read "mismatch".

States (the `background` column): "cold" (warming up), "learning", "frozen".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from nbcore.errors import UserError
from radar.frames import RadarParams


@dataclass(frozen=True)
class BackgroundConfig:
    tau: float = 1.5               # s, time constant of the running mean
    warm_frames: int = 10          # frames learned before the background is used
    motion_floor: float = 0.3      # floor change over motion_lag frames, re 2x its energy,
    #                                below which the floor is still: hold (1 - cos 46 deg)
    hold_frames: int = 10          # valid readings this recent decide; older: the change test
    motion_lag: int = 5            # frames between the two chirp means the change test compares
    motion_ratio: float = 3.0      # their difference re its noise that shows motion ...
    motion_share: float = 0.5      # ... and re the near-range energy (but DC) of the frame
    reset_db: float = 10.0         # near-range residual re noise: not explained any more
    reset_frames: int = 5          # consecutive frames above reset_db before a reset


class SelfBackground:
    """The running background of one radar (rx, samples); `observe` after every frame."""

    def __init__(self, params: RadarParams, config: BackgroundConfig | None = None) -> None:
        cfg = config or BackgroundConfig()
        if not (cfg.tau > 0 and cfg.warm_frames >= 1 and
                cfg.motion_floor > 0 and cfg.reset_frames >= 1 and
                cfg.hold_frames >= 1 and cfg.motion_ratio > 1 and cfg.motion_lag >= 1):
            raise UserError("background: tau and motion_floor must be > 0, warm_frames, "
                            "reset_frames, hold_frames and motion_lag >= 1, motion_ratio > 1")
        self.params, self.config = params, cfg
        self.alpha = min(params.frame_period / cfg.tau, 1.0)
        self.resets = 0              # resets by the near-range residual, in total
        self.reset()
        self.resets = 0

    def reset(self) -> None:
        p = self.params
        self._sum = np.zeros((p.n_rx, p.n_samples), complex)
        self._weight = 0.0
        self._since_valid = 1 << 30
        self._over = 0
        self._prev: deque[np.ndarray] = deque(maxlen=self.config.motion_lag)
        self.change = math.nan       # the last frame-to-frame change re its noise
        self.floor_change = math.nan  # and re twice the fitted floor's energy
        self.moved = False           # the last change test: the chirp mean changed far above
        #                              noise and by a good part of its near-range energy
        self.learned = 0
        self.state = "cold"
        self.resets += 1

    @property
    def usable(self) -> bool:
        return self.learned >= self.config.warm_frames

    @property
    def value(self) -> np.ndarray:
        """The background (rx, samples), complex128 (zeros before the first frame)."""
        return self._sum / self._weight if self._weight > 0 else self._sum

    def observe(self, iq: np.ndarray, *, noise_var: float, floor_model: Any = None,
                near_excess_db: float = math.nan, near_energy: float = math.inf,
                xbar: np.ndarray | None = None) -> None:
        """Learn from frame `iq` (rx, chirps, samples) whose complex noise variance per
        sample is `noise_var`.

        `floor_model` (rx, samples): the floor (and its multipath) in the chirp mean as this
        frame's fit found it (taken out before learning; its energy is what the motion test
        compares the frame's change with); `near_excess_db`: the reset statistic of the
        frame minus this background (NaN: not computed); `near_energy`: the energy of the
        chirp mean in the near-range subspace but DC, noise removed; `xbar`: the chirp mean
        `iq.mean(axis=1)` when the caller has it already."""
        cfg, p = self.config, self.params
        if self.usable and math.isfinite(near_excess_db):
            self._over = self._over + 1 if near_excess_db > cfg.reset_db else 0
            if self._over >= cfg.reset_frames:
                self.reset()
                return
        xbar = iq.mean(axis=1) if xbar is None else xbar
        moved = self.moved = False
        floor_moved: bool | None = None
        if len(self._prev) == cfg.motion_lag and noise_var > 0:
            d = xbar - self._prev[0]
            expect = 2 * noise_var / p.n_chirps * d.size
            e = _energy(d)
            self.change = e / expect
            # a floor that moved by a good part of a wavelength changed by a good part of
            # itself, and it is no more than the near-range energy (a floor in view there)
            moved = self.change > cfg.motion_ratio and \
                e - expect >= cfg.motion_share * near_energy
            self.moved = moved
            if floor_model is not None:
                # the clutter is rigid: what changed is the floor (and noise). A floor
                # whose phase turned by phi changed by 2 (1 - cos phi) of its energy; over
                # one frame as well, so that a steady climb whose turn over motion_lag
                # frames is a whole number of turns is no still floor
                e1 = _energy(xbar - self._prev[-1])
                e_floor = _energy(np.asarray(floor_model))
                self.floor_change = (max(e, e1) - expect) / (2 * e_floor) if e_floor > 0 \
                    else math.nan
                floor_moved = self.floor_change >= cfg.motion_floor
        self._prev.append(xbar)
        self._since_valid = 0 if floor_model is not None else self._since_valid + 1
        if floor_moved is not None:
            moving = floor_moved
        elif self._since_valid < cfg.hold_frames:
            moving = False       # a floor measured lately, not now: nothing to tell it by
        else:
            # no floor seen lately: a warm background holds; a cold one learns only on
            # a change of the chirp mean far above noise (the floor moves)
            moving = not self.usable and moved
        if not moving:
            if self.usable:
                self.state = "frozen"
            return
        if floor_model is not None:
            xbar = xbar - floor_model
        a = self.alpha
        self._sum = (1 - a) * self._sum + a * xbar
        self._weight = (1 - a) * self._weight + a
        self.learned += 1
        self.state = "learning" if self.usable else "cold"


def _energy(x: np.ndarray) -> float:
    """sum |x|^2 of a complex array."""
    return float(np.vdot(x, x).real)
