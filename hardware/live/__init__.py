"""The ground station: watch and steer a flight live in a browser (`fly --live [HOST:]PORT`).

| module | what |
| --- | --- |
| `station.py` | `--live`: options, the bind check, `open_live` for `fly` and `teleop` |
| `probe.py` | the loop's call a tick (`FlightTelemetry`), controller probe, radar tap, log tee |
| `hub.py` | the bounded telemetry hub: inbox, pump thread, ring of SSE messages, clients |
| `server.py` | HTTP: the page, `/telemetry` (SSE), `/status`, `/auth`, `POST /command` |
| `commands.py` | the page's commands into the loop through the command port's code path |
| `replay.py` | `neuroblimp log replay FLIGHT.csv --live PORT` |
| `static/` | the page, its script and style, uPlot (vendored, MIT; `static/vendor/README.md`) |

Only the standard library (and numpy, already loaded): the on-board rule holds.
"""
