"""The safety supervisor: decides each tick whether the controller flies or an override does.

Modes (the `# event` lines of the flight log name them):

    wait      before the first run of valid readings: motors off
    fly       the controller's command
    zero      radar invalid or stale (no accepted reading for stale_timeout): motors at zero
    descent   after zero_s of zero: a slow descent (descent_u, just past the dead zone)
    off       after descent_s of descent: motors off until the radar comes back
    envelope  altitude outside the safe envelope: a bounded command (envelope_u) back into it

From zero, descent, off and wait, the controller resumes (reset) only after `resume_valid`
consecutive ticks with a fresh altitude inside the envelope. Pure logic, no I/O: the loop
feeds it `update(t, altitude, fresh)` and applies what it returns.
"""

from __future__ import annotations

from hardware.config import SafetyConfig

MODES = ("wait", "fly", "zero", "descent", "off", "envelope")


class Supervisor:
    def __init__(self, cfg: SafetyConfig | None = None) -> None:
        self.cfg = cfg or SafetyConfig()
        self.mode = "wait"
        self.t_fault: float | None = None
        self.valid_run = 0
        self.resumed = False          # True for the tick the controller (re)starts
        self.events: list[tuple[float, str]] = []
        self.faults = 0
        self.envelope_ticks = 0

    def _set(self, t: float, mode: str, why: str) -> None:
        if mode != self.mode:
            self.events.append((t, f"mode {self.mode} -> {mode}: {why}"))
            self.mode = mode

    def update(self, t: float, altitude: float | None, fresh: bool) -> float | None:
        """The override command [V] for this tick, or None: the controller flies."""
        c = self.cfg
        lo, hi = c.envelope
        self.resumed = False
        ok = fresh and altitude is not None
        if not ok:
            self.valid_run = 0
            if self.mode in ("fly", "envelope"):
                self.faults += 1
                self.t_fault = t
                self._set(t, "zero", f"radar invalid or stale for more than "
                          f"{c.stale_timeout:g} s")
            if self.mode == "zero" and self.t_fault is not None and \
                    t - self.t_fault >= c.zero_s - 1e-9:
                self._set(t, "descent", f"no radar for {t - self.t_fault:.1f} s: slow descent "
                          f"at {c.descent_u:g} V")
            if self.mode == "descent" and self.t_fault is not None and \
                    t - self.t_fault >= c.zero_s + c.descent_s - 1e-9:
                self._set(t, "off", "descent time over: motors off")
            return c.descent_u if self.mode == "descent" else 0.0
        assert altitude is not None
        inside = lo <= altitude <= hi
        if self.mode in ("wait", "zero", "descent", "off"):
            self.valid_run += 1
            if self.valid_run < c.resume_valid:
                return c.descent_u if self.mode == "descent" else 0.0
            self.resumed = True
            self._set(t, "fly", f"{self.valid_run} valid readings in a row")
        if not inside:
            if self.mode != "envelope":
                self.envelope_ticks = 0
                self._set(t, "envelope", f"altitude {altitude:.2f} m outside "
                          f"{lo:g}..{hi:g} m: bounded command back")
            self.envelope_ticks += 1
            return c.envelope_u if altitude < lo else -c.envelope_u
        if self.mode == "envelope":
            self.resumed = True
            self._set(t, "fly", f"altitude {altitude:.2f} m back inside the envelope")
        return None

    def take_events(self) -> list[tuple[float, str]]:
        ev, self.events = self.events, []
        return ev
