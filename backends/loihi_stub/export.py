"""`neuroblimp compile NET.json --target lava -o DIR`: the graph description and resource report.

Writes into DIR (FORMATS.md, "Lava graph description and resource report"):

- `graph.json`: format `neuroblimp-lava-graph`; for each mode compiled (a float network gives
  `float` and `fixed`; a quantized network `fixed`) the processes (Lava class, role, placement,
  shape, ports, parameters, members, pipeline stage), the connections and the latency.
- `resources.json`: format `neuroblimp-lava-resources`; the report of
  `backends.loihi_stub.resources` for each mode.

Nothing here needs Lava: the description is the compiler's plan, the one `graph.build`
instantiates. When lava-nc is installed the plan is also instantiated as Lava processes (no
run) as a check, and its version recorded.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

GRAPH_FORMAT = "neuroblimp-lava-graph"
RESOURCES_FORMAT = "neuroblimp-lava-resources"
VERSION = 1


def _lava_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("lava-nc")
    except Exception:  # pragma: no cover - not installed
        return None


def write_target(net: Any, out_path: str | os.PathLike[str], *, modes: Any = None,
                 plant: Any = None) -> dict[str, Any]:
    """Write DIR/graph.json and DIR/resources.json; returns a summary (the CLI's `--json`).

    With `plant` (a `snnir.episode.LinearPlant`) the resource report adds the spikes per
    step that the network fires flying the evaluation schedule against it."""
    from backends.loihi_stub import lower
    from backends.loihi_stub.resources import report
    from nbcore.fileio import write_json
    from nbcore.provenance import provenance

    fixed_only = getattr(net, "FORMAT", "snnir") != "snnir"
    if getattr(net, "kind", None) != "snn":
        raise UserError(f"the lava target compiles SNNs only, not {getattr(net, 'kind', None)!r} "
                        f"networks")
    modes = tuple(modes) if modes else (("fixed",) if fixed_only else ("float", "fixed"))
    out = Path(out_path)
    if out.exists() and not out.is_dir():
        raise UserError("the lava target writes a folder; this path is a file", where=str(out))
    from nbcore.outputs import make_folder

    make_folder(out)
    lava_version = _lava_version()
    graphs: dict[str, Any] = {}
    reports: dict[str, Any] = {}
    for mode in modes:
        plan = lower(net, mode)
        if lava_version is not None:
            _check_builds(plan)
        graphs[mode] = plan.to_dict()
        reports[mode] = report(plan, net, plant=plant) if plant is not None else report(plan)
    prov = provenance(lava_nc=lava_version)
    write_json(out / "graph.json", {"format": GRAPH_FORMAT, "version": VERSION,
                                    "graphs": graphs, "provenance": prov})
    write_json(out / "resources.json", {"format": RESOURCES_FORMAT, "version": VERSION,
                                        "reports": reports, "provenance": prov})
    return {"files": [str(out / "graph.json"), str(out / "resources.json")],
            "modes": list(modes),
            "latency": {m: g["latency"] for m, g in graphs.items()},
            "resources": {m: {k: r[k] for k in ("neuro_cores", "neurons", "synapses",
                                               "synaptic_memory_bits")}
                          for m, r in reports.items()}}


def _check_builds(plan: Any) -> None:
    """Instantiate the plan as Lava processes (no compile, no run)."""
    import numpy as np

    from backends.loihi_stub.graph import build

    build(plan, 1, source="ring", errors=np.zeros((plan.n_networks, 1)))
