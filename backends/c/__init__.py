"""C99 backend: a freestanding kernel for one network, plus a stdin/stdout driver.

    write_target(net, dir) -> dict     `neuroblimp compile NET.json --target c -o DIR`
    build(dir, variant=..., cc=...)    compile the driver (f64, f32, or the fixed-point variant)
    compile(net, variant="f64")        a controller that runs the built driver (tests, bench)

`DIR` holds `nb_net.h` (state struct, `nb_reset`, `nb_step`), `nb_net.c` (the kernel, parameters
as `static const` tables), `main.c` (reads one error per line, prints one u per line with
`%.17g`) and a `Makefile`. `cc -std=c99 -I DIR DIR/*.c -lm` builds the driver. A quantized
(`snnir-fixed`) network gives the fixed-point kernel, integer only (`backends.c.fixed`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nbcore.errors import UserError

#: The snnir kinds the float kernel supports.
SUPPORTED: frozenset[str] = frozenset({"snn", "ann", "pid"})
#: Variants of `build` / `compile`: float64, float32, fixed point (quantized IR).
VARIANTS: tuple[str, ...] = ("f64", "f32", "fixed")
#: Flags of every build: C99, no contraction of a*b+c into an FMA.
CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic",
                           "-ffp-contract=off")
#: The Pi Zero W's ARM1176 (ARMv6, VFPv2), Debian armel cross compiler.
ARM_CC = "arm-linux-gnueabi-gcc"
ARM_FLAGS: tuple[str, ...] = ("-march=armv6", "-marm", "-mfpu=vfp", "-mfloat-abi=softfp",
                              "-static")
QEMU_ARM: tuple[str, ...] = ("qemu-arm", "-cpu", "arm1176")


def _is_fixed(net: Any) -> bool:
    return getattr(net, "FORMAT", "snnir") != "snnir"


def render(net: Any, **opts: Any) -> dict[str, str]:
    """The files of `net`'s kernel, by name (not written)."""
    from nbcore.provenance import provenance

    prov = provenance(**opts)
    if _is_fixed(net):
        from backends.c import fixed

        return fixed.render(net, prov)
    from backends.c import codegen

    if net.kind not in SUPPORTED:
        raise UserError(f"the C backend has no kernel for kind {net.kind!r}")
    return codegen.render(net, prov)


def write_target(net: Any, out_path: str | os.PathLike[str], **opts: Any) -> dict[str, Any]:
    """Write the kernel, driver and Makefile of `net` into the folder `out_path`."""
    from nbcore.fileio import write_text

    out = Path(out_path)
    if out.exists() and not out.is_dir():
        raise UserError("the C target writes a folder, and this path is a file", where=str(out))
    files = render(net, **opts)
    for name, text in files.items():
        write_text(out / name, text)
    return {"kind": net.kind, "variant": "fixed" if _is_fixed(net) else "float",
            "files": sorted(files),
            "build": f"cc -std=c99 -I {out} {out}/*.c -lm   (or: make -C {out})"}


def build(folder: str | os.PathLike[str], *, variant: str = "f64", cc: str = "cc",
          extra: Sequence[str] = (), output: str | None = None) -> Path:
    """Compile the driver in `folder`; returns the executable's path."""
    if variant not in VARIANTS:
        raise UserError(f"unknown variant {variant!r} (choose from {', '.join(VARIANTS)})")
    folder = Path(folder)
    exe = folder / (output or f"nb_driver_{variant}" + (".arm" if cc == ARM_CC else ""))
    flags = list(CFLAGS) + (["-DNB_F32"] if variant == "f32" else [])
    if cc == ARM_CC:
        flags += ARM_FLAGS
    cmd = [cc, *flags, *extra, "-I", str(folder), "-o", str(exe),
           *sorted(str(p) for p in folder.glob("*.c")), "-lm"]
    if shutil.which(cc) is None:
        raise UserError(f"C compiler {cc!r} not found")
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr}")
    return exe


def run_driver(exe: str | os.PathLike[str], errors: Any, *,
               runner: Sequence[str] = (), timeout: float = 120) -> np.ndarray:
    """Pipe errors through a built driver (`runner` e.g. QEMU_ARM); u per step."""
    text = "".join(f"{float(e)!r}\n" for e in np.asarray(errors, dtype=np.float64).ravel())
    res = subprocess.run([*runner, str(exe)], input=text, capture_output=True, text=True,
                         timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"{exe} exited {res.returncode}: {res.stderr.strip()}")
    return np.array([float(x) for x in res.stdout.split()], dtype=np.float64)


class CController:
    """`net` compiled to C and run as a process per `run()` (tests and benchmarks)."""

    backend = "c"
    latency = 0

    def __init__(self, net: Any, variant: str = "f64", cc: str = "cc",
                 runner: Sequence[str] = ()) -> None:
        self.net = net
        self.variant = variant
        self._dir = tempfile.TemporaryDirectory(prefix="nb_c_")
        write_target(net, self._dir.name)
        self.exe = build(self._dir.name, variant=variant, cc=cc)
        self.runner = tuple(runner)

    @property
    def folder(self) -> Path:
        return Path(self._dir.name)

    def run(self, errors: Any) -> np.ndarray:
        return run_driver(self.exe, errors, runner=self.runner)


def compile(net: Any, variant: str | None = None, **opts: Any) -> CController:  # noqa: A001
    """Build `net`'s driver with the system C compiler (`variant` f64, f32 or fixed)."""
    if variant is None:
        variant = "fixed" if _is_fixed(net) else "f64"
    if (variant == "fixed") != _is_fixed(net):
        raise UserError("the fixed variant takes a quantized (snnir-fixed) network, and the "
                        "float variants a float one")
    return CController(net, variant, **opts)


__all__ = ["ARM_CC", "ARM_FLAGS", "CFLAGS", "QEMU_ARM", "SUPPORTED", "VARIANTS", "CController",
           "build", "compile", "render", "run_driver", "write_target"]
