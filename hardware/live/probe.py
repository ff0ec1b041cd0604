"""What the loop hands the ground station each tick, and how it becomes JSON.

`FlightTelemetry.step` runs in the loop's thread, once a tick: it gathers scalars and
references to arrays the loop made anyway (the controller's spikes and state, the radar's last
power map) into a dict and publishes it; it never raises into the loop. `FlightTelemetry.expand`
runs in the hub's pump thread and does the rest: arrays to lists, the ANN's activations
(recomputed from the error: the ANN has no state), the radar's range profile and threshold.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from hardware.live.hub import Plain

CONTROLS_FLY = ("setpoint", "schedule", "land", "stop")


def plain_array(a: Any, nd: int) -> Plain:
    """An array as a JSON list, rounded to `nd` decimals, non-finite values as null (short
    ones element by element: cheaper than numpy's per-call overhead)."""
    a = np.asarray(a, dtype=np.float64).ravel()
    if a.size > 16:
        r = np.round(a, nd).tolist()
        if np.isfinite(a).all():
            return Plain(r)
    else:
        r = a.tolist()
    return Plain([round(x, nd) if x - x == 0 else None for x in r])


class ControllerProbe:
    """The internals of a controller after a step: SNN spikes, traces and voltages (both
    backends' `last_spikes` and `get_state`), PID's P, I and D terms, ANN's activations."""

    def __init__(self, net: Any) -> None:
        self.kind = net.kind
        self._e_prev: float | None = None
        if self.kind == "snn":
            self.units = int(net.nodes[1].n_out)
        elif self.kind == "pid":
            pid = net.nodes[0]
            self.kp, self.kd, self.dt = float(pid.kp), float(pid.kd), float(net.dt)
            self.units = 3
        else:
            from snnir.reference import ann_params

            self._ann = ann_params([net])
            self.units = sum(int(layer.weights.shape[0]) for layer in net.nodes[:-1])

    def meta(self) -> dict[str, Any]:
        names = {"pid": ["p", "i", "d"]}.get(self.kind, [str(i) for i in range(self.units)])
        return {"kind": self.kind, "units": names}

    def capture(self, ctrl: Any, error: float | None, stepped: bool,
                reset: bool) -> dict[str, Any]:
        """The loop's side: cheap reads only (the arrays are the controller's fresh copies)."""
        out: dict[str, Any] = {"stepped": stepped, "error": error if stepped else None}
        if not stepped:
            self._e_prev = None
            return out
        if self.kind == "snn":
            out["spikes"] = ctrl.last_spikes
            state = ctrl.get_state()
            out["trace"], out["v"] = state.get("x"), state.get("v")
        elif self.kind == "pid":
            e = float(error)  # type: ignore[arg-type]
            prev = e if (reset or self._e_prev is None) else self._e_prev
            state = ctrl.get_state()
            out["p"] = self.kp * e
            out["i"] = float(state["integral"][0])
            out["d"] = self.kd * (e - prev) / self.dt
            self._e_prev = e
        return out

    def expand(self, c: dict[str, Any]) -> dict[str, Any]:
        """The pump's side: lists for JSON, the ANN's activations."""
        if not c.get("stepped"):
            return c
        if self.kind == "snn":
            spikes = c.get("spikes")
            c["spikes"] = None if spikes is None else \
                Plain(np.asarray(spikes, dtype=np.int8).tolist())
            for k in ("trace", "v"):
                if c.get(k) is not None:
                    c[k] = plain_array(c[k], 5)
        elif self.kind == "ann":
            from snnir.reference import ann_hidden

            layers = ann_hidden(self._ann, np.array([float(c["error"])]))
            c["hidden"] = plain_array(np.concatenate([layer[0] for layer in layers]), 5)
        return c


class PipelineTap:
    """The radar pipeline, remembering its last detection and power map for the page. Stands
    in for the pipeline in `hardware.radar_input.RadarInput` (same `process`)."""

    def __init__(self, pipeline: Any) -> None:
        self.inner = pipeline
        self.frames = 0
        self._last: tuple[int, Any, Any, Any] = (0, None, None, None)
        self._taken = 0

    def process(self, iq: Any) -> Any:
        self.frames += 1
        det = None
        try:
            det = self.inner.process(iq)
            return det
        finally:
            self._last = (self.frames, det, getattr(self.inner, "last_map", None),
                          getattr(self.inner, "last_noise", None))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def meta(self) -> dict[str, Any]:
        gate = getattr(getattr(self.inner, "config", None), "gate", None)
        return {"bin_m": getattr(self.inner, "bin_m", None),
                "bins": getattr(self.inner, "k_keep", None),
                "gate": list(gate) if gate is not None else None}

    def take(self) -> dict[str, Any] | None:
        """The loop's side: the last frame's detection, and its power map once."""
        frame, det, pm, noise = self._last
        if frame == 0:
            return None
        out: dict[str, Any] = {"frame": frame}
        if det is None:
            out.update(valid=False, reason="error", range=None)
        else:
            out.update(valid=bool(det.valid), reason=det.reason, range=det.range,
                       snr_db=det.snr_db, velocity=det.velocity)
        if frame != self._taken and pm is not None:
            out["map"], out["noise"] = pm, noise
            self._taken = frame
        return out

    def expand(self, r: dict[str, Any] | None) -> dict[str, Any] | None:
        """The pump's side: the power map -> the range profile and the CFAR threshold."""
        if r is None or "map" not in r:
            return r
        pm, noise = r.pop("map"), r.pop("noise", None)
        prof = self.inner.range_profile(pm, noise)
        if prof is not None:      # whole dB: plenty for the plot, and cheap to encode
            r["profile_db"] = Plain(np.rint(prof["power_db"]).astype(np.int64).tolist())
            r["threshold_db"] = round(float(prof["threshold_db"]), 1)
        return r


class FlightTelemetry:
    """The loop's `telemetry`: one `step` a tick; `event` and `end` from the log's tee."""

    MAX_ERRORS = 20

    def __init__(self, hub: Any, probe: ControllerProbe | None, tap: PipelineTap | None) -> None:
        self.hub, self.probe, self.tap = hub, probe, tap
        self.errors = 0

    def step(self, loop: Any, cmd: Any, *, h_true: float | None, fresh: bool, stepped: bool,
             lateness: float, period: float | None) -> None:
        if self.errors >= self.MAX_ERRORS:
            return
        try:
            ref = "landing" if loop.landing is not None else \
                "setpoint" if loop.setpoint is not None else "schedule"
            rec: dict[str, Any] = {
                "type": "step", "t": loop.t, "wall": time.time(), "h_ref": loop.h_ref,
                "h_true": h_true, "altitude": loop.altitude, "valid": bool(fresh),
                "u": cmd.u, "servo_deg": cmd.servo_deg, "duty": cmd.duty[0],
                "mode": loop.supervisor.mode, "reference": ref,
                "lateness_ms": 1e3 * lateness,
                "period_ms": None if period is None else 1e3 * period,
                "ticks": loop.ticks, "deadline_misses": loop.misses, "skipped": loop.skipped,
                "battery_v": None,
            }
            if self.probe is not None:
                error = loop.h_ref - loop.altitude if stepped and loop.altitude is not None \
                    else None
                rec["controller"] = self.probe.capture(loop.controller, error, stepped,
                                                       loop.supervisor.resumed)
            if self.tap is not None:
                rec["radar"] = self.tap.take()
            self.hub.publish(rec)
        except Exception as exc:  # noqa: BLE001 - the ground station never stops a flight
            self._failed(exc)

    def teleop_step(self, t: float, cmd: Any, altitude: float | None, fresh: bool,
                    h_true: float | None, lateness: float) -> None:
        """teleop's tick: the operator's u, the radar, no controller."""
        if self.errors >= self.MAX_ERRORS:
            return
        try:
            self.hub.publish({
                "type": "step", "t": t, "wall": time.time(), "h_ref": None, "h_true": h_true,
                "altitude": altitude if fresh else None, "valid": bool(fresh), "u": cmd.u,
                "servo_deg": cmd.servo_deg, "duty": cmd.duty[0], "mode": "teleop",
                "reference": None, "lateness_ms": 1e3 * lateness, "battery_v": None,
                "radar": self.tap.take() if self.tap is not None else None})
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)

    def event(self, t: float, text: str) -> None:
        try:
            self.hub.event(t, text)
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)

    def end(self, summary: dict[str, Any]) -> None:
        try:
            self.hub.end(summary)
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)

    def _failed(self, exc: Exception) -> None:
        self.errors += 1
        if self.errors == 1:
            print(f"neuroblimp: warning: ground station telemetry failed ({exc}); the flight "
                  "goes on", file=sys.stderr)

    def expand(self, rec: dict[str, Any]) -> dict[str, Any]:
        if self.probe is not None and rec.get("controller") is not None:
            rec["controller"] = self.probe.expand(rec["controller"])
        if self.tap is not None and rec.get("radar") is not None:
            rec["radar"] = self.tap.expand(rec["radar"])
        return rec


class TeeLog:
    """The flight log, with its events and summary copied to the ground station."""

    def __init__(self, log: Any, telemetry: FlightTelemetry) -> None:
        self._log, self._telemetry = log, telemetry

    def event(self, t: float, text: str) -> None:
        self._log.event(t, text)
        self._telemetry.event(t, text)

    def summary(self, info: dict[str, Any]) -> None:
        self._log.summary(info)
        self._telemetry.end(info)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._log, name)
