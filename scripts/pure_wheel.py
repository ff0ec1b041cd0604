"""Build the pure-Python wheel (`neuroblimp-VERSION-py3-none-any.whl`) without Rust.

    python scripts/pure_wheel.py [--out dist]          (`make wheels` runs it beside maturin)

The same packages, data files and metadata as the maturin wheel (`pyproject.toml`'s
`[project]` and `[tool.maturin]`), minus the Rust extension `backends.cpu._native` and the
Rust sources: what a Pi Zero (ARMv6, for which there is no Rust wheel) installs. There the
compiled kernel is `--backend c` (the system C compiler builds it at first use) and
`--backend cpu` falls back. Written by hand with `zipfile` (PEP 427: files, `METADATA`, `WHEEL`,
`entry_points.txt`, `RECORD`), so the build needs nothing but Python; entries are sorted and
dated 1980-01-01 (or `$SOURCE_DATE_EPOCH`), so the same tree gives the same bytes.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import os
import sys
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TAG = "py3-none-any"
#: Not in the pure wheel: the extension, its stub and the Rust crates.
EXCLUDE_PREFIXES = ("backends/cpu/kernel/", "backends/cpu/bindings/")
EXCLUDE_NAMES = ("_native.pyi",)
EXCLUDE_SUFFIXES = (".so", ".pyd", ".pyc", ".dylib")


def _toml(path: Path) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - the venv's Python 3.10
        import tomli as tomllib
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def package_files(root: Path, packages: list[str]) -> list[str]:
    """Every file of the packages (wheel paths), less caches, dotfiles and the Rust parts."""
    out = []
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*")):
            rel = path.relative_to(root).as_posix()
            parts = rel.split("/")
            hidden = any(p.startswith(".") or p == "__pycache__" for p in parts)
            if hidden or not path.is_file():
                continue
            if rel.startswith(EXCLUDE_PREFIXES) or path.name in EXCLUDE_NAMES \
                    or path.name.endswith(EXCLUDE_SUFFIXES) or ".so." in path.name:
                continue
            out.append(rel)
    return out


def metadata(project: dict, readme: str) -> str:
    """Core metadata 2.1 from `[project]`."""
    lines = ["Metadata-Version: 2.1", f"Name: {project['name']}", f"Version: {project['version']}",
             f"Summary: {project['description']}"]
    lines += [f"Author: {a['name']}" for a in project.get("authors", [])]
    if "license" in project:
        lines.append(f"License: {project['license'].get('text', '')}")
    lines += [f"Classifier: {c}" for c in project.get("classifiers", [])
              if c != "Programming Language :: Rust"]
    lines.append(f"Requires-Python: {project['requires-python']}")
    lines += [f"Requires-Dist: {d}" for d in project.get("dependencies", [])]
    for extra, deps in sorted(project.get("optional-dependencies", {}).items()):
        lines.append(f"Provides-Extra: {extra}")
        for d in deps:
            req, _, marker = d.partition(";")
            cond = f'({marker.strip()}) and extra == "{extra}"' if marker.strip() \
                else f'extra == "{extra}"'
            lines.append(f"Requires-Dist: {req.strip()}; {cond}")
    lines += [f"Project-URL: {k}, {v}" for k, v in project.get("urls", {}).items()]
    lines.append("Description-Content-Type: text/markdown; charset=UTF-8")
    return "\n".join(lines) + "\n\n" + readme


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def build(out_dir: Path, root: Path = ROOT) -> Path:
    """Write the wheel into `out_dir`; returns its path."""
    conf = _toml(root / "pyproject.toml")
    project, maturin = conf["project"], conf["tool"]["maturin"]
    name, version = project["name"], project["version"]
    dist = f"{name}-{version}"
    # the module-name's top package (backends) is a package of the wheel like the others
    top = maturin["module-name"].split(".")[0]
    packages = sorted(set(maturin.get("python-packages", [])) | {top})
    entries: list[tuple[str, bytes]] = []
    for rel in package_files(root, packages):
        entries.append((rel, (root / rel).read_bytes()))
    data_root = root / maturin["data"] if "data" in maturin else None
    if data_root is not None:
        for path in sorted(data_root.rglob("*")):
            if path.is_file():   # links resolved: the file's bytes
                rel = path.relative_to(data_root).as_posix()
                entries.append((f"{dist}.data/{rel}", path.read_bytes()))
    info = f"{dist}.dist-info"
    readme = (root / project.get("readme", "README.md")).read_text(encoding="utf-8")
    entries.append((f"{info}/METADATA", metadata(project, readme).encode()))
    entries.append((f"{info}/WHEEL", (f"Wheel-Version: 1.0\nGenerator: scripts/pure_wheel.py\n"
                                      f"Root-Is-Purelib: true\nTag: {TAG}\n").encode()))
    scripts = project.get("scripts", {})
    if scripts:
        text = "[console_scripts]\n" + "".join(f"{k} = {v}\n" for k, v in scripts.items())
        entries.append((f"{info}/entry_points.txt", text.encode()))
    if (root / "LICENSE").exists():
        entries.append((f"{info}/licenses/LICENSE", (root / "LICENSE").read_bytes()))
    record = [_record_line(n, d) for n, d in entries] + [f"{info}/RECORD,,"]
    entries.append((f"{info}/RECORD", ("\n".join(record) + "\n").encode()))

    epoch = int(os.environ.get("SOURCE_DATE_EPOCH", "315532800"))
    stamp = time.gmtime(max(epoch, 315532800))[:6]
    out_dir.mkdir(parents=True, exist_ok=True)
    wheel = out_dir / f"{name.replace('-', '_')}-{version}-{TAG}.whl"
    tmp = wheel.with_name(f".{wheel.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for rel, data in entries:
            zi = zipfile.ZipInfo(rel, date_time=stamp)
            zi.external_attr = 0o644 << 16
            zi.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(zi, data)
    os.replace(tmp, wheel)
    return wheel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "dist"), help="folder to write into (dist)")
    args = ap.parse_args(argv)
    print(build(Path(args.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
