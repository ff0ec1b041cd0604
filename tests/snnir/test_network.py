"""The IR's JSON form: round trips, validation, and one clear error for every bad file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import make_net
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from snnir.errors import IRError


def test_round_trip_exact(kind: str) -> None:
    net = make_net(kind, seed=3)
    again = snnir.loads(snnir.dumps(net))
    assert again == net
    assert np.array_equal(snnir.to_genome(again), snnir.to_genome(net))


def test_save_load_with_provenance(tmp_path, kind: str) -> None:
    net = make_net(kind)
    path = tmp_path / "net.json"
    from nbcore.provenance import provenance

    snnir.save(net, path, provenance=provenance(seed=11))
    d = json.loads(path.read_text())
    assert d["format"] == "snnir" and d["version"] == 1
    prov = d["provenance"]
    assert prov["seed"] == 11 and prov["neuroblimp_version"] and "command" in prov
    assert snnir.load(path) == net


def test_examples_are_valid() -> None:
    from conftest import ROOT

    kinds = {snnir.load(p).kind for p in (ROOT / "examples").glob("*.json")}
    assert {"snn", "ann", "pid"} <= kinds


def _snn_dict() -> dict:
    return json.loads(snnir.dumps(make_net("snn")))


def _set(d: dict, path: list, value) -> dict:
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


def _del(d: dict, path: list) -> dict:
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    del cur[path[-1]]
    return d


# (mutation of a valid SNN file, expected JSON path, expected words in the message)
CORPUS = [
    (lambda d: _set(d, ["version"], 2), "$.version", "unknown version 2"),
    (lambda d: _set(d, ["version"], "1"), "$.version", "integer"),
    (lambda d: _set(d, ["format"], "nir"), "$.format", "format must be"),
    (lambda d: _del(d, ["format"]), "$", "missing field 'format'"),
    (lambda d: _set(d, ["kind"], "cnn"), "$.kind", "unknown kind"),
    (lambda d: _set(d, ["dt"], 0), "$.dt", "dt must be"),
    (lambda d: _set(d, ["dt"], True), "$.dt", "number"),
    (lambda d: _set(d, ["colour"], "red"), "$.colour", "unknown field"),
    (lambda d: _del(d, ["nodes"]), "$", "missing field 'nodes'"),
    (lambda d: _set(d, ["nodes"], {}), "$.nodes", "list"),
    (lambda d: _set(d, ["nodes", 1, "theta", 2], 0.0), "$.nodes[1].theta[2]", "> 0"),
    (lambda d: _set(d, ["nodes", 1, "theta", 0], -1.0), "$.nodes[1].theta[0]", "> 0"),
    (lambda d: _set(d, ["nodes", 1, "tau_v", 4], 1.5), "$.nodes[1].tau_v[4]", "[0, 1]"),
    (lambda d: _set(d, ["nodes", 2, "tau_t", 1], -0.1), "$.nodes[2].tau_t[1]", "[0, 1]"),
    (lambda d: _set(d, ["nodes", 1, "alpha_v", 3], -0.5), "$.nodes[1].alpha_v[3]", ">= 0"),
    (lambda d: _set(d, ["nodes", 2, "alpha_t", 0], -2.0), "$.nodes[2].alpha_t[0]", ">= 0"),
    (lambda d: _set(d, ["nodes", 1, "theta"], [0.5] * 4), "$.nodes[1].theta", "expected 5"),
    (lambda d: _set(d, ["nodes", 1, "weights", 2], [0.1] * 9), "$.nodes[1].weights",
     "different lengths"),
    (lambda d: _set(d, ["nodes", 1, "weights"], [[0.1] * 9] * 5), "$.nodes[1].weights",
     "columns"),
    (lambda d: _set(d, ["nodes", 3, "weights"], [1.0] * 4), "$.nodes[3].weights", "readout"),
    (lambda d: _set(d, ["nodes", 0, "edges", 3], 0.5), "$.nodes[0].edges[4]",
     "strictly increasing"),
    (lambda d: _set(d, ["nodes", 0, "edges"], []), "$.nodes[0].edges", "at least one edge"),
    (lambda d: _set(d, ["nodes", 1, "theta", 1], None), "$.nodes[1].theta[1]", "null"),
    (lambda d: _set(d, ["nodes", 1, "theta", 1], "0.5"), "$.nodes[1].theta[1]", "string"),
    (lambda d: _set(d, ["nodes", 1, "theta", 1], True), "$.nodes[1].theta[1]", "boolean"),
    (lambda d: _set(d, ["nodes", 1, "type"], "Izhikevich"), "$.nodes[1].type", "unknown node"),
    (lambda d: _set(d, ["nodes", 1, "gain"], 1.0), "$.nodes[1].gain", "unknown field"),
    (lambda d: _del(d, ["nodes", 1, "theta"]), "$.nodes[1]", "missing field 'theta'"),
    (lambda d: _set(d, ["nodes"], d["nodes"][:3]), "$.nodes", "expected TanhReadout"),
    (lambda d: _set(d, ["nodes"], [d["nodes"][1], *d["nodes"]]), "$.nodes[0]",
     "expected PositionEncoder"),
    (lambda d: _set(d, ["nodes", 3, "u_max"], -3.3), "$.nodes[3].u_max", "> 0"),
    (lambda d: _set(d, ["meta"], []), "$.meta", "object"),
]


@pytest.mark.parametrize("mutate,path,words", CORPUS)
def test_malformed_corpus(mutate, path: str, words: str) -> None:
    text = json.dumps(mutate(_snn_dict()))
    with pytest.raises(IRError) as info:
        snnir.loads(text, source="bad.json")
    assert info.value.path == path, str(info.value)
    assert words in info.value.message
    line = str(info.value)
    assert "\n" not in line and line.startswith("bad.json: " + path)


@pytest.mark.parametrize("text,words", [
    (b"", "invalid JSON"),
    (b"{", "invalid JSON"),
    (b"\xff\xfe", "not UTF-8"),
    (b"[1, 2]", "expected a JSON object"),
    (b'{"format": "snnir", "version": 1, "kind": "pid", "dt": NaN, "nodes": []}',
     "NaN/Infinity"),
    (b'{"format": "snnir", "version": 1, "kind": "pid", "dt": 0.2, "nodes": [{"type": "PID",'
     b' "kp": 1e999, "ki": 0, "kd": 0}]}', "finite"),
    (b"[" * 100000, "invalid JSON"),
])
def test_bad_bytes(text: bytes, words: str) -> None:
    with pytest.raises(IRError) as info:
        snnir.loads(text)
    assert words in info.value.message


def test_ann_chain_shapes() -> None:
    d = json.loads(snnir.dumps(make_net("ann")))
    d["nodes"][1]["weights"] = [[1.0, 2.0]] * 2
    with pytest.raises(IRError) as info:
        snnir.from_dict(d)
    assert info.value.path == "$.nodes[1].weights"
    assert "receives 3" in info.value.message


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_give_network_or_ir_error(data: bytes) -> None:
    try:
        net = snnir.loads(data)
    except IRError as exc:
        assert exc.message and "\n" not in str(exc)
    else:
        snnir.validate(net)


json_values = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=5),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=20,
)


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(["kind", "dt", "nodes", "meta", "version"]), json_values)
def test_any_field_value_gives_network_or_ir_error(field: str, value) -> None:
    d = _snn_dict()
    d[field] = value
    try:
        snnir.from_dict(d)
    except IRError as exc:
        assert exc.path.startswith("$")


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 3), st.sampled_from(["weights", "theta", "tau_v", "alpha_v"]),
       json_values)
def test_any_node_value_gives_network_or_ir_error(node: int, field: str, value) -> None:
    d = _snn_dict()
    d["nodes"][node][field] = value
    try:
        snnir.from_dict(d)
    except IRError as exc:
        assert exc.path.startswith(f"$.nodes[{node}]") or exc.path == "$.nodes"


def test_schema_matches_examples() -> None:
    import jsonschema

    from snnir.schema import schema

    for kind in ("snn", "ann", "pid"):
        jsonschema.validate(json.loads(snnir.dumps(make_net(kind))), schema())
