"""The layers of ARCHITECTURE.md, checked where import-linter cannot see.

`make lint` runs import-linter (`lint-imports`) for the imports themselves: layers, the
forbidden libraries of `snnir`, no module cycles. These tests cover the rest: imports named by
strings in registries, private names used outside their module, and `snnir` on numpy and
`nbcore` alone.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: ARCHITECTURE.md's layers, bottom first; packages of one layer may not import each other.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("nbcore",), ("snnir",), ("radar", "blimp"), ("backends",), ("evolve", "hardware"),
    ("neuroblimp",),
)
LAYER = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def may_import(importer: str, target: str) -> bool:
    """Whether module `importer` may depend on module `target` (by their top packages)."""
    a, b = importer.split(".")[0], target.split(".")[0]
    if a == b:
        return True
    if a not in LAYER or b not in LAYER:
        return b not in LAYER           # anything may use a library outside the project
    return LAYER[b] < LAYER[a]


def registry_strings() -> list[tuple[str, str]]:
    """(holder module, "module[:attr]") for every import the project names by string."""
    from backends import registry
    from evolve.engines import ENGINES
    from neuroblimp import cli, ir

    out: list[tuple[str, str]] = []
    for spec in ENGINES.values():
        if isinstance(spec.target, str):
            out.append(("evolve.engines", spec.target))
        if spec.available:
            out.append(("evolve.engines", spec.available))
    for entry in registry.entries():
        out.append(("backends.registry", entry.function))
        if entry.available:
            out.append(("backends.registry", entry.available))
    out += [("neuroblimp.cli", m) for m in cli.COMMAND_MODULES]
    out += [("neuroblimp.ir", m) for m in ir.IR_COMMAND_MODULES]
    return out


@pytest.mark.parametrize("holder,spec", registry_strings())
def test_every_registry_string_resolves_within_the_layers(holder: str, spec: str) -> None:
    module, _, attr = spec.partition(":")
    assert may_import(holder, module), f"{holder} names {spec}, a layer above it"
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:          # an optional extra that is not installed
        pytest.skip(f"{module} needs {exc.name}")
    if attr:
        assert hasattr(mod, attr), f"{spec} does not resolve"


def test_may_import_follows_the_layers() -> None:
    assert may_import("backends.cli", "blimp.model")
    assert not may_import("blimp.sim", "backends.registry")
    assert not may_import("radar.pipeline", "blimp.model")      # siblings
    assert not may_import("evolve.ga", "hardware.loop")
    assert may_import("snnir.episode", "numpy")


# ------------------------------------------------------------------------ private names


PACKAGES = [p for layer in LAYERS for p in layer]


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = path
    return mods


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _allowed(importer: str, module: str, name: str, modules: dict[str, Path]) -> bool:
    """`module._name` used in `importer`: allowed in its own module, and for a private
    submodule (`backends.cpu._native`, the extension) inside the package that holds it."""
    if importer == module:
        return True
    submodule = f"{module}.{name}" in modules or _is_extension(module, name)
    return submodule and importer.startswith(module + ".")


def _private_path(importer: str, dotted: str, modules: dict[str, Path]) -> bool:
    """Whether importing the module path `dotted` reaches into a private module from outside
    its package."""
    parts = dotted.split(".")
    for i in range(1, len(parts)):
        if _private(parts[i]):
            parent = ".".join(parts[:i])
            if not (importer == parent or importer.startswith(parent + ".")):
                return True
    return False


def _is_extension(module: str, name: str) -> bool:
    folder = ROOT.joinpath(*module.split("."))
    return any(folder.glob(f"{name}.*.so")) or any(folder.glob(f"{name}.pyi"))


def private_uses() -> list[str]:
    """Every use of a private name outside the module that defines it."""
    modules = project_modules()
    found = []
    for importer, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        aliases: dict[str, str] = {}          # local name -> project module it refers to
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] not in PACKAGES:
                        continue
                    aliases[a.asname or a.name.split(".")[0]] = (a.name if a.asname else
                                                                 a.name.split(".")[0])
                    if _private_path(importer, a.name, modules):
                        found.append(f"{importer}: import {a.name}")
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.split(".")[0] not in PACKAGES:
                    continue
                if _private_path(importer, node.module, modules):
                    found.append(f"{importer}: from {node.module} import ...")
                for a in node.names:
                    if f"{node.module}.{a.name}" in modules:
                        aliases[a.asname or a.name] = f"{node.module}.{a.name}"
                    if _private(a.name) and not _allowed(importer, node.module, a.name,
                                                         modules):
                        found.append(f"{importer}: from {node.module} import {a.name}")
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr)
                    and isinstance(node.value, ast.Name) and node.value.id in aliases):
                module = aliases[node.value.id]
                if not _allowed(importer, module, node.attr, modules):
                    found.append(f"{importer}: {node.value.id}.{node.attr} ({module})")
    return found


def test_no_private_name_is_used_outside_its_module() -> None:
    assert private_uses() == []


def test_the_private_name_check_tells_uses_apart() -> None:
    modules = project_modules()
    assert not _allowed("hardware.teleop", "hardware.fly", "_outputs", modules)
    assert _allowed("hardware.fly", "hardware.fly", "_outputs", modules)
    assert _allowed("backends.cpu", "backends.cpu", "_native", modules)
    assert not _allowed("evolve.runner", "backends.cpu", "_native", modules)
    assert _private_path("evolve.runner", "backends.cpu._native", modules)
    assert not _private_path("backends.cpu", "backends.cpu._native", modules)


# ------------------------------------------------------------------------ snnir alone


SNNIR_ALONE = r"""
import importlib.abc, sys
ALLOWED = {"snnir", "nbcore", "numpy"}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in {"scipy", "matplotlib", "torch", "lava", "nir", "deap", "dask", "serial",
                   "gpiozero", "tqdm", "h5py", "radar", "blimp", "backends", "evolve",
                   "hardware", "neuroblimp"}:
            raise ImportError(f"blocked: {name}")
        return None
sys.meta_path.insert(0, Block())
import pkgutil, snnir
for m in pkgutil.iter_modules(snnir.__path__):
    importlib.import_module("snnir." + m.name)
import numpy as np
from snnir.episode import LinearPlant, Scenario, evaluate_population, waypoint_references
from snnir.genome import layout, random_genomes
lay = layout("snn")
g = random_genomes(lay, 3, np.random.default_rng(0))
f = evaluate_population(lay, g, Scenario(LinearPlant(-1.9, 0.91, 0.01, 0.01),
                                         waypoint_references(hold_s=2.0), 0.1, 1))
print("ok", f.shape, sorted(k for k in sys.modules if k.split(".")[0] in
                            {"radar", "blimp", "backends", "evolve", "hardware", "neuroblimp"}))
"""


def test_snnir_imports_and_runs_with_numpy_and_nbcore_only() -> None:
    out = subprocess.run([sys.executable, "-c", SNNIR_ALONE], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok (3,) []"
