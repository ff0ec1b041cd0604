"""The C99 kernel inside this process: the `c` and `c-fixed` backends (`fly --backend c`).

    compile(net, variant=None) -> Kernel     f64 for a float network, fixed for a quantized one
    compile_fixed(net) -> Kernel             a float SNN is quantized first (as reference-fixed)
    library(net, variant) -> Path            the network's shared library, built at first use
    cache_dir() -> Path                      where the libraries are kept

The kernel is the one `neuroblimp compile --target c` writes (`nb_net.c`, parameters baked in as
`static const` tables) plus a small shim (`nb_rt_*`: step and spike tallies, a loop over an
array) compiled by the machine's own C compiler into a shared library and called through
ctypes. No Rust, no wheel per platform: a Pi needs only `gcc` and `libc6-dev`.

Built, not shipped, because the parameters are part of the code and because the library must
use the calling convention of the Python that loads it: hard-float on Raspberry Pi OS (armhf,
built for ARMv6 + VFP), soft-float on Debian armel. The system compiler's defaults give the
first; on a soft-float userland whose CPU has VFP (a Pi on armel) the build adds
`-march=armv6 -mfpu=vfp -mfloat-abi=softfp`, VFP instructions behind the soft-float
convention, instead of armel's default ARMv5TE software floating point.

The cache (`$NEUROBLIMP_CACHE`, else `$XDG_CACHE_HOME/neuroblimp`, else `~/.cache/neuroblimp`;
libraries under `c/`) names each library by the SHA-256 of its sources, the compiler command and
the platform (`nb_<sha>.so`), so a network compiles once per machine and an edit to it builds a
new file. The compiler writes a temp file in the same folder, which is renamed into place:
another process sees the whole library or none.

Float64 semantics: the kernel does SPEC's operations in the reference's order, compiled with
`-ffp-contract=off`, and calls the C library's `tanh`; the result is bit for bit numpy's where
numpy's float64 tanh is the C library's (every ARM build, the Pi's included; numpy's AVX2 and
AVX-512 tanh on x86-64 differ from glibc's by up to 3 ulp). Fixed point is integer arithmetic
and equals `snnir.fixed` bit for bit everywhere.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nbcore.errors import UserError

#: Every build: C99, no a*b+c contracted into an FMA (the reference rounds the product first).
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared")
#: A soft-float ARM userland (Debian armel) on a CPU with VFP, as the Pi Zero's ARM1176JZF-S.
ARMEL_VFP_FLAGS: tuple[str, ...] = ("-march=armv6", "-mfpu=vfp", "-mfloat-abi=softfp")
#: Advice for a Pi (Raspberry Pi OS or Debian) without a compiler.
INSTALL_CC = "sudo apt install gcc libc6-dev"
#: Bump when the shim or the build changes in a way the sources do not show.
ABI = 1

SHIM = "nb_rt.c"
SHIM_SOURCE = r"""/* nb_rt.c: the ctypes face of nb_net.c (backends/c/runtime.py). */
#include <stdint.h>
#include <string.h>

#include "nb_net.h"

/* Tallies first, at offset 0, so Python reads them in place. */
typedef struct nb_rt {
    int64_t steps;        /* since the last reset */
    int64_t spikes;       /* hidden spikes since the last reset */
    int64_t last_spikes;  /* of the last step */
    nb_state s;
} nb_rt;

#ifdef NB_N_HIDDEN
static int64_t nb_rt_count(const nb_rt *r)
{
    int64_t n = 0;
    int i;
    for (i = 0; i < NB_N_HIDDEN; ++i)
        n += r->s.z[i];
    return n;
}
int nb_rt_hidden(void) { return NB_N_HIDDEN; }
#else
static int64_t nb_rt_count(const nb_rt *r) { (void)r; return 0; }
int nb_rt_hidden(void) { return 0; }
#endif

size_t nb_rt_size(void) { return sizeof(nb_rt); }

void nb_rt_reset(nb_rt *r)
{
    nb_reset(&r->s);
    r->steps = r->spikes = r->last_spikes = 0;
}

double nb_rt_step(nb_rt *r, double e)
{
    double u = (double)nb_step(&r->s, (nb_real)e);
    r->last_spikes = nb_rt_count(r);
    r->spikes += r->last_spikes;
    r->steps += 1;
    return u;
}

/* n steps; z (n * hidden bytes) may be NULL. */
void nb_rt_run(nb_rt *r, const double *e, double *u, unsigned char *z, int64_t n)
{
    int64_t k;
    for (k = 0; k < n; ++k) {
        u[k] = nb_rt_step(r, e[k]);
#ifdef NB_N_HIDDEN
        if (z != NULL)
            memcpy(z + k * NB_N_HIDDEN, r->s.z, NB_N_HIDDEN);
#endif
    }
    (void)z;
}

void nb_rt_spikes(const nb_rt *r, unsigned char *out)
{
#ifdef NB_N_HIDDEN
    memcpy(out, r->s.z, NB_N_HIDDEN);
#endif
    (void)r;
    (void)out;
}
"""


def cache_dir() -> Path:
    """`$NEUROBLIMP_CACHE`, else `$XDG_CACHE_HOME/neuroblimp`, else `~/.cache/neuroblimp`."""
    base = os.environ.get("NEUROBLIMP_CACHE")
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "neuroblimp"


def find_cc() -> str | None:
    """`$CC` if set, else `cc`, else `gcc` (the first on PATH)."""
    for name in ([os.environ["CC"]] if os.environ.get("CC") else []) + ["cc", "gcc"]:
        path = shutil.which(name)
        if path:
            return path
    return None


def _hwcap() -> int:
    """getauxval(AT_HWCAP): the CPU's features as the kernel (or qemu-user) reports them."""
    try:
        fn = ctypes.CDLL(None).getauxval
    except (OSError, AttributeError):
        return 0
    fn.restype, fn.argtypes = ctypes.c_ulong, [ctypes.c_ulong]
    return int(fn(16))


def platform_flags() -> tuple[str, ...]:
    """Extra flags for this machine: VFP behind the soft-float convention on armel (see the
    module doc); none elsewhere (the system compiler's defaults are the platform's)."""
    if sysconfig.get_config_var("MULTIARCH") != "arm-linux-gnueabi":
        return ()
    if not platform.machine().startswith(("armv6", "armv7", "armv8")):
        return ()
    hwcap_vfp = 1 << 6
    return ARMEL_VFP_FLAGS if _hwcap() & hwcap_vfp else ()


def _is_fixed(net: Any) -> bool:
    return getattr(net, "FORMAT", "snnir") != "snnir"


def sources(net: Any) -> dict[str, str]:
    """The kernel (as `compile --target c` writes it, with a fixed banner) and the shim."""
    from backends.c import SUPPORTED, codegen, fixed
    from nbcore import __version__

    prov = {"neuroblimp_version": __version__, "source": "the c backend (built at first use)",
            "created": "build time"}
    if _is_fixed(net):
        files = fixed.render(net, prov)
    else:
        if net.kind not in SUPPORTED:
            raise UserError(f"the C backend has no kernel for kind {net.kind!r}")
        files = codegen.render(net, prov)
    return {codegen.HEADER: files[codegen.HEADER], codegen.SOURCE: files[codegen.SOURCE],
            SHIM: SHIM_SOURCE}


def library(net: Any, *, cc: str | None = None, extra: Sequence[str] = ()) -> Path:
    """The shared library of `net`'s kernel, from the cache or built now (UserError when no
    compiler is found or the build fails)."""
    cc = cc or find_cc()
    if cc is None:
        raise UserError(f"no C compiler (cc or gcc) on PATH; install one: {INSTALL_CC}")
    files = sources(net)
    flags = [*CFLAGS, *platform_flags(), *extra]
    key = hashlib.sha256()
    for part in (f"abi {ABI}", os.path.basename(cc), " ".join(flags), platform.machine(),
                 str(sysconfig.get_config_var("MULTIARCH")), sys.platform):
        key.update(part.encode() + b"\0")
    for name in sorted(files):
        key.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    folder = cache_dir() / "c"
    lib = folder / f"nb_{key.hexdigest()[:32]}.so"
    if lib.exists():
        return lib
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the kernel cache ({exc.strerror}); set NEUROBLIMP_CACHE "
                        "to a writable folder", where=str(folder)) from None
    with tempfile.TemporaryDirectory(prefix="nb_c_src_") as src:
        for name, text in files.items():
            Path(src, name).write_text(text)
        fd, tmp = tempfile.mkstemp(prefix=f".{lib.name}.", suffix=".tmp", dir=folder)
        os.close(fd)
        cmd = [cc, *flags, "-I", src, "-o", tmp, str(Path(src, "nb_net.c")),
               str(Path(src, SHIM)), "-lm"]
        try:
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                first = (res.stderr.strip().splitlines() or ["no message"])[0]
                raise UserError(f"the C compiler failed ({' '.join(cmd[:1] + flags)}): {first}")
            os.replace(tmp, lib)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return lib


class Kernel:
    """A network's C kernel behind the controller protocol (snnir/protocol.py)."""

    latency = 0

    def __init__(self, net: Any, path: Path) -> None:
        self.net = net
        self.backend = "c-fixed" if _is_fixed(net) else "c"
        self.path = path
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as exc:
            raise UserError(f"cannot load the C kernel: {exc}", where=str(path)) from None
        self._lib = lib
        lib.nb_rt_size.restype = ctypes.c_size_t
        lib.nb_rt_hidden.restype = ctypes.c_int
        ptr, dbl, i64 = ctypes.c_void_p, ctypes.c_double, ctypes.c_int64
        for fn, args, res in ((lib.nb_rt_reset, [ptr], None), (lib.nb_rt_step, [ptr, dbl], dbl),
                              (lib.nb_rt_run, [ptr, ptr, ptr, ptr, i64], None),
                              (lib.nb_rt_spikes, [ptr, ptr], None)):
            fn.argtypes, fn.restype = args, res
        # doubles, so that the state is 8-byte aligned on every ABI; the pointer made once (a
        # c_void_p object is the cheapest argument for ctypes to convert, once per step)
        self._buf = (ctypes.c_double * -(-int(lib.nb_rt_size()) // 8))()
        self._ptr = ctypes.c_void_p(ctypes.addressof(self._buf))
        self._tally = np.frombuffer(self._buf, dtype=np.int64, count=3)   # a view, in place
        self._h = int(lib.nb_rt_hidden())
        self._c_step = lib.nb_rt_step
        self._counts0, self._counts1 = _counts(net)
        self.reset()

    def reset(self) -> None:
        self._lib.nb_rt_reset(self._ptr)

    def step(self, error: float) -> float:
        e = float(error)
        if not math.isfinite(e):
            raise ValueError(f"error must be finite, got {e!r}")
        return self._c_step(self._ptr, e)

    def _run(self, errors: Any, spikes: bool) -> tuple[np.ndarray, np.ndarray | None]:
        e = np.ascontiguousarray(np.asarray(errors, dtype=np.float64).ravel())
        bad = ~np.isfinite(e)
        if bad.any():
            raise ValueError(f"error must be finite, got {e[bad][0]!r}")
        u = np.empty_like(e)
        z = np.zeros((e.shape[0], self._h), dtype=np.uint8) if spikes and self._h else None
        self._lib.nb_rt_run(self._ptr, e.ctypes.data, u.ctypes.data,
                            None if z is None else z.ctypes.data, e.shape[0])
        return u, z

    def run(self, errors: Any) -> np.ndarray:
        return self._run(errors, False)[0]

    def run_record(self, errors: Any) -> dict[str, np.ndarray]:
        u, z = self._run(errors, True)
        out = {"u": u}
        if z is not None:
            out["spikes"] = z.astype(bool)
        return out

    @property
    def last_spikes(self) -> np.ndarray | None:
        """The last step's hidden spikes (an SNN after one step), else None."""
        if not self._h or self._tally[0] == 0:
            return None
        z = np.zeros(self._h, dtype=np.uint8)
        self._lib.nb_rt_spikes(self._ptr, z.ctypes.data)
        return z.astype(bool)

    def _counts(self, steps: int, spikes: int) -> dict[str, int]:
        # SPEC's per-step counts are affine in the step's spikes: c(s) = c(0) + s (c(1) - c(0))
        return {k: steps * v + spikes * (self._counts1[k] - v) for k, v in self._counts0.items()}

    def counters(self) -> dict[str, int]:
        return self._counts(int(self._tally[0]), int(self._tally[1]))

    def step_counters(self) -> dict[str, int]:
        if self._tally[0] == 0:
            return dict.fromkeys(self._counts0, 0)
        return self._counts(1, int(self._tally[2]))


def _counts(net: Any) -> tuple[dict[str, int], dict[str, int]]:
    """SPEC's op counts of one step with 0 and with 1 hidden spike."""
    if _is_fixed(net):
        from snnir.fixed import fixed_counts

        n_edges, h = int(net.edges.shape[0]), int(net.n_hidden)
        return fixed_counts(n_edges, h, 0), fixed_counts(n_edges, h, 1)
    from snnir.reference import OpCounts

    ops = OpCounts(net)
    return ops.per_step(0), ops.per_step(1)


def compile(net: Any, variant: str | None = None, *, cc: str | None = None,  # noqa: A001
            **_: Any) -> Kernel:
    """The `c` backend: `net`'s kernel in this process (`variant` f64 or fixed, by default the
    network's own: fixed for a quantized network)."""
    variant = variant or ("fixed" if _is_fixed(net) else "f64")
    if variant not in ("f64", "fixed"):
        raise UserError(f"the c backend runs f64 or fixed, not {variant!r}")
    if variant == "fixed" and not _is_fixed(net):
        if getattr(net, "kind", None) != "snn":
            raise UserError(f"fixed point is defined for SNNs only, not {net.kind!r} networks")
        from snnir.quantize import quantize

        net = quantize(net)      # as reference-fixed does
    elif variant == "f64" and _is_fixed(net):
        raise UserError("a quantized (snnir-fixed) network runs in fixed point: use --backend "
                        "c-fixed")
    return Kernel(net, library(net, cc=cc))


__all__ = ["ABI", "ARMEL_VFP_FLAGS", "CFLAGS", "INSTALL_CC", "Kernel", "cache_dir", "compile",
           "find_cc", "library", "platform_flags", "sources"]
