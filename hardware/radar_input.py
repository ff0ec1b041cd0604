"""Radar frames -> altitude for the loop: any `radar.source` frame source, the radar issue's
pipeline (`radar.pipeline.AltitudePipeline`) and filter (`radar.filters.AltitudeFilter`).

`poll_until(deadline)` reads and processes every frame that arrives before the deadline (the
loop waits for its next tick inside it, so frames are handled as they come); `altitude_now(t)`
is what the controller may use at a tick: the filtered altitude and whether it is fresh, i.e.
the last valid detection is at most `stale_timeout` seconds old.
"""

from __future__ import annotations

import glob
import math
from collections.abc import Callable
from typing import Any

from hardware.config import BlimpConfig
from nbcore.errors import UserError


class RadarInput:
    def __init__(self, source: Any, pipeline: Any, filt: Any, clock: Any, *,
                 stale_timeout: float = 0.5) -> None:
        self.source, self.pipeline, self.filter, self.clock = source, pipeline, filt, clock
        self.stale_timeout = float(stale_timeout)
        self.altitude: float | None = None
        self.t_valid: float | None = None        # clock time of the last valid detection
        self.t_frame: float | None = None        # clock time of the last frame, any
        self.t_start = clock.now()
        self.frames = 0
        self.valid_frames = 0
        self.errors = 0                          # frames the pipeline could not process
        self.ended: str | None = None            # why the source ended, when it did
        self.last_reason = "none"                # of the last frame (radar.pipeline's)
        self.last_range_sd: float | None = None
        self.last_background = ""

    def poll_until(self, deadline: float, on_wake: Callable[[], None] | None = None) -> None:
        """Process frames until `deadline` (clock time); `on_wake` runs at every wake-up."""
        clock = self.clock
        while True:
            remaining = deadline - clock.now()
            if remaining <= 0:
                return
            if self.ended is not None:
                clock.sleep_until(deadline)
                return
            try:
                frame = self.source.read_frame(timeout=remaining)
            except UserError as exc:         # SourceEnded and its kinds: gone for good
                self.ended = str(exc) or exc.__class__.__name__
                self.altitude = None
                continue
            except Exception as exc:  # noqa: BLE001 - a read that raises (EIO, a driver's
                # SerialException) is a lost radar too: the loop lands blind, never crashes
                self.ended = f"read failed: {exc.__class__.__name__}: {exc}"
                self.altitude = None
                continue
            if on_wake is not None:
                on_wake()
            if frame is None:
                continue
            self.feed(frame.iq, clock.now())

    def silent_for(self, t: float) -> float:
        """Seconds since the last frame arrived (valid or not; since the start before one)."""
        return t - (self.t_frame if self.t_frame is not None else self.t_start)

    def feed(self, iq: Any, t: float) -> None:
        self.frames += 1
        self.t_frame = t
        try:
            det = self.pipeline.process(iq)
        except (UserError, ValueError, FloatingPointError):
            self.errors += 1
            self.last_reason, self.last_range_sd = "error", None
            rng, ok = math.nan, False
        else:
            # every invalid reason (uncertain, mismatch, warming_up, ...) is a missing reading
            rng, ok = det.range, bool(det.valid)
            self.last_reason = det.reason
            sd = getattr(det, "range_sd", math.nan)
            self.last_range_sd = float(sd) if math.isfinite(sd) else None
            self.last_background = getattr(det, "background", "")
        alt = self.filter.update(t, rng, ok)
        if ok:
            self.valid_frames += 1
            self.t_valid = t
        self.altitude = alt

    def altitude_now(self, t: float) -> tuple[float | None, bool]:
        """(altitude, fresh): fresh when the filter has an estimate and the last valid detection
        is at most stale_timeout old (the filter's gates reject outliers among valid ones)."""
        if self.altitude is None or self.t_valid is None:
            return self.altitude, False
        return self.altitude, (t - self.t_valid) <= self.stale_timeout + 1e-9

    def close(self) -> None:
        try:
            self.source.close()
        except Exception:  # noqa: BLE001,S110 - closing a broken device must not mask the cause
            pass


def build_pipeline(cfg: BlimpConfig, params: Any, background: Any = None) -> tuple[Any, Any]:
    """The radar issue's pipeline and filter with this blimp's settings; `background`: a
    calibration array or "self"/"none" (default: radar.calibration, else radar.background)."""
    from radar.filters import AltitudeFilter
    from radar.pipeline import AltitudePipeline, PipelineConfig

    r = cfg.radar
    if background is None:
        from radar.calibration import resolve_background

        # radar.calibration, when set, wins over radar.background (default "self")
        background = resolve_background(None if r.calibration else r.background,
                                        r.calibration, params)
    pcfg = PipelineConfig(refine=r.refine, gate=tuple(r.gate), pfa=r.pfa)
    flt = AltitudeFilter(r.filter, window=r.window, keep=r.keep, min_readings=r.min_readings,
                         max_climb_rate=r.max_climb_rate, margin=r.margin,
                         stale_timeout=r.filter_stale_timeout, gate=tuple(r.gate))
    return AltitudePipeline(params, pcfg, background), flt


def find_port(port: str) -> str:
    """`auto` -> the one /dev/serial/by-id/*IFX_CDC* device, else `port` itself."""
    if port != "auto":
        return port
    found = sorted(glob.glob("/dev/serial/by-id/*IFX_CDC*"))
    if not found:
        raise UserError("no Position2Go found (/dev/serial/by-id/*IFX_CDC*); plug it in or "
                        "set radar.port in blimp.toml / --radar PORT")
    if len(found) > 1:
        raise UserError(f"several Position2Go ports found ({', '.join(found)}); set radar.port")
    return found[0]


def open_device(cfg: BlimpConfig, port: str | None = None) -> Any:
    """The Position2Go adapter (radar.device) on `port`, its automatic trigger started."""
    from radar.device import Position2Go

    dev = Position2Go(find_port(port or cfg.radar.port))
    try:
        dev.start(cfg.radar.frame_period)
    except Exception:
        dev.close()
        raise
    return dev
