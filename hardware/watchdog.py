"""The out-of-process watchdog: a dead or frozen loop must not leave the motors running.

pigpiod keeps the last PWM after the process that set it dies, so the loop cannot protect
against its own death. `fly` starts this watchdog as a separate process (`python -m
hardware.watchdog`) before it drives anything and feeds it a heartbeat over a pipe at every
wake-up (at least every control tick, 0.2 s). The watchdog trips when

- the pipe reaches end-of-file without the loop's clean "disarm" byte (the loop died: SIGKILL,
  segfault, OOM killer) - at once; or
- no heartbeat came for `timeout` seconds (the loop is frozen: SIGSTOP, a deadlock, a
  swapping Pi) - at most `timeout` after the freeze, plus the watchdog's wake-up and zeroing.

The timeout (`timeout_for`): a frozen loop's outputs must be zero within 0.5 s
(`ZERO_WITHIN_S`), and the watchdog needs up to `TRIP_MARGIN_S` (50 ms) after its deadline
to wake up and zero through pigpiod (measured at most 7 ms on the PC, with the watchdog at a
higher priority than the loop): so 0.45 s. A healthy loop beats at every wake-up - every
radar frame (150 ms) and every tick - so its heartbeats are at most one loop period dt apart
(when the radar is silent) plus the tick's work: at 5 Hz it may stall 0.25 s
(`STALL_BUDGET_S`) beyond that without a trip, against 0.15 s with the former fixed 0.35 s.
For loops slower than 5 Hz the timeout grows to dt + 0.25 s, and the worst case grows with it:
outputs zero at most timeout + 50 ms after a freeze (the log's watchdog event states both).
`watchdog.timeout` in blimp.toml overrides the derived value (it must exceed dt).

Tripping: zero the motor outputs and put the servo to neutral (through pigpiod, or the
recording backend in tests), SIGKILL the loop so that a frozen loop cannot wake up and drive
again, zero once more, append an `# event` to the flight log, exit 1. A clean stop (the loop
zeroed its outputs itself) sends "X" first; the watchdog then zeroes once more and exits 0.

systemd's own watchdog (WatchdogSec in neuroblimp-fly.service) is the second line: the loop
sends `WATCHDOG=1` every tick (`sd_notify`), and ExecStopPost zeroes the outputs however the
service ended.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import time
from typing import Any

from nbcore.errors import UserError

#: a frozen loop's outputs must be zero within this many seconds
ZERO_WITHIN_S = 0.5
#: the watchdog's wake-up after its deadline and the zeroing, budgeted
TRIP_MARGIN_S = 0.05
#: how long a healthy loop may stall beyond one loop period without a trip
STALL_BUDGET_S = 0.25

DISARM = b"X"
BEAT = b"."
READY = b"R"


def derived_timeout(dt: float) -> float:
    """The heartbeat timeout for a loop of period `dt` (0.45 s at 5 Hz; module docstring)."""
    return max(ZERO_WITHIN_S - TRIP_MARGIN_S, float(dt) + STALL_BUDGET_S)


def timeout_for(cfg: Any, dt: float) -> float:
    """`watchdog.timeout` when blimp.toml sets it (it must exceed dt), else `derived_timeout`."""
    t = cfg.watchdog.timeout
    if t is None:
        return derived_timeout(dt)
    if not t > dt:
        raise UserError(f"watchdog.timeout ({t:g} s) must exceed the loop period ({dt:g} s): "
                        "the loop beats the watchdog once per tick when the radar is silent",
                        where=f"{cfg.source}: watchdog.timeout")
    return float(t)


def worst_case(timeout: float) -> str:
    """The worst case, in words, for the log's watchdog event."""
    return f"a frozen loop's outputs zero within {timeout + TRIP_MARGIN_S:.2f} s"


class WatchdogLost(RuntimeError):
    """The watchdog process is gone: the loop must not fly unsupervised."""


class Watchdog:
    """The loop's side: starts the watchdog process and feeds it."""

    def __init__(self, *, outputs: str, timeout: float = 0.45, config: str | None = None,
                 log: str | None = None, start_timeout: float = 20.0,
                 min_interval: float = 0.02, rt_priority: int = 0) -> None:
        r, self._w = os.pipe()
        ready_r, ready_w = os.pipe()
        cmd = [sys.executable, "-m", "hardware.watchdog", "--fd", str(r), "--ready-fd",
               str(ready_w), "--pid", str(os.getpid()), "--timeout", repr(float(timeout)),
               "--outputs", outputs, "--rt-priority", str(int(rt_priority))]
        if config:
            cmd += ["--config", config]
        if log:
            cmd += ["--log", log]
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
        try:
            self.proc = subprocess.Popen(cmd, pass_fds=(r, ready_w), start_new_session=True,
                                         stdin=subprocess.DEVNULL, env=env)
        finally:
            os.close(r)
            os.close(ready_w)
        try:
            ok, _, _ = select.select([ready_r], [], [], start_timeout)
            got = os.read(ready_r, 1) if ok else b""
        finally:
            os.close(ready_r)
        if got != READY:
            self.proc.kill()
            os.close(self._w)
            raise UserError(f"the watchdog did not start within {start_timeout:g} s "
                            f"(outputs {outputs!r}); refusing to fly without it")
        os.set_blocking(self._w, False)
        self.pid = self.proc.pid
        self.timeout = timeout
        self._min_interval = min_interval
        self._last = 0.0
        self.beats = 0
        self.max_gap = 0.0              # s, the longest time between two heartbeats
        self.max_gap_end = 0.0          # time.monotonic() when it ended

    def beat(self, force: bool = False) -> None:
        """Feed the watchdog (rate-limited to one write per `min_interval` of wall time)."""
        now = time.monotonic()
        if not force and now - self._last < self._min_interval:
            return
        if self.beats and now - self._last > self.max_gap:
            self.max_gap, self.max_gap_end = now - self._last, now
        self._last = now
        try:
            os.write(self._w, BEAT)
            self.beats += 1
        except BlockingIOError:
            pass                                  # pipe full: the watchdog is behind, not gone
        except (BrokenPipeError, OSError) as exc:
            raise WatchdogLost(f"the watchdog process is gone ({exc.__class__.__name__})") \
                from None
        if self.proc.poll() is not None:
            raise WatchdogLost(f"the watchdog process exited ({self.proc.returncode})")

    def disarm(self) -> None:
        """A clean stop: the loop has zeroed its outputs itself."""
        try:
            os.write(self._w, DISARM)
        except OSError:
            pass
        try:
            os.close(self._w)
        except OSError:
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


# ---------------------------------------------------------------------------- systemd


def watchdog_outputs(cfg: Any, outputs_spec: str, sim: bool) -> str:
    """What the watchdog process zeroes when it trips, for the loop's `--outputs`: the same
    command record, pigpio on board, or nothing it can reach (mock pins live in the loop)."""
    if outputs_spec.startswith("record:"):
        return outputs_spec
    if outputs_spec == "gpio" and not sim and cfg.pins.factory == "pigpio":
        return "pigpio"
    return "none"


def sd_notify(message: str) -> bool:
    """Send `message` (READY=1, WATCHDOG=1, STATUS=..., STOPPING=1) to systemd when the
    service runs with NOTIFY_SOCKET set; False (and nothing sent) otherwise."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):
        addr = "\0" + addr[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.connect(addr)
            s.sendall(message.encode())
    except OSError:
        return False
    return True


# ---------------------------------------------------------------------------- watchdog process


class _Zeroer:
    """What the watchdog can do to the outputs from its own process."""

    def __init__(self, spec: str, config: str | None) -> None:
        from hardware.config import load_config

        self.spec = spec
        self.cfg = load_config(config)
        self._rec: Any = None
        self._pi: Any = None
        if spec.startswith("record:"):
            from hardware.outputs import RecordingOutputs

            self._rec = RecordingOutputs(spec[len("record:"):], source="watchdog",
                                         neutral_deg=self.cfg.servo.neutral_deg)
        elif spec == "pigpio":
            import pigpio

            self._pi = pigpio.pi()
            if not self._pi.connected:
                raise UserError("cannot reach pigpiod")
        elif spec != "none":
            raise UserError(f"unknown watchdog outputs {spec!r} (record:PATH, pigpio, none)")

    def zero(self) -> None:
        if self._rec is not None:
            self._rec.off()
        elif self._pi is not None:
            from hardware.outputs import zero_pigpio

            zero_pigpio(self.cfg, self._pi)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _log_event(log: str | None, text: str) -> None:
    if not log:
        return
    try:
        fd = os.open(log, os.O_WRONLY | os.O_APPEND)
    except OSError:
        return
    try:
        os.write(fd, f"# event watchdog: {text}\n".encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hardware.watchdog")
    ap.add_argument("--fd", type=int, required=True, help="heartbeat pipe (read end)")
    ap.add_argument("--ready-fd", type=int, required=True)
    ap.add_argument("--pid", type=int, required=True, help="the loop's process id")
    ap.add_argument("--timeout", type=float, default=0.45)
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="SCHED_FIFO priority, above the loop's (0: nice -5 instead)")
    ap.add_argument("--outputs", default="none", help="record:PATH | pigpio | none")
    ap.add_argument("--config")
    ap.add_argument("--log", help="flight log to append the trip event to")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is for the loop to handle
    try:
        zeroer = _Zeroer(args.outputs, args.config)
    except Exception as exc:  # noqa: BLE001 - report, and do not signal ready
        print(f"neuroblimp watchdog: error: {exc}", file=sys.stderr)
        return 2

    def on_term(signum: int, _frame: Any) -> None:
        zeroer.zero()
        os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    _prioritize(args.rt_priority)
    os.write(args.ready_fd, READY)
    os.close(args.ready_fd)
    fd, timeout = args.fd, args.timeout
    last = time.monotonic()
    clean = False
    while True:
        wait = last + timeout - time.monotonic()
        ready = select.select([fd], [], [], max(wait, 0.0))[0] if wait > 0 else []
        if ready:
            data = os.read(fd, 4096)
            if not data:
                if clean:
                    zeroer.zero()
                    return 0
                return _trip(zeroer, args, "the loop process ended without a clean stop")
            if DISARM in data:
                clean = True
            last = time.monotonic()
            continue
        if clean:
            continue
        now = time.monotonic()
        return _trip(zeroer, args, f"no heartbeat for {now - last:.3f} s "
                     f"(timeout {timeout:g} s; the watchdog woke "
                     f"{1e3 * (now - last - timeout):.1f} ms after its deadline): loop frozen")


def _prioritize(rt_priority: int) -> None:
    """Ahead of the loop when the CPU is short: SCHED_FIFO above the loop's real-time priority,
    else 5 nice levels above it; silently nothing where not permitted."""
    if rt_priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            return
        except OSError:
            pass
    try:
        os.nice(-5)
    except OSError:
        pass


def _trip(zeroer: _Zeroer, args: argparse.Namespace, why: str) -> int:
    t0 = time.monotonic()
    zeroer.zero()
    killed = False
    if _alive(args.pid):
        try:
            os.kill(args.pid, signal.SIGKILL)
            killed = True
        except OSError:
            pass
    zeroer.zero()
    msg = f"tripped: {why}; outputs zeroed{', loop killed' if killed else ''} " \
          f"(mono {t0:.6f})"
    _log_event(args.log, msg)
    print(f"neuroblimp watchdog: {msg}", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
