"""A network: a kind, a time step and a chain of nodes; its JSON form, loading and validation.

`loads()` accepts any byte string and returns a valid `Network` or raises `IRError` naming
the first problem by its JSON path. Validity is not the search domain (`snnir.genome` keeps
the evolutionary bounds).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

from snnir import nodes
from snnir.errors import IRError
from snnir.paper import DT, PAPER_EDGES, U_MAX

FORMAT = "snnir"
VERSION = 1
SUPPORTED_VERSIONS = (1,)

#: The chains each kind allows: a tuple of node types, `...` after a type meaning "one or more".
KINDS: dict[str, tuple[Any, ...]] = {
    "snn": (nodes.PositionEncoder, nodes.LIF, nodes.Trace, nodes.TanhReadout),
    "ann": (nodes.DenseTanh, ..., nodes.LinearClamp),
    "pid": (nodes.PID,),
}

_TOP_FIELDS = {"format", "version", "kind", "dt", "nodes", "meta", "provenance"}


@dataclass(frozen=True, eq=False)
class Network:
    """A controller in IR form. Construct through `snn()`, `ann()`, `pid()` or `from_dict()`."""

    kind: str                      # "snn" | "ann" | "pid"
    dt: float                      # control period [s]; decays are per step of dt
    nodes: tuple[nodes.Node, ...]      # the chain, in evaluation order
    meta: dict[str, Any] = field(default_factory=dict)  # free-form: name, fitness, ...

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodes", tuple(self.nodes))
        validate(self)

    def node(self, cls: type[nodes.Node]) -> Any:
        """The first node of type `cls` (e.g. `net.node(LIF)`)."""
        for n in self.nodes:
            if isinstance(n, cls):
                return n
        raise KeyError(f"{self.kind} network has no {cls.TYPE} node")

    @property
    def u_max(self) -> float:
        return float(self.nodes[-1].u_max)  # type: ignore[attr-defined]

    @property
    def sizes(self) -> dict[str, int]:
        if self.kind == "snn":
            lif = self.node(nodes.LIF)
            return {"inputs": lif.n_in, "hidden": lif.n_out, "outputs": 1}
        if self.kind == "ann":
            return {"inputs": 1, **{f"hidden{i + 1}": n.n_out for i, n in
                                    enumerate(self.nodes[:-1])}, "outputs": 1}
        return {"inputs": 1, "outputs": 1}

    def to_dict(self, provenance: dict[str, Any] | None = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "kind": self.kind,
            "dt": self.dt,
            "nodes": [n.to_dict() for n in self.nodes],
        }
        if self.meta:
            d["meta"] = self.meta
        if provenance:
            d["provenance"] = provenance
        return d

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Network):
            return NotImplemented
        return (self.kind, self.dt, len(self.nodes)) == (other.kind, other.dt, len(other.nodes)) \
            and all(a == b for a, b in zip(self.nodes, other.nodes))

    __hash__ = None  # type: ignore[assignment]


def validate(net: Network) -> None:
    """Raise `IRError` for the first problem of `net`: kind, chain, shapes, values."""
    if net.kind not in KINDS:
        raise IRError(f"unknown kind {net.kind!r} (expected one of {', '.join(KINDS)})", "$.kind")
    if isinstance(net.dt, bool) or not isinstance(net.dt, (int, float)) or \
            not math.isfinite(net.dt) or net.dt <= 0:
        raise IRError(f"dt must be a finite number > 0, got {net.dt!r}", "$.dt")
    _check_chain(net.kind, net.nodes)
    for i, node in enumerate(net.nodes):
        try:
            node.validate()
        except nodes.NodeValueError as exc:
            raise IRError(str(exc), f"$.nodes[{i}].{exc.field}") from None
    _check_shapes(net)


def _check_chain(kind: str, chain: tuple[nodes.Node, ...]) -> None:
    pattern = KINDS[kind]
    names = " -> ".join(p.TYPE if p is not ... else "..." for p in pattern)
    i = 0
    for k, want in enumerate(pattern):
        if want is ...:
            continue
        repeat = k + 1 < len(pattern) and pattern[k + 1] is ...
        count = 0
        while i < len(chain) and type(chain[i]) is want:
            i += 1
            count += 1
            if not repeat:
                break
        if count == 0:
            got = chain[i].TYPE if i < len(chain) else "end of nodes"
            raise IRError(f"a {kind} network is {names}; expected {want.TYPE}, got {got}",
                          f"$.nodes[{i}]" if i < len(chain) else "$.nodes")
    if i != len(chain):
        raise IRError(f"a {kind} network is {names}; unexpected {chain[i].TYPE}", f"$.nodes[{i}]")


def _check_shapes(net: Network) -> None:
    if net.kind == "snn":
        enc, lif, trace, out = net.nodes
        if lif.n_in != enc.n_out:
            raise IRError(f"LIF weights have {lif.n_in} columns but the encoder has "
                          f"{enc.n_out} input neurons", "$.nodes[1].weights")
        if trace.n_in != lif.n_out:
            raise IRError(f"Trace has {trace.n_in} neurons but LIF has {lif.n_out}",
                          "$.nodes[2].tau_t")
        if out.n_in != lif.n_out:
            raise IRError(f"readout has {out.n_in} weights but LIF has {lif.n_out} neurons",
                          "$.nodes[3].weights")
    elif net.kind == "ann":
        width = 1
        for i, layer in enumerate(net.nodes):
            if layer.n_in != width:
                raise IRError(f"layer takes {layer.n_in} inputs but receives {width}",
                              f"$.nodes[{i}].weights")
            width = getattr(layer, "n_out", 1)


# ---------------------------------------------------------------------------- constructors


def snn(w_in: Any, theta: Any, tau_v: Any, alpha_v: Any, tau_t: Any, alpha_t: Any, w_out: Any,
        *, edges: Any = PAPER_EDGES, u_max: float = U_MAX, dt: float = DT,
        meta: dict[str, Any] | None = None) -> Network:
    """An SNN network from its parameters (shapes as in `LIF`, `Trace`, `TanhReadout`)."""
    chain = (nodes.PositionEncoder(edges), nodes.LIF(w_in, theta, tau_v, alpha_v),
             nodes.Trace(tau_t, alpha_t), nodes.TanhReadout(w_out, u_max))
    return Network("snn", dt, chain, meta or {})


def ann(layers: list[tuple[Any, Any]], *, u_max: float = U_MAX, dt: float = DT,
        meta: dict[str, Any] | None = None) -> Network:
    """An ANN from [(W, b), ...]: tanh on every layer but the last, which is clamped linear."""
    *hidden, (w, b) = layers
    chain = [nodes.DenseTanh(wh, bh) for wh, bh in hidden] + [nodes.LinearClamp(w, b, u_max)]
    return Network("ann", dt, tuple(chain), meta or {})


def pid(kp: float, ki: float, kd: float, *, u_max: float = U_MAX, dt: float = DT,
        meta: dict[str, Any] | None = None) -> Network:
    """A PID controller in IR form."""
    return Network("pid", dt, (nodes.PID(kp, ki, kd, u_max),), meta or {})


# ---------------------------------------------------------------------------- JSON


def from_dict(d: Any, *, source: str | None = None) -> Network:
    """Build and validate a network from its JSON object; `IRError` names the first problem."""
    try:
        return _from_dict(d)
    except IRError as exc:
        raise exc.located(source) from None


def _from_dict(d: Any) -> Network:
    if not isinstance(d, dict):
        raise IRError(f"expected a JSON object, got {_jtype(d)}")
    if d.get("format") != FORMAT:
        if "format" not in d:
            raise IRError(f"missing field 'format' (expected {FORMAT!r})", "$")
        raise IRError(f"format must be {FORMAT!r}, got {d.get('format')!r}", "$.format")
    version = d.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise IRError(f"version must be an integer, got {version!r}", "$.version")
    if version not in SUPPORTED_VERSIONS:
        newer = " (written by a newer neuroblimp: upgrade neuroblimp)" if version > VERSION else ""
        raise IRError(f"unknown version {version}; this neuroblimp reads "
                      f"{', '.join(map(str, SUPPORTED_VERSIONS))}{newer}", "$.version")
    for key in d:
        if key not in _TOP_FIELDS:
            raise IRError(f"unknown field {key!r}", f"$.{key}")
    for key in ("kind", "dt", "nodes"):
        if key not in d:
            raise IRError(f"missing field {key!r}", "$")
    kind = d["kind"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise IRError(f"unknown kind {kind!r} (expected one of {', '.join(KINDS)})", "$.kind")
    dt = d["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)):
        raise IRError(f"dt must be a number, got {_jtype(dt)}", "$.dt")
    raw_nodes = d["nodes"]
    if not isinstance(raw_nodes, list):
        raise IRError(f"nodes must be a list, got {_jtype(raw_nodes)}", "$.nodes")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise IRError(f"meta must be an object, got {_jtype(meta)}", "$.meta")
    chain = tuple(_node_from_dict(nd, f"$.nodes[{i}]") for i, nd in enumerate(raw_nodes))
    return Network(kind, float(dt), chain, meta)


def _node_from_dict(d: Any, path: str) -> nodes.Node:
    if not isinstance(d, dict):
        raise IRError(f"a node must be an object, got {_jtype(d)}", path)
    tag = d.get("type")
    if tag not in nodes.REGISTRY:
        raise IRError(f"unknown node type {tag!r} (known: {', '.join(nodes.REGISTRY)})",
                      path + ".type")
    cls = nodes.REGISTRY[tag]
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    required = [f.name for f in fields(cls) if f.default is MISSING]  # type: ignore[arg-type]
    for key in d:
        if key != "type" and key not in names:
            raise IRError(f"unknown field {key!r} for {tag}", f"{path}.{key}")
    for key in required:
        if key not in d:
            raise IRError(f"missing field {key!r} for {tag}", path)
    kwargs: dict[str, Any] = {}
    for key in names:
        if key in d:
            kwargs[key] = _numbers(d[key], f"{path}.{key}")
    try:
        return cls(**kwargs)
    except nodes.NodeValueError as exc:
        raise IRError(str(exc), f"{path}.{exc.field}") from None


def _numbers(x: Any, path: str) -> Any:
    """Check that `x` is a number or a rectangular nested list of numbers (no bools, no null)."""
    if isinstance(x, bool) or x is None or isinstance(x, (str, dict)):
        raise IRError(f"expected a number or a list of numbers, got {_jtype(x)}", path)
    if isinstance(x, (int, float)):
        if isinstance(x, int) and abs(x) > 2**53:
            raise IRError(f"integer {x} is too large to be a float64 exactly", path)
        return x
    if isinstance(x, list):
        items = [_numbers(v, f"{path}[{i}]") for i, v in enumerate(x)]
        kinds = {isinstance(v, list) for v in items}
        if len(kinds) > 1:
            raise IRError("mixes numbers and lists", path)
        if items and isinstance(items[0], list):
            lens = {len(v) for v in items}
            if len(lens) > 1:
                raise IRError(f"rows have different lengths {sorted(lens)}", path)
        return items
    raise IRError(f"expected a number or a list of numbers, got {_jtype(x)}", path)


def _jtype(x: Any) -> str:
    return {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null",
            int: "number", float: "number"}.get(type(x), type(x).__name__)


def loads(data: str | bytes, *, source: str | None = None) -> Network:
    """Parse a network from JSON text or bytes (strictly: `nbcore.fileio.loads_json`)."""
    return from_dict(parse_json(data, source=source), source=source)


def parse_json(data: str | bytes, *, source: str | None = None) -> Any:
    """The JSON of a network file; a duplicate key, NaN/Infinity, a number that does not fit
    float64 or invalid JSON is an `IRError` naming the JSON path."""
    from nbcore.fileio import JSONInputError, loads_json

    try:
        return loads_json(data, source=source)
    except JSONInputError as exc:
        raise IRError(exc.message, exc.path, source=source) from None


def read_source(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a network file; a missing or unreadable file is an `IRError`."""
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise IRError("file not found", "$", source=str(p)) from None
    except (IsADirectoryError, PermissionError) as exc:
        raise IRError(f"cannot read ({exc.strerror})", "$", source=str(p)) from None


def dumps(net: Network, provenance: dict[str, Any] | None = None) -> str:
    """JSON text of a network; floats round-trip exactly."""
    return json.dumps(net.to_dict(provenance), indent=2, allow_nan=False) + "\n"


def save(net: Network, path: str | os.PathLike[str], *,
         provenance: dict[str, Any] | None = None) -> None:
    """Write a network atomically; `provenance` (`nbcore.provenance.provenance()`, the
    caller's: it knows the command and the seed) goes into the file's `provenance` field."""
    from nbcore.fileio import write_text

    write_text(path, dumps(net, provenance))

