"""The `c` and `c-fixed` backends: the C99 kernel built as a shared library and called through
ctypes (backends/c/runtime.py), against the numpy reference and `snnir.fixed`, bit for bit."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import types

import numpy as np
import pytest
from conftest import ROOT, make_net, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from backends.c import ARM_CC, runtime
from nbcore.errors import UserError
from snnir import fixed, reference

pytestmark = pytest.mark.skipif(runtime.find_cc() is None, reason="no C compiler")

KINDS = ("snn", "ann", "pid")


def genomes(kind: str) -> st.SearchStrategy[np.ndarray]:
    lay = snnir.layout(kind)
    return st.tuples(*[st.floats(float(lo), float(hi), allow_nan=False)
                       for lo, hi in zip(lay.low, lay.high)]).map(np.array)


def error_arrays(n: int = 300) -> st.SearchStrategy[np.ndarray]:
    """Errors around the encoder's edges (ties included) and far outside them."""
    edge = st.sampled_from(snnir.PAPER_EDGES)
    wide = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
    return st.lists(st.one_of(edge, wide), min_size=1, max_size=n).map(np.array)


def libm_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """The reference with the C library's tanh, which is numpy's own on the Pi (no SIMD tanh on
    ARMv6) but not on x86-64 with AVX2/AVX-512 (numpy's differs from glibc's by up to 3 ulp).
    Everything else in the reference is unchanged."""
    tanh = np.frompyfunc(math.tanh, 1, 1)
    shim = types.SimpleNamespace(**{k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
    shim.tanh = lambda x: np.asarray(tanh(x), dtype=np.float64)
    monkeypatch.setattr(reference, "np", shim)


def assert_same_controller(ctl, ref, e: np.ndarray) -> None:
    want = ref.run_record(e)
    got = np.array([ctl.step(x) for x in e])
    np.testing.assert_array_equal(got, want["u"])
    assert ctl.counters() == ref.counters()
    assert ctl.step_counters() == ref.step_counters()
    if "spikes" in want:
        np.testing.assert_array_equal(ctl.last_spikes, want["spikes"][-1])
    ctl.reset()
    rec = ctl.run_record(e)
    np.testing.assert_array_equal(rec["u"], want["u"])
    assert sorted(rec) == sorted(want)
    if "spikes" in want:
        np.testing.assert_array_equal(rec["spikes"], want["spikes"])
    assert ctl.counters() == ref.counters()


@settings(max_examples=15, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_f64_is_the_reference_bit_for_bit(kind, data) -> None:
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    e = data.draw(error_arrays())
    with pytest.MonkeyPatch.context() as m:
        libm_reference(m)
        ref = reference.compile(net)
        ref.run_record(e)          # fills the counters of the step path
        ref.reset()
        assert_same_controller(runtime.compile(net), ref, e)


def test_f64_equals_numpy_where_numpy_tanh_is_libm() -> None:
    """Without the shim: PID always (no tanh); SNN/ANN where numpy's tanh is the C library's."""
    x = np.random.default_rng(1).normal(0.0, 2.0, 5000)
    libm = np.array_equal(np.tanh(x), np.array([math.tanh(v) for v in x]))
    e = np.random.default_rng(2).normal(0.0, 0.6, 2000)
    for kind in KINDS if libm else ("pid",):
        net = make_net(kind, seed=4)
        np.testing.assert_array_equal(runtime.compile(net).run(e), reference.compile(net).run(e))


@settings(max_examples=10, deadline=None)
@given(data=st.data())
def test_fixed_is_snnir_fixed_bit_for_bit(data) -> None:
    quantize = pytest.importorskip("snnir.quantize").quantize
    qnet = quantize(snnir.from_genome("snn", data.draw(genomes("snn"))))
    e = data.draw(error_arrays())
    ref = fixed.compile(qnet)
    ref.run_record(e)
    ref.reset()
    ctl = runtime.compile(qnet)
    assert ctl.backend == "c-fixed"
    assert_same_controller(ctl, ref, e)


def test_c_fixed_quantizes_a_float_snn_as_reference_fixed() -> None:
    net = make_net("snn", seed=2)
    e = np.random.default_rng(3).normal(0.0, 0.6, 500)
    np.testing.assert_array_equal(runtime.compile(net, "fixed").run(e), fixed.compile(net).run(e))
    with pytest.raises(UserError, match="SNNs only"):
        runtime.compile(make_net("pid"), "fixed")
    with pytest.raises(UserError, match="c-fixed"):
        runtime.compile(pytest.importorskip("snnir.quantize").quantize(net), "f64")


def test_non_finite_errors_raise() -> None:
    ctl = runtime.compile(make_net("snn"))
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="finite"):
            ctl.step(bad)
        with pytest.raises(ValueError, match="finite"):
            ctl.run([0.1, bad])
    assert ctl.counters()["steps"] == 0 and ctl.last_spikes is None


def test_cache_by_digest_atomic_and_reused(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("NEUROBLIMP_CACHE", str(tmp_path / "cache"))
    a, b = make_net("snn", seed=1), make_net("snn", seed=2)
    lib_a = runtime.library(a)
    assert lib_a.parent == tmp_path / "cache" / "c" and lib_a.name.startswith("nb_")
    stamp = lib_a.stat().st_mtime_ns
    assert runtime.library(make_net("snn", seed=1)) == lib_a                       # same net
    assert lib_a.stat().st_mtime_ns == stamp                                        # not rebuilt
    assert runtime.library(b) != lib_a
    assert sorted(p.name for p in lib_a.parent.iterdir()) == sorted(
        [lib_a.name, runtime.library(b).name])                                       # no temps


def test_cache_location(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("NEUROBLIMP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert runtime.cache_dir() == tmp_path / "xdg" / "neuroblimp"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert runtime.cache_dir() == tmp_path / ".cache" / "neuroblimp"


def test_no_compiler_and_a_failing_one_say_what_to_do(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("NEUROBLIMP_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(UserError, match="sudo apt install gcc libc6-dev"):
        runtime.compile(make_net("pid"))
    bad = tmp_path / "badcc"
    bad.write_text("#!/bin/sh\necho 'badcc: error: no' >&2\nexit 1\n")
    bad.chmod(0o755)
    with pytest.raises(UserError, match="the C compiler failed.*badcc: error"):
        runtime.compile(make_net("pid"), cc=str(bad))
    assert list((tmp_path / "cache" / "c").iterdir()) == []          # no library, no temp


def test_armel_flags_only_on_a_soft_float_arm_with_vfp(monkeypatch) -> None:
    assert runtime.platform_flags() == () or runtime.platform_flags() == runtime.ARMEL_VFP_FLAGS
    cfg = {"MULTIARCH": "arm-linux-gnueabi"}
    monkeypatch.setattr(runtime.sysconfig, "get_config_var", lambda k: cfg.get(k))
    monkeypatch.setattr(runtime.platform, "machine", lambda: "armv6l")
    monkeypatch.setattr(runtime, "_hwcap", lambda: 1 << 6)
    assert runtime.platform_flags() == runtime.ARMEL_VFP_FLAGS
    monkeypatch.setattr(runtime, "_hwcap", lambda: 0)                  # an ARMv6 without VFP
    assert runtime.platform_flags() == ()
    cfg["MULTIARCH"] = "arm-linux-gnueabihf"                           # Raspberry Pi OS: defaults
    monkeypatch.setattr(runtime, "_hwcap", lambda: 1 << 6)
    assert runtime.platform_flags() == ()


def test_the_pi_build_cross_compiles_for_armv6_softfp(tmp_path) -> None:
    """What the Pi's gcc compiles (armel flags), cross-built here: ARMv6, VFP inside, the
    soft-float calling convention at the edges (qemu runs it in make pi-check)."""
    if shutil.which(ARM_CC) is None or shutil.which("arm-linux-gnueabi-readelf") is None:
        if os.environ.get("CI"):
            pytest.fail(f"CI must have {ARM_CC} (.ci/run installs it)")
        pytest.skip(f"{ARM_CC} not installed")
    for net in (make_net("snn"), pytest.importorskip("snnir.quantize").quantize(make_net("snn"))):
        src = runtime.sources(net)
        for name, text in src.items():
            (tmp_path / name).write_text(text)
        lib = tmp_path / "k.so"
        subprocess.run([ARM_CC, *runtime.CFLAGS, *runtime.ARMEL_VFP_FLAGS, "-Wall", "-Wextra",
                        "-Werror", "-I", str(tmp_path), "-o", str(lib), str(tmp_path / "nb_net.c"),
                        str(tmp_path / runtime.SHIM), "-lm"], check=True)
        attrs = subprocess.run(["arm-linux-gnueabi-readelf", "-A", str(lib)], check=True,
                               capture_output=True, text=True).stdout
        assert "Tag_CPU_arch: v6" in attrs and "VFPv2" in attrs
        assert "Tag_ABI_VFP_args" not in attrs          # base (soft-float) argument passing


def test_infer_cli_c_and_c_fixed(tmp_path) -> None:
    e = np.random.default_rng(5).normal(0.0, 0.6, 200)
    csv = tmp_path / "e.csv"
    csv.write_text("error\n" + "\n".join(repr(float(x)) for x in e) + "\n")
    pid = ROOT / "examples" / "pid.json"
    r = run_cli("infer", str(pid), "--errors", str(csv), "--backend", "c", "-o",
                str(tmp_path / "c.csv"), "--json")
    assert r.returncode == 0, r.stderr
    from nbcore.fileio import read_csv

    np.testing.assert_array_equal(read_csv(tmp_path / "c.csv")["u"],
                                  reference.compile(snnir.load(pid)).run(e))
    snn = ROOT / "examples" / "snn.json"
    r = run_cli("infer", str(snn), "--errors", str(csv), "--backend", "c-fixed", "-o",
                str(tmp_path / "q.csv"))
    assert r.returncode == 0, r.stderr
    got = read_csv(tmp_path / "q.csv", numeric=False)
    want = fixed.compile(snnir.load(snn)).run_record(e)
    np.testing.assert_array_equal(got["u"].astype(float), want["u"])
    assert got["spikes"][7] == "".join("1" if s else "0" for s in want["spikes"][7])
