"""Closed-loop simulation: SPEC's episode with any controller, plus sensor and actuator models.

    e_k = h_ref[k] - reading_k          reading_k = sensor(h_k)        (SPEC: h_k + n_k)
    u_k = controller.step(e_k)
    v_k = actuator(u_k)                                                 (SPEC: v_k = u_k)
    h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 v_k + n2 v_{k-1}

With no sensor and no actuator model, `simulate` is `snnir.episode.run_episodes` step for step
(the tests compare them bit for bit); the plant is in deviations with h_0 = 0, as SPEC has it.

`BlimpSimulator` is the other use: hardware-in-the-loop, where the on-board runtime's
`fly --sim` holds each command u for its control period while a fine model (default the
authors' 30 Hz model) runs underneath.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from blimp.actuator import ActuatorConfig, ActuatorModel
from blimp.model import Plant, authors_30hz
from blimp.sensor import SensorConfig, SensorModel
from nbcore.errors import UserError
from snnir.paper import PAPER_HOLD_S, PAPER_WAYPOINTS


def training_schedule(seed: int, *, dt: float = 0.2, n_setpoints: int = 10,
                      hold_s: float = 15.0, low: float = 0.0, high: float = 3.0,
                      n_episodes: int = 1) -> np.ndarray:
    """The paper's training schedule (SPEC's `training_references`): (n_episodes, T)."""
    from snnir.episode import training_references

    return training_references(seed, n_setpoints=n_setpoints, hold_s=hold_s, dt=dt, low=low,
                               high=high, n_episodes=n_episodes)


def waypoint_schedule(waypoints: Any = PAPER_WAYPOINTS, hold_s: float = PAPER_HOLD_S,
                      dt: float = 0.2) -> np.ndarray:
    """Each waypoint held `hold_s` seconds, as one episode: (1, T)."""
    from snnir.episode import waypoint_references

    w = np.asarray(waypoints, dtype=np.float64).ravel()
    if w.size == 0 or not np.all(np.isfinite(w)):
        raise UserError("waypoints must be one or more finite numbers")
    if not hold_s > 0 or round(hold_s / dt) < 1:
        raise UserError(f"hold must be at least one step ({dt} s), got {hold_s}")
    return waypoint_references(w, hold_s, dt)


def parse_waypoints(text: str) -> tuple[float, ...]:
    """'3,2,1,2.5,1.5' -> (3.0, 2.0, 1.0, 2.5, 1.5), with a one-line error."""
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(f"--waypoints must be comma-separated numbers, got {text!r}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise UserError(f"--waypoints must be comma-separated finite numbers, got {text!r}")
    return vals


def check_dt(net: Any, plant: Plant, where: str | None = None) -> None:
    if abs(net.dt - plant.dt) > 1e-12:
        raise UserError(f"the network's dt ({net.dt:g} s) differs from the plant's "
                        f"({plant.dt:g} s); resample the plant or use a network of this rate",
                        where=where)


def simulate(controller: Any, plant: Plant, references: Any, noise_std: float = 0.0,
             seed: int = 0, *, sensor: SensorConfig | None = None,
             actuator: ActuatorConfig | None = None) -> dict[str, np.ndarray]:
    """Closed-loop episodes (controller reset before each): returns `rmsae` (R,) and (R, T)
    arrays `h_ref`, `h` (true), `altitude` (what the controller saw), `u` (controller output)
    and `u_applied` (what reached the plant), and `diverged_step` (R,): the first step whose
    squared error is not finite, where the episode stopped (SPEC section 5: RMSAE +inf, the
    rest NaN), or -1.

    `sensor` replaces `noise_std` when given (its own noise_std counts)."""
    from snnir.episode import as_references

    if not (hasattr(controller, "reset") and hasattr(controller, "step")):
        raise TypeError("a controller needs reset() and step(error): compile the network "
                        "first (backends.registry.compile)")
    ctrl = controller
    lin = plant.linear()                     # volts, SPEC's order of operations
    refs = as_references(references)
    n_ep, n_steps = refs.shape
    scfg = sensor if sensor is not None else SensorConfig(noise_std=noise_std)
    sens = SensorModel(scfg, seed)
    noise = sens.noise(n_ep, n_steps)
    act = ActuatorModel(actuator) if actuator is not None else None
    out = {k: np.full((n_ep, n_steps), np.nan) for k in ("h", "altitude", "u", "u_applied")}
    rms = np.empty(n_ep)
    diverged = np.full(n_ep, -1, dtype=np.int64)
    for r in range(n_ep):
        ctrl.reset()
        sens.reset(r)
        if act is not None:
            act.reset()
        h = h_prev = v_prev = 0.0
        sq = 0.0
        for k in range(n_steps):
            d = float(refs[r, k]) - h      # a Python float: overflow is inf, silently
            if not math.isfinite(sq + d * d):
                # SPEC section 5: the episode diverged; the controller is never stepped on a
                # non-finite error, the rest of the episode stays NaN, the RMSAE is +inf
                diverged[r] = k
                break
            sq = sq + d * d
            measured = sens.measure(h, noise[r, k])
            u = float(ctrl.step(refs[r, k] - measured))
            v = act.step(u, plant.dt) if act is not None else u
            out["h"][r, k] = h
            out["altitude"][r, k] = measured
            out["u"][r, k] = u
            out["u_applied"][r, k] = v
            h, h_prev = lin.step(h, h_prev, v, v_prev), h
            v_prev = v
        rms[r] = np.sqrt(sq / n_steps) if diverged[r] < 0 else np.inf
    out["rmsae"] = rms
    out["diverged_step"] = diverged
    out["h_ref"] = refs.copy()
    return out


class BlimpSimulator:
    """A blimp for hardware-in-the-loop: a fine plant stepped every `plant.dt` with the
    command held (zero-order hold) between control ticks.

        sim = BlimpSimulator()            # the authors' 30 Hz model, input in volts
        h = sim.advance(u, 0.2)           # hold u for 0.2 s; returns the true altitude [m]

    The altitude is `h0 + x` with x the model's deviation (h0 defaults to the plant's
    operating point). `actuator` adds the dead zone, quantization and servo travel at the
    fine rate. Time that is not a whole number of fine steps carries over to the next call,
    so any control period works. Needs only numpy unless `dt` asks for a resampled plant."""

    def __init__(self, plant: Plant | None = None, *, dt: float | None = None,
                 h0: float | None = None, actuator: ActuatorConfig | None = None) -> None:
        plant = authors_30hz("V") if plant is None else plant.in_volts()
        if dt is not None and abs(dt - plant.dt) > 1e-15:
            plant = plant.resample(dt)
        self.plant = plant
        self.h0 = plant.operating_point if h0 is None else float(h0)
        self.actuator = ActuatorModel(actuator) if actuator is not None else None
        self.reset()

    def reset(self, h0: float | None = None) -> None:
        if h0 is not None:
            self.h0 = float(h0)
        self.t = 0.0
        self._x = self._x_prev = self._v_prev = 0.0
        self._steps = 0
        self._pending = 0.0
        self.u_applied = 0.0
        if self.actuator is not None:
            self.actuator.reset()

    @property
    def altitude(self) -> float:
        """True altitude now [m]."""
        return self.h0 + self._x

    def advance(self, u: float, seconds: float) -> float:
        """Hold u [V] for `seconds`; returns the true altitude at the end."""
        if not seconds >= 0 or not math.isfinite(seconds):
            raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
        u = float(u)
        if not math.isfinite(u):
            raise ValueError(f"u must be finite, got {u!r}")
        dt = self.plant.dt
        self._pending += seconds
        n = int(math.floor(self._pending / dt + 1e-9))
        self._pending = max(0.0, self._pending - n * dt)
        p = self.plant
        for _ in range(n):
            v = self.actuator.step(u, dt) if self.actuator is not None else u
            self._x, self._x_prev = p.step(self._x, self._x_prev, v, self._v_prev), self._x
            self._v_prev = v
            self.u_applied = v
            self._steps += 1
        self.t = self._steps * dt + self._pending
        return self.altitude
