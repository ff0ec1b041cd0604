"""The C99 kernel: gcc builds against the reference (float64, 1e-9), the f32 variant against a
float32 model of SPEC (1e-6), the Rust kernel when it is built, and the ARM1176 build under
qemu. The ARM part skips only on a developer machine without the cross compiler, never on CI."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
from conftest import make_net, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from backends import c as bc
from snnir import reference

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")

F64_TOL = 1e-9
F32_TOL = 1e-6
KINDS = ("snn", "ann", "pid")


def genomes(kind: str) -> st.SearchStrategy[np.ndarray]:
    lay = snnir.layout(kind)
    return st.tuples(*[st.floats(float(lo), float(hi), allow_nan=False)
                       for lo, hi in zip(lay.low, lay.high)]).map(np.array)


def errors_for(seed: int, n: int = 1000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 0.6, n)
    e[::37] = 0.1
    e[5::41] = -0.4
    e[7::53] = 3.0
    return e


# ---------------------------------------------------------------------------- float32 model


def _libm_tanhf():
    """glibc's tanhf (what the C kernel calls; numpy's float32 tanh rounds differently)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("m")
    if name is None:
        return lambda x: np.tanh(np.float32(x))
    fn = ctypes.CDLL(name).tanhf
    fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float]
    return lambda x: np.float32(fn(float(x)))


TANHF = _libm_tanhf()


def f32_model(net: snnir.Network, errors: np.ndarray) -> np.ndarray:
    """SPEC in float32: parameters rounded once from float64 (alpha_v * W_in folded first)."""
    f = np.float32
    es = np.asarray(errors, dtype=np.float64).astype(f)
    out = np.empty(es.shape[0], dtype=np.float64)
    if net.kind == "snn":
        enc, lif, tr, ro = net.nodes
        edges = enc.edges.astype(f)
        aw = (lif.alpha_v[:, None] * lif.weights).astype(f)
        theta, tau_v = lif.theta.astype(f), lif.tau_v.astype(f)
        tau_t, alpha_t = tr.tau_t.astype(f), tr.alpha_t.astype(f)
        w, u_max = ro.weights.astype(f), f(ro.u_max)
        v = np.zeros(aw.shape[0], dtype=f)
        x = np.zeros(aw.shape[0], dtype=f)
        for k, e in enumerate(es):
            j = int(np.sum(e >= edges))
            v = tau_v * v + aw[:, j]
            z = v >= theta
            v = np.where(z, f(0), v)
            x = np.where(z, tau_t * x + alpha_t, tau_t * x)
            acc = w[0] * x[0]
            for i in range(1, w.shape[0]):
                acc = f(acc + w[i] * x[i])
            out[k] = float(u_max * TANHF(acc))
    elif net.kind == "ann":
        layers = [(n.weights.astype(f), n.bias.astype(f)) for n in net.nodes]
        u_max = f(net.u_max)
        for k, e in enumerate(es):
            h = np.array([e], dtype=f)
            for li, (wl, bl) in enumerate(layers):
                acc = wl[:, 0] * h[0]
                for j in range(1, wl.shape[1]):
                    acc = acc + wl[:, j] * h[j]
                y = acc + bl
                h = np.array([TANHF(t) for t in y], dtype=f) if li < len(layers) - 1 else y
            out[k] = float(np.clip(h[0], -u_max, u_max))
    else:
        p = net.nodes[0]
        kp, ki, kd, dt, u_max = (f(p.kp), f(p.ki), f(p.kd), f(net.dt), f(p.u_max))
        integral, ep = f(0), None
        for k, e in enumerate(es):
            ep = e if ep is None else ep
            i_new = f(integral + f(f(ki * dt) * f(e + ep)) / f(2))
            u_star = f(f(kp * e) + f(f(kd * f(e - ep)) / dt)) + i_new
            u = min(max(u_star, -u_max), u_max)
            if u == u_star:
                integral = i_new
            ep = e
            out[k] = float(u)
    return out


# ---------------------------------------------------------------------------- host builds


@settings(max_examples=20, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.data(), seed=st.integers(0, 2**16))
def test_f64_matches_reference(kind: str, data: st.DataObject, seed: int) -> None:
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    e = errors_for(seed)
    u = bc.compile(net, "f64").run(e)
    np.testing.assert_allclose(u, reference.compile(net).run(e), rtol=0, atol=F64_TOL)


@settings(max_examples=12, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.data(), seed=st.integers(0, 2**16))
def test_f32_matches_float32_model(kind: str, data: st.DataObject, seed: int) -> None:
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    e = errors_for(seed)
    u = bc.compile(net, "f32").run(e)
    np.testing.assert_allclose(u, f32_model(net, e), rtol=0, atol=F32_TOL)


def test_paper_sized_networks_on_long_runs(kind: str) -> None:
    net = make_net(kind, seed=5)
    e = errors_for(11, 5000)
    np.testing.assert_allclose(bc.compile(net).run(e), reference.compile(net).run(e),
                               rtol=0, atol=F64_TOL)


def _cpu():
    try:
        import backends.cpu as cpu
    except ImportError:
        return None
    return cpu if getattr(cpu, "AVAILABLE", False) else None


@pytest.mark.parametrize("mode,tol", [("f64", F64_TOL), ("f32", F32_TOL)])
def test_matches_rust_kernel(kind: str, mode: str, tol: float) -> None:
    cpu = _cpu()
    if cpu is None:
        pytest.skip("backends.cpu (the Rust kernel) is not built")
    net = make_net(kind, seed=7)
    e = errors_for(2, 2000)
    rust = np.asarray(cpu.compile(net, mode=mode).run(e), dtype=np.float64)
    np.testing.assert_allclose(bc.compile(net, mode).run(e), rust, rtol=0, atol=tol)


# ---------------------------------------------------------------------------- what ships


def test_cli_folder_builds_with_plain_cc_and_make(tmp_path) -> None:
    src = tmp_path / "snn.json"
    snnir.save(make_net("snn", seed=1), src)
    out = tmp_path / "kern"
    r = run_cli("compile", str(src), "--target", "c", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["Makefile", "main.c", "nb_net.c",
                                                     "nb_net.h"]
    cc = shutil.which("cc") or "gcc"
    subprocess.run([cc, "-std=c99", "-I", str(out), *map(str, sorted(out.glob("*.c"))),
                    "-lm", "-o", str(tmp_path / "plain")], check=True)
    e = errors_for(4, 300)
    np.testing.assert_allclose(bc.run_driver(tmp_path / "plain", e),
                               reference.compile(make_net("snn", seed=1)).run(e), atol=F64_TOL)
    if shutil.which("make"):
        subprocess.run(["make", "-s", "-C", str(out), "all", "f32"], check=True,
                       capture_output=True)
        assert (out / "nb_driver").exists() and (out / "nb_driver_f32").exists()


def test_driver_rejects_bad_lines(tmp_path) -> None:
    ctl = bc.compile(make_net("pid"))
    for bad in ("abc\n", "nan\n", "1.0 2.0\n", "inf\n"):
        r = subprocess.run([str(ctl.exe)], input="0.5\n" + bad, capture_output=True, text=True)
        assert r.returncode == 2 and "stdin:2:" in r.stderr
    r = subprocess.run([str(ctl.exe)], input="0.5\n\n  0.25  \n", capture_output=True, text=True)
    assert r.returncode == 0 and len(r.stdout.split()) == 2


@pytest.mark.parametrize("variant", ["f64", "f32"])
def test_freestanding_kernel_object(tmp_path, kind: str, variant: str) -> None:
    """nb_net.o: no writable data (no globals), and only tanh/tanhf from outside (no malloc)."""
    if shutil.which("nm") is None or shutil.which("size") is None:
        pytest.skip("binutils missing")
    bc.write_target(make_net(kind), tmp_path)
    obj = tmp_path / "nb_net.o"
    flags = list(bc.CFLAGS) + (["-DNB_F32"] if variant == "f32" else [])
    subprocess.run(["gcc", *flags, "-c", "-I", str(tmp_path), str(tmp_path / "nb_net.c"),
                    "-o", str(obj)], check=True)
    undef = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True).stdout.split()
    names = {u for u in undef if u != "U"}
    allowed = {"tanh", "tanhf"} if kind != "pid" else set()
    assert names <= allowed, names
    text, data, bss = subprocess.run(["size", str(obj)], capture_output=True,
                                     text=True).stdout.splitlines()[1].split()[:3]
    assert int(data) == 0 and int(bss) == 0
    src = (tmp_path / "nb_net.c").read_text() + (tmp_path / "nb_net.h").read_text()
    assert "malloc" not in src and "stdio" not in src


# ---------------------------------------------------------------------------- ARM1176


def _arm_or_skip() -> None:
    missing = [t for t in (bc.ARM_CC, bc.QEMU_ARM[0]) if shutil.which(t) is None]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI must have {', '.join(missing)} (.ci/run installs them)")
        pytest.skip(f"{', '.join(missing)} not installed (apt-get install gcc-arm-linux-gnueabi "
                    "libc6-dev-armel-cross qemu-user)")


@pytest.mark.parametrize("variant", ["f64", "f32"])
def test_arm1176_under_qemu(kind: str, variant: str) -> None:
    _arm_or_skip()
    net = make_net(kind, seed=3)
    e = errors_for(8, 1000)
    ctl = bc.compile(net, variant, cc=bc.ARM_CC, runner=bc.QEMU_ARM)
    u = ctl.run(e)
    if variant == "f64":
        np.testing.assert_allclose(u, reference.compile(net).run(e), rtol=0, atol=F64_TOL)
        if kind == "pid":   # no libm at all: bit for bit with the host build
            np.testing.assert_array_equal(u, bc.compile(net, "f64").run(e))
    else:   # glibc's tanhf rounds the same on armel and x86-64
        np.testing.assert_allclose(u, f32_model(net, e), rtol=0, atol=F32_TOL)
        np.testing.assert_array_equal(u, bc.compile(net, "f32").run(e))


@settings(max_examples=6, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_arm1176_hypothesis_genomes(kind: str, data: st.DataObject) -> None:
    _arm_or_skip()
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    e = errors_for(9, 1000)
    u = bc.compile(net, "f64", cc=bc.ARM_CC, runner=bc.QEMU_ARM).run(e)
    np.testing.assert_allclose(u, reference.compile(net).run(e), rtol=0, atol=F64_TOL)


# ---------------------------------------------------------------------------- fixed point


def _quantize():
    return pytest.importorskip("snnir.quantize")


def int_model(qnet, errors: np.ndarray) -> np.ndarray:
    """The quantized step in Python integers (Lava's rules; snnir/quantize.py)."""
    f = qnet.flat()
    edges, w_q, hid, a_q, trs = f.edges, f.w_q, f.hidden, f.a_q, f.traces
    w_out, shift, lut = [int(v) for v in f.w_out_q], int(f.shift), f.lut
    scale = float(f.u_max) / 32767.0
    big = 2**23

    def decay(x: int, d: int) -> int:
        p = x * (4096 - d)
        return (1 if p > 0 else -1 if p < 0 else 0) * (abs(p) >> 12)

    def comp(u: int, v: int, a: int, g) -> tuple[int, int, bool]:
        du, dv, vth, bias, _ = (int(t) for t in g)
        x = decay(u, du + 1) + (a << 6)
        w = x - 2 * big if x > big else x
        u = x + 2 * big if w <= -big else w
        v = min(max(decay(v, dv) + u + bias, -big + 1), big - 1)
        z = v > (vth << 6)
        return u, 0 if z else v, z

    def wshift(a: int, e: int) -> int:
        return a << e if e > 0 else a >> -e

    h = len(w_out)
    u, v, ut, x = [0] * h, [0] * h, [0] * h, [0] * h
    out = []
    for e in errors:
        j = int(np.searchsorted(edges, e, side="right"))
        for i in range(h):
            u[i], v[i], z = comp(u[i], v[i], wshift(int(w_q[i, j]), int(hid[i, 4])), hid[i])
            a = wshift(int(a_q[i]), int(trs[i, 4])) if z else 0
            ut[i], x[i], _ = comp(ut[i], x[i], a, trs[i])
        acc = sum(w * xi for w, xi in zip(w_out, x))
        idx = (acc + (1 << (shift - 1))) >> shift if shift > 0 else acc
        idx = min(max(idx, -(len(lut) - 1)), len(lut) - 1)
        t = int(lut[abs(idx)]) * (1 if idx > 0 else -1 if idx < 0 else 0)
        out.append(t * scale)
    return np.array(out)


@settings(max_examples=10, deadline=None)
@given(data=st.data(), seed=st.integers(0, 2**16))
def test_fixed_is_bit_exact(data: st.DataObject, seed: int) -> None:
    q = _quantize()
    qnet = q.quantize(snnir.from_genome("snn", data.draw(genomes("snn"))))
    e = errors_for(seed)
    u = bc.compile(qnet).run(e)
    np.testing.assert_array_equal(u, int_model(qnet, e))
    cpu = _cpu()
    if cpu is not None:
        np.testing.assert_array_equal(u, np.asarray(cpu.compile(qnet, mode="fixed").run(e)))


def test_fixed_matches_snnir_fixed_reference() -> None:
    q = _quantize()
    fixed = pytest.importorskip("snnir.fixed")
    qnet = q.quantize(make_net("snn", seed=6))
    e = errors_for(6, 2000)
    np.testing.assert_array_equal(bc.compile(qnet).run(e),
                                  np.asarray(fixed.compile(qnet).run(e), dtype=np.float64))


def test_fixed_kernel_is_integer_only_and_free_of_ub(tmp_path) -> None:
    q = _quantize()
    qnet = q.quantize(make_net("snn"))
    bc.write_target(qnet, tmp_path)
    obj = tmp_path / "nb_net.o"
    subprocess.run(["gcc", *bc.CFLAGS, "-c", "-I", str(tmp_path), str(tmp_path / "nb_net.c"),
                    "-o", str(obj)], check=True)
    syms = set(subprocess.run(["nm", "-u", str(obj)], capture_output=True,
                              text=True).stdout.split()) - {"U"}
    assert not syms, syms
    assert "#include <math.h>" not in (tmp_path / "nb_net.c").read_text()
    try:
        exe = bc.build(tmp_path, variant="fixed", output="ubsan",
                       extra=["-fsanitize=undefined", "-fno-sanitize-recover=all"])
    except RuntimeError:
        pytest.skip("no UBSan runtime")
    e = errors_for(5, 1000) * 10.0
    np.testing.assert_array_equal(bc.run_driver(exe, e), int_model(qnet, e))


def test_fixed_from_the_cli_and_on_arm1176(tmp_path) -> None:
    q = _quantize()
    qnet = q.quantize(make_net("snn", seed=8))
    src = tmp_path / "net.fixed.json"
    q.save(qnet, src)
    out = tmp_path / "kern"
    r = run_cli("compile", str(src), "--target", "c", "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    e = errors_for(12, 1000)
    want = int_model(qnet, e)
    np.testing.assert_array_equal(bc.run_driver(bc.build(out), e), want)
    _arm_or_skip()
    arm = bc.build(out, variant="fixed", cc=bc.ARM_CC)
    np.testing.assert_array_equal(bc.run_driver(arm, e, runner=bc.QEMU_ARM), want)
