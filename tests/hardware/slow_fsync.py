"""`neuroblimp ARGS...` with the flight log's fsync made slow on purpose (an SD card under load):

    python tests/hardware/slow_fsync.py SECONDS fly --sim ...

The delay goes in through `FlightLog`'s `fsync` parameter: every fsync of the flight log sleeps
SECONDS first, then really syncs. Nothing else changes.
"""

from __future__ import annotations

import os
import sys
import time

import hardware.flightlog as flightlog
from neuroblimp.cli import main

DELAY = float(sys.argv[1])


def slow_fsync(fd: int) -> None:
    time.sleep(DELAY)
    os.fsync(fd)


class SlowFsyncLog(flightlog.FlightLog):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("fsync", slow_fsync)
        super().__init__(*args, **kwargs)


flightlog.FlightLog = SlowFsyncLog          # fly and teleop import it when they run

if __name__ == "__main__":
    sys.exit(main(sys.argv[2:]))
