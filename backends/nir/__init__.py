"""NIR backend: snnir networks as NIR graphs (`nir.write` HDF5) that other tools run, and back.

    export(net, **options) -> nir.NIRGraph     an SNN (an ANN only with ann_affine_metadata)
    import_(graph) -> snnir.Network            the inverse; exact for graphs `export` wrote
    write_target(net, path, **options) -> dict `neuroblimp compile NET.json --target nir`
    read(path) -> snnir.Network                `neuroblimp ir from-nir NET.nir -o NET.json`
    input_spikes(errors, edges) -> (T, N)      the default graph's input (the position code)
    compile(net) -> NIRSimulator               the exported graph stepped from NIR's definitions

The options are `backends.nir.mapping.ExportOptions`; the discrete-time mapping is in
snnir/SPEC.md, section "NIR mapping", and what snnTorch, Norse, nirtorch and rockpool do with
the graphs in docs/NIR_PEERS.md.
"""

from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING, Any

from nbcore.errors import UserError, require

if TYPE_CHECKING:  # imported lazily: `neuroblimp --help` must not import numpy
    import numpy as np

    from backends.nir.mapping import ExportOptions
    from snnir.network import Network

#: The snnir kinds NIR can express (an ANN only with `ann_affine_metadata`).
SUPPORTED: frozenset[str] = frozenset({"snn", "ann"})


def _nir() -> Any:
    require("h5py", "nir")
    return require("nir", "nir")


def options(*, nir_dt: float | None = None, nir_r: str | None = None,
            decay_one: str | None = None, normalize_thresholds: bool = False,
            with_encoder: bool = False, core: bool = False,
            ann_affine_metadata: bool = False) -> ExportOptions:
    """Checked export options (None: the default)."""
    from backends.nir.mapping import DECAY_ONE, R_MODES, ExportOptions
    if nir_dt is not None and not (nir_dt > 0 and nir_dt < float("inf")):
        raise UserError(f"--nir-dt must be a positive number of seconds, got {nir_dt!r}")
    if nir_r is not None and nir_r not in R_MODES:
        raise UserError(f"--nir-r must be one of {', '.join(R_MODES)}, got {nir_r!r}")
    if decay_one is not None and decay_one not in DECAY_ONE:
        raise UserError(f"--nir-decay-one must be one of {', '.join(DECAY_ONE)}, "
                        f"got {decay_one!r}")
    return ExportOptions(nir_dt=nir_dt, nir_r=nir_r or "1", decay_one=decay_one or "finite",
                         normalize_thresholds=bool(normalize_thresholds),
                         with_encoder=bool(with_encoder), core=bool(core),
                         ann_affine_metadata=bool(ann_affine_metadata))


def input_spikes(errors: Any, edges: Any, *, dtype: Any = None) -> np.ndarray:
    """The default graph's input: one row per error, a 1 at `j = #{i : edges[i] <= e}`
    (`edges`: the graph's `metadata["encoder_edges"]`, or the graph); float32 by default."""
    from backends.nir.mapping import input_spikes as spikes

    return spikes(errors, edges) if dtype is None else spikes(errors, edges, dtype=dtype)


def export(net: Network, *, provenance: dict[str, Any] | None = None, **opts: Any) -> Any:
    """The NIR graph of an SNN (`UserError` for a PID, and for an ANN by default)."""
    _nir()
    from backends.nir.exporter import export as _export

    _check_float(net)
    return _export(net, options(**opts), provenance=provenance)


def import_(graph: Any, *, dt: float | None = None, u_max: float | None = None,
            edges: Any = None) -> Network:
    """The snnir network of a NIR graph (dt, u_max and the encoder edges from its metadata
    unless given)."""
    from backends.nir.importer import import_ as _import

    return _import(graph, dt=dt, u_max=u_max, edges=edges)


def write_target(net: Network, out_path: str | os.PathLike[str], *,
                 nir_dt: float | None = None, nir_r: str | None = None,
                 decay_one: str | None = None, normalize_thresholds: bool = False,
                 with_encoder: bool = False, core: bool = False,
                 ann_affine_metadata: bool = False) -> dict[str, Any]:
    """Write `net` as a NIR HDF5 file (atomically, with provenance in the graph metadata)."""
    nir = _nir()
    from nbcore.fileio import write_bytes
    from nbcore.provenance import provenance

    graph = export(net, provenance=provenance(), nir_dt=nir_dt, nir_r=nir_r,
                   decay_one=decay_one, normalize_thresholds=normalize_thresholds,
                   with_encoder=with_encoder, core=core,
                   ann_affine_metadata=ann_affine_metadata)
    buf = io.BytesIO()
    nir.write(buf, graph)
    write_bytes(out_path, buf.getvalue())
    return {"kind": net.kind, "nodes": list(graph.nodes), "nir_version": nir.version,
            "dt": float(graph.metadata["dt"]), "bytes": len(buf.getvalue())}


def read(path: str | os.PathLike[str], *, dt: float | None = None,
         u_max: float | None = None, edges: Any = None) -> Network:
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
    return import_(graph, dt=dt, u_max=u_max, edges=edges)


def compile(net: Network, **opts: Any) -> Any:  # noqa: A001 - backend entry point
    """A controller that steps the exported NIR graph (`backends.nir.simulate`)."""
    from backends.nir.simulate import NIRSimulator

    if net.kind == "ann":
        opts.setdefault("ann_affine_metadata", True)
    return NIRSimulator(export(net, **opts))


def _check_float(net: Any) -> None:
    if getattr(net, "FORMAT", "snnir") != "snnir":
        raise UserError("NIR export takes a float network (snnir); this one is "
                        f"{getattr(net, 'FORMAT', '?')}: export the float network it came from")


__all__ = ["SUPPORTED", "compile", "export", "import_", "input_spikes",
           "options", "read", "write_target"]
