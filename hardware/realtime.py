"""Keeping the loop on time: its scheduling priority, and the garbage collector out of the step.

The watchdog trips when the loop writes no heartbeat for `watchdog.timeout` (hardware/watchdog.py
derives it); whatever delays the loop's thread counts against it. Four things did, before:
the flight log's fsync (now on a thread of its own, hardware/flightlog.py), other processes
taking the CPU, Python's cyclic garbage collector, which runs whenever allocations cross a
threshold, in the middle of a step, and traverses every object of the process, and numpy's
BLAS thread pool (below).

- `single_threaded_math()`: numpy's BLAS (OpenBLAS) and OpenMP pools to one thread, before
  numpy is imported. With a pool, a matrix product or least-squares fit of the radar pipeline
  is handed to worker threads that keep the normal priority the import gave them; under load
  they do not run, and the real-time loop waits for them: measured with 3 CPU hogs and two
  `fly --sim --clock real` on 2 cores, heartbeat gaps of 1.7-2.0 s and 32-37 skipped ticks in
  8 s with the pool of 2, 0.15-0.17 s and none with 1 thread (a false watchdog trip in CI).
  The arrays of one tick are far too small for threads to pay.

- `raise_priority(nice, rt_priority)`: SCHED_RR at `rt_priority` (`loop.rt_priority`, 10) where
  permitted (root or CAP_SYS_NICE), else the nice value `loop.nice` (-10) where permitted, else
  nothing; what it got is reported (the flight log's first events) and undone by `restore()`.
  The watchdog process sets itself SCHED_FIFO 10 levels above the loop (or 5 nice levels
  higher), so a loop that spins cannot starve it; the kernel's real-time throttling
  (`sched_rt_runtime_us`, 95 % of each second: docs/REFERENCES.md#linux-scheduling) keeps
  sshd and pigpiod alive even then.
- `TickGC`: at the start, one full collection, then `gc.freeze()` (every object that exists
  before the first tick - modules, the controller, the pipeline - leaves the collector's view)
  and automatic collection off; between ticks (after the outputs and the heartbeat) the young
  generation is collected every tick, generation 1 every 50 ticks and everything every 1500
  (5 min at 5 Hz); at the end the collector's state is restored.

Only real-time clocks (on board, `fly --sim --clock real`) raise the priority: a virtual-clock
simulation computes flat out and must not do so at real-time priority.
"""

from __future__ import annotations

import gc
import os
import sys
import time
from dataclasses import dataclass, field

#: the thread-count settings of the BLAS and OpenMP runtimes numpy may load
MATH_THREADS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def single_threaded_math() -> str | None:
    """One math thread in this process (module docstring): set before numpy's import, or
    through threadpoolctl when numpy is already loaded. A note when neither was possible."""
    for name in MATH_THREADS_ENV:
        os.environ[name] = "1"            # a user's setting too: threads would stall the loop
    if "numpy" not in sys.modules:
        return None
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return "numpy was loaded before the flight started and threadpoolctl is missing: " \
               "its BLAS may use worker threads the loop waits for"
    threadpool_limits(1)
    return None


@dataclass
class Scheduling:
    """What `raise_priority` obtained, and how to undo it."""

    policy: str = "SCHED_OTHER"
    rt_priority: int = 0
    nice: int = 0
    refused: list[str] = field(default_factory=list)
    _old: tuple[int, int, int] | None = None      # policy, priority, nice before

    def describe(self) -> str:
        got = f"{self.policy} priority {self.rt_priority}" if self.rt_priority else \
            f"{self.policy}, nice {self.nice}"
        return got + (f" ({'; '.join(self.refused)})" if self.refused else "")

    def watchdog_rt_priority(self) -> int:
        """The watchdog's SCHED_FIFO priority: above the loop's (0: the loop is not real-time,
        and the watchdog only raises its nice value)."""
        return min(self.rt_priority + 10, 99) if self.rt_priority else 0

    def restore(self) -> None:
        if self._old is None:
            return
        policy, prio, nice = self._old
        self._old = None
        if self.rt_priority:
            try:
                os.sched_setscheduler(0, policy, os.sched_param(prio))
            except OSError:
                pass
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except OSError:
            pass


def current() -> Scheduling:
    """The scheduling this process runs with."""
    if not hasattr(os, "sched_getscheduler"):          # not Linux: nice values only
        return Scheduling(nice=os.getpriority(os.PRIO_PROCESS, 0))
    policy = os.sched_getscheduler(0)
    name = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO",
            os.SCHED_RR: "SCHED_RR"}.get(policy, str(policy))
    prio = os.sched_getparam(0).sched_priority
    return Scheduling(name, prio, os.getpriority(os.PRIO_PROCESS, 0))


def raise_priority(nice: int, rt_priority: int) -> Scheduling:
    """Ask for SCHED_RR at `rt_priority` (0: none) and the nice value `nice`; keep what the
    system permits. Never lowers the priority the process already has."""
    before = current()
    if not hasattr(os, "sched_setscheduler"):
        rt_priority = 0
    old = (os.sched_getscheduler(0) if rt_priority else 0, before.rt_priority, before.nice)
    refused = []
    if nice < before.nice:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
        except OSError as exc:
            refused.append(f"nice {nice} refused: {exc.strerror}")
    if rt_priority > before.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(rt_priority))
        except OSError as exc:
            refused.append(f"SCHED_RR {rt_priority} refused: {exc.strerror}")
    got = current()
    got.refused = refused
    got._old = old
    return got


class TickGC:
    """The cyclic garbage collector kept out of the step (see the module docstring)."""

    GEN1_EVERY = 50
    FULL_EVERY = 1500

    def __init__(self) -> None:
        self.ticks = 0
        self.max_s = 0.0
        self._was_enabled: bool | None = None

    def start(self) -> None:
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()

    def between_ticks(self) -> None:
        self.ticks += 1
        gen = 2 if self.ticks % self.FULL_EVERY == 0 else \
            1 if self.ticks % self.GEN1_EVERY == 0 else 0
        t0 = time.perf_counter()
        gc.collect(gen)
        self.max_s = max(self.max_s, time.perf_counter() - t0)

    def stop(self) -> None:
        if self._was_enabled is None:
            return
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self._was_enabled = None
