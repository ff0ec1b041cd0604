"""NIR backend: snnir networks as NIR graphs (`nir.write` HDF5) and back.

    export(net) -> nir.NIRGraph          SNN and ANN (a PID is refused: NIR has no PID)
    import_(graph) -> snnir.Network      the inverse; exact for graphs that `export` wrote
    write_target(net, path) -> dict      `neuroblimp compile NET.json --target nir -o NET.nir`
    read(path) -> snnir.Network          `neuroblimp ir from-nir NET.nir -o NET.json`
    compile(net) -> NIRSimulator         the exported graph stepped from NIR's own definitions

The discrete-time mapping (dt, decays to time constants, threshold, reset, encoder) is in
snnir/SPEC.md, section "NIR mapping", and in `backends.nir.mapping`.
"""

from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING, Any

from nbcore.errors import UserError, require

if TYPE_CHECKING:  # imported lazily: `neuroblimp --help` must not import numpy
    from snnir.network import Network

#: The snnir kinds NIR can express.
SUPPORTED: frozenset[str] = frozenset({"snn", "ann"})


def _nir() -> Any:
    require("h5py", "nir")
    return require("nir", "nir")


def export(net: Network, *, provenance: dict[str, Any] | None = None) -> Any:
    """The NIR graph of an SNN or ANN network (`UserError` for a PID)."""
    _nir()
    from backends.nir.mapping import export as _export

    _check_float(net)
    return _export(net, provenance=provenance)


def import_(graph: Any, *, dt: float | None = None, u_max: float | None = None) -> Network:
    """The snnir network of a NIR graph (dt and u_max from its metadata unless given)."""
    from backends.nir.mapping import import_ as _import

    return _import(graph, dt=dt, u_max=u_max)


def write_target(net: Network, out_path: str | os.PathLike[str], **opts: Any) -> dict[str, Any]:
    """Write `net` as a NIR HDF5 file (atomically, with provenance in the graph metadata)."""
    nir = _nir()
    from nbcore.fileio import write_bytes
    from nbcore.provenance import provenance

    graph = export(net, provenance=provenance(**opts))
    buf = io.BytesIO()
    nir.write(buf, graph)
    write_bytes(out_path, buf.getvalue())
    return {"kind": net.kind, "nodes": list(graph.nodes), "nir_version": nir.version,
            "bytes": len(buf.getvalue())}


def read(path: str | os.PathLike[str], *, dt: float | None = None,
         u_max: float | None = None) -> Network:
    """Read a NIR file (`nir.read`) and import it."""
    nir = _nir()
    if not os.path.exists(path):
        raise UserError("file not found", where=str(path))
    try:
        graph = nir.read(path)
    except (OSError, KeyError, ValueError, AssertionError, TypeError) as exc:
        raise UserError(f"not a NIR graph nir.read can load ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else ''})", where=str(path)) \
            from None
    return import_(graph, dt=dt, u_max=u_max)


def compile(net: Network, **_: Any) -> Any:  # noqa: A001 - backend entry point
    """A controller that steps the exported NIR graph (`backends.nir.simulate`)."""
    from backends.nir.simulate import NIRSimulator

    return NIRSimulator(export(net))


def _check_float(net: Any) -> None:
    if getattr(net, "FORMAT", "snnir") != "snnir":
        raise UserError("NIR export takes a float network (snnir); this one is "
                        f"{getattr(net, 'FORMAT', '?')}: export the float network it came from")


__all__ = ["SUPPORTED", "compile", "export", "import_", "read", "write_target"]
