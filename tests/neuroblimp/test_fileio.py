"""Atomic writes, CSV with provenance, and one-line CSV errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nbcore.errors import MissingExtra, UserError, require
from nbcore.fileio import atomic_open, read_csv, write_csv, write_json


def test_atomic_write_keeps_old_file_on_failure(tmp_path) -> None:
    p = tmp_path / "f.json"
    write_json(p, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_open(p) as fh:
            fh.write('{"a": 2')
            raise RuntimeError("crash mid-write")
    assert json.loads(p.read_text()) == {"a": 1}
    assert [x.name for x in tmp_path.iterdir()] == ["f.json"]  # no temp file left


def test_write_json_refuses_nan(tmp_path) -> None:
    with pytest.raises(ValueError):
        write_json(tmp_path / "x.json", {"a": float("nan")})
    assert not (tmp_path / "x.json").exists()


def test_csv_round_trip_exact(tmp_path) -> None:
    p = tmp_path / "t.csv"
    x = np.random.default_rng(0).normal(size=20)
    write_csv(p, ["k", "x", "note"], [(i, v, None) for i, v in enumerate(x)], seed=3)
    text = p.read_text()
    assert "# seed: 3" in text and "# git_commit:" in text
    t = read_csv(p, required=["k", "x"])
    np.testing.assert_array_equal(t["x"], x)
    assert np.isnan(t["note"]).all()
    assert t["__line__"][0] == text.splitlines().index("k,x,note") + 2


@pytest.mark.parametrize("text,words,line", [
    ("", "no header", None),
    ("a,b\n1,2\n", "missing column(s) error", 1),
    ("error,b\n1,2\n3\n", "expected 2 fields", 3),
    ("error\n1\nx\n", "not a number", 3),
])
def test_csv_errors(tmp_path, text: str, words: str, line) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(UserError) as info:
        read_csv(p, required=["error"])
    assert words in str(info.value)
    if line:
        assert f"{p}:{line}" in str(info.value)


def test_require_names_the_extra() -> None:
    with pytest.raises(MissingExtra) as info:
        require("surely_not_installed_pkg", "lava")
    assert "pip install 'neuroblimp[lava]'" in str(info.value)
    assert require("json", "x").dumps(1) == "1"
