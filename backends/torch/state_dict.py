"""Import of the authors' saved ANN controllers: a PyTorch state dict into the ANN IR.

The authors' `MyANN` is an `nn.ModuleList` of Linear layers 1-3-2-1 with tanh between them
and a linear output, so its state dict holds

    layer.0.weight (3, 1)  layer.0.bias (3)
    layer.1.weight (2, 3)  layer.1.bias (2)
    layer.2.weight (1, 2)  layer.2.bias (1)

which is `snnir.ann([(W0, b0), (W1, b1), (W2, b2)])` exactly (DenseTanh, DenseTanh,
LinearClamp). Other depths and widths with the same key pattern are accepted (input 1,
output 1). Files are read with `torch.load(..., weights_only=True)`, which never runs code
from the file: a pickled module (`torch.save(model)`) is refused, with how to convert it.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from nbcore.errors import UserError, require

_KEY = re.compile(r"^layer\.(\d+)\.(weight|bias)$")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def load_state_dict(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The tensors of a state dict file as float64 arrays; `UserError` in one line else."""
    torch = require("torch", "torch")
    import pickle

    p = Path(path)
    where = str(p)
    if not p.exists():
        raise UserError("file not found", where=where)
    if p.is_dir():
        raise UserError("is a folder, not a .pth file", where=where)
    try:
        obj = torch.load(str(p), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = _ANSI.sub("", str(exc))
        m = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
        if m:
            raise UserError(f"holds a pickled object ({m.group(1)}), not a state dict; "
                            "load it where its class is defined and save only the weights "
                            "with torch.save(model.state_dict(), path)", where=where) from None
        raise UserError("not a PyTorch file that torch.load can read (weights-only "
                        "unpickling failed)", where=where) from None
    except (RuntimeError, EOFError, KeyError, ValueError, OSError, AttributeError,
            TypeError, IndexError) as exc:
        first = _ANSI.sub("", str(exc)).strip().splitlines()
        why = f"{type(exc).__name__}: {first[0][:120]}" if first else type(exc).__name__
        raise UserError(f"not a PyTorch file that torch.load can read ({why})",
                        where=where) from None
    for wrapper in ("state_dict", "model_state_dict"):
        if isinstance(obj, dict) and set(obj) >= {wrapper} and isinstance(obj[wrapper], dict):
            obj = obj[wrapper]
            break
    if not isinstance(obj, dict):
        raise UserError(f"expected a state dict (a dict of tensors), got "
                        f"{type(obj).__name__}", where=where)
    out: dict[str, np.ndarray] = {}
    for key, value in obj.items():
        name = str(key).removeprefix("module.")
        if not isinstance(value, torch.Tensor):
            raise UserError(f"entry {key!r} is a {type(value).__name__}, not a tensor",
                            where=where)
        if not (value.is_floating_point() or value.dtype in (torch.int32, torch.int64)):
            raise UserError(f"entry {key!r} has dtype {value.dtype}, not a float tensor",
                            where=where)
        out[name] = value.detach().to("cpu", torch.float64).numpy().copy()
    return out


def network_from_state_dict(sd: dict[str, np.ndarray], *, u_max: float = 3.3,
                            dt: float = 0.2, scale: float = 1.0, where: str | None = None,
                            meta: dict[str, Any] | None = None) -> Any:
    """The ANN IR of a `layer.i.weight/bias` state dict; `scale` multiplies the output layer
    (e.g. 3.3 / 10 for a network that outputs the authors' motor speed units)."""
    import snnir
    from snnir.errors import IRError

    layers: dict[int, dict[str, np.ndarray]] = {}
    unknown = []
    for key, value in sd.items():
        m = _KEY.match(key)
        if not m:
            unknown.append(key)
            continue
        layers.setdefault(int(m.group(1)), {})[m.group(2)] = value
    if unknown:
        raise UserError(f"unexpected key {unknown[0]!r}: expected layer.<i>.weight and "
                        "layer.<i>.bias (the authors' 1-3-2-1 MyANN)", where=where)
    if not layers:
        raise UserError("no layer.<i>.weight keys: not the authors' ANN state dict",
                        where=where)
    n = len(layers)
    if sorted(layers) != list(range(n)):
        raise UserError(f"layers must be numbered 0..{n - 1}, got {sorted(layers)}",
                        where=where)
    if n < 2:
        raise UserError("need at least two layers (tanh hidden layers, then a linear output)",
                        where=where)
    pairs = []
    width = 1
    for i in range(n):
        lay = layers[i]
        for part in ("weight", "bias"):
            if part not in lay:
                raise UserError(f"missing layer.{i}.{part}", where=where)
        w, b = lay["weight"], lay["bias"]
        if w.ndim != 2 or w.shape[1] != width:
            raise UserError(f"layer.{i}.weight has shape {tuple(w.shape)}, expected "
                            f"(outputs, {width})", where=where)
        if b.shape != (w.shape[0],):
            raise UserError(f"layer.{i}.bias has shape {tuple(b.shape)}, expected "
                            f"({w.shape[0]},)", where=where)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise UserError(f"layer.{i} has a non-finite value", where=where)
        pairs.append((w, b))
        width = w.shape[0]
    if width != 1:
        raise UserError(f"the output layer has {width} outputs, expected 1", where=where)
    w_last, b_last = pairs[-1]
    pairs[-1] = (w_last * scale, b_last * scale)
    try:
        return snnir.ann(pairs, u_max=u_max, dt=dt, meta=meta or {})
    except IRError as exc:
        raise UserError(exc.message, where=f"{where}: {exc.path}" if where else exc.path) \
            from None


def import_file(path: str | os.PathLike[str], *, u_max: float = 3.3, dt: float = 0.2,
                scale: float = 1.0) -> Any:
    """`neuroblimp ir from-torch`: the ANN IR network of a saved state dict file."""
    p = Path(path)
    sd = load_state_dict(p)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    meta = {"name": f"imported-{p.stem}", "source": p.name, "source_sha256": digest,
            "imported_by": "neuroblimp ir from-torch"}
    if scale != 1.0:
        meta["output_scale"] = scale
    return network_from_state_dict(sd, u_max=u_max, dt=dt, scale=scale, where=str(p),
                                   meta=meta)
