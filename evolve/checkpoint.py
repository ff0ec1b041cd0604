"""Atomic, pickle-free checkpoints of an evolution run (FORMATS.md, "Evolution run folder").

    RUN_DIR/checkpoint/state-GGGGGG.npz   populations, fitness, halls of fame (arrays only)
    RUN_DIR/checkpoint/checkpoint.json    generation, settings, RNG states, logbooks, and the
                                          name and SHA-256 of the npz it belongs to

The npz is written first (atomically, under a new name), then the JSON that points to it
(atomically): a crash at any moment leaves the previous checkpoint or the new one, never a mix.
Loading checks the format, version, hash and every shape, and refuses a corrupt or truncated
checkpoint with one line instead of half-loading it. `numpy.load(allow_pickle=False)`.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import operator
from pathlib import Path
from typing import Any

import numpy as np

from evolve.ga import PopState
from nbcore.errors import UserError

FORMAT = "neuroblimp-evolve-checkpoint"
VERSION = 1
FOLDER = "checkpoint"
INDEX = "checkpoint.json"


def _enc(x: Any) -> Any:
    """JSON-safe copy: non-finite floats become the strings "inf", "-inf", "nan"."""
    if isinstance(x, float) and not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _enc(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_enc(v) for v in x]
    return x


#: json's tokens for non-finite floats, and the strings `_enc` writes instead
_NON_FINITE = (("-Infinity", '"-inf"'), ("Infinity", '"inf"'), ("NaN", '"nan"'))


def logbook_json(records: list[dict[str, Any]]) -> str:
    """`json.dumps(_enc(records))` for logbook records (str keys, numbers as values) in one
    call of json's C encoder: its non-finite tokens become the strings of `_enc` (the keys,
    the logbook's column names, hold no such token)."""
    text = json.dumps(records)
    for token, string in _NON_FINITE:
        if token in text:
            text = text.replace(token, string)
    return text


class LogbookText:
    """The logbooks' text (`logbook_json`) kept from one checkpoint of a run to its next, so
    that each checkpoint encodes only the records added since: the text of a logbook is
    the text of its records joined by ", ", and a kept text is used only for a logbook that
    still begins with the very record objects it was made of (`evolve.ga` never changes a
    record once written). Owned by the run that saves (nothing global)."""

    def __init__(self) -> None:
        self._kept: dict[int, tuple[list[dict[str, Any]], str]] = {}

    def encode(self, index: int, records: list[dict[str, Any]]) -> str:
        """`logbook_json(records)` of population `index`."""
        kept = self._kept.get(index)
        if kept is not None and len(kept[0]) <= len(records) and all(
                map(operator.is_, kept[0], records)):
            done, text = kept
            rest = records[len(done):]
            if rest:
                more = logbook_json(rest)[1:-1]
                text = f"{text}, {more}" if text else more
        else:
            text = logbook_json(records)[1:-1]
        self._kept[index] = (list(records), text)
        return f"[{text}]"


def _dec_record(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: (float(v) if v in ("inf", "-inf", "nan") else v) for k, v in rec.items()}


def path_of(run_dir: str | Path) -> Path:
    return Path(run_dir) / FOLDER / INDEX


def exists(run_dir: str | Path) -> bool:
    return path_of(run_dir).exists()


def save(run_dir: str | Path, generation: int, settings: dict[str, Any],
         states: list[PopState], logbooks: LogbookText | None = None) -> Path:
    """Write the checkpoint of `states` (all at `generation`) atomically; `logbooks`: the
    text kept from the run's previous checkpoint (the same file, less encoding)."""
    from nbcore.fileio import write_bytes, write_text
    from nbcore.provenance import provenance

    folder = Path(run_dir) / FOLDER
    k = max((s.hof_genomes.shape[0] for s in states), default=0)
    p = states[0].genomes.shape[1]
    hof_g = np.full((len(states), k, p), np.nan)
    hof_f = np.full((len(states), k), np.nan)
    for i, s in enumerate(states):
        n = s.hof_genomes.shape[0]
        hof_g[i, :n] = s.hof_genomes
        hof_f[i, :n] = s.hof_fitness
    buf = io.BytesIO()
    np.savez(buf, genomes=np.stack([s.genomes for s in states]),
             fitness=np.stack([s.fitness for s in states]),
             hof_genomes=hof_g, hof_fitness=hof_f,
             hof_count=np.array([s.hof_genomes.shape[0] for s in states], dtype=np.int64))
    data = buf.getvalue()
    name = f"state-{generation:06d}.npz"
    write_bytes(folder / name, data)
    head = json.dumps({
        "format": FORMAT, "version": VERSION, "generation": int(generation),
        "arrays": name, "sha256": hashlib.sha256(data).hexdigest(),
        "settings": settings}, allow_nan=False)
    # the document json.dumps would give with "populations" (their logbooks: the bulk of it)
    # between settings and provenance, the logbooks encoded by json's C encoder in one call
    text = (logbooks or LogbookText()).encode
    pops = ", ".join(json.dumps({"index": s.index, "generation": s.generation,
                                 "rng_state": s.rng_state}, allow_nan=False)[:-1]
                     + ', "logbook": ' + text(s.index, s.logbook) + "}" for s in states)
    tail = json.dumps({"provenance": provenance(seed=settings.get("seed"))}, allow_nan=False)
    write_text(folder / INDEX, f"{head[:-1]}, \"populations\": [{pops}], {tail[1:]}\n")
    for old in folder.glob("state-*.npz"):
        if old.name != name:
            old.unlink(missing_ok=True)
    return folder / INDEX


def load(run_dir: str | Path) -> tuple[int, dict[str, Any], list[PopState]]:
    """(generation, settings, states) of the checkpoint in `run_dir`; UserError if corrupt."""
    index = path_of(run_dir)
    where = str(index)

    def bad(msg: str) -> UserError:
        return UserError(f"corrupt or truncated checkpoint: {msg}", where=where)

    try:
        text = index.read_text()
    except FileNotFoundError:
        raise UserError("no checkpoint to resume from", where=where) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise bad(f"cannot read ({exc.__class__.__name__})") from None
    from nbcore.fileio import JSONInputError, loads_json

    try:
        doc = loads_json(text)
    except JSONInputError as exc:
        raise bad(f"{exc.path}: {exc.message}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise bad(f"not a {FORMAT} file")
    if doc.get("version") != VERSION:
        raise UserError(f"unsupported checkpoint version {doc.get('version')!r} "
                        f"(this neuroblimp reads {VERSION})", where=where)
    if doc.get("optimizer", "ga") != "ga":
        raise UserError(f"a {doc.get('optimizer')} checkpoint, not a GA one", where=where)
    try:
        generation = int(doc["generation"])
        settings = dict(doc["settings"])
        pops = list(doc["populations"])
        arrays = index.parent / str(doc["arrays"])
        sha = str(doc["sha256"])
    except (KeyError, TypeError, ValueError) as exc:
        raise bad(f"missing or bad field {exc}") from None
    if Path(str(doc["arrays"])).name != str(doc["arrays"]):
        raise bad("arrays must name a file in the checkpoint folder")
    try:
        data = arrays.read_bytes()
    except OSError:
        raise bad(f"{arrays.name} is missing") from None
    if hashlib.sha256(data).hexdigest() != sha:
        raise bad(f"{arrays.name} does not match its SHA-256")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            a = {k: z[k] for k in ("genomes", "fitness", "hof_genomes", "hof_fitness",
                                   "hof_count")}
    except Exception as exc:  # noqa: BLE001 - any failure to parse is corruption
        raise bad(f"{arrays.name}: {exc.__class__.__name__}") from None
    n_pop = len(pops)
    g = a["genomes"]
    if (g.ndim != 3 or g.shape[0] != n_pop or a["fitness"].shape != g.shape[:2]
            or a["hof_genomes"].shape[::2] != (n_pop, g.shape[2])
            or a["hof_fitness"].shape != a["hof_genomes"].shape[:2]
            or a["hof_count"].shape != (n_pop,)):
        raise bad("array shapes do not match")
    states = []
    try:
        for i, rec in enumerate(pops):
            n = int(a["hof_count"][i])
            states.append(PopState(
                int(rec["index"]), int(rec["generation"]), g[i].copy(), a["fitness"][i].copy(),
                a["hof_genomes"][i, :n].copy(), a["hof_fitness"][i, :n].copy(),
                dict(rec["rng_state"]), [_dec_record(r) for r in rec["logbook"]]))
            _check_rng(states[-1].rng_state)
    except (KeyError, TypeError, ValueError) as exc:
        raise bad(f"population record: {exc}") from None
    return generation, settings, states


def _check_rng(state: dict[str, Any]) -> None:
    rng = np.random.PCG64()
    rng.state = state   # raises ValueError/TypeError on a bad state


def load_settings(run_dir: str | Path) -> dict[str, Any]:
    """The settings of the checkpoint in `run_dir` (either optimizer), upgraded: the keys
    added after 0.1 are filled in as the paper's (`evolve.config.upgrade_settings`)."""
    from evolve.config import upgrade_settings

    index = path_of(run_dir)
    try:
        doc = json.loads(index.read_text())
        return upgrade_settings(dict(doc["settings"]))
    except FileNotFoundError:
        raise UserError("no checkpoint to resume from", where=str(index)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError,
            ValueError) as exc:
        raise UserError(f"corrupt or truncated checkpoint: {exc.__class__.__name__}",
                        where=str(index)) from None


def save_search(run_dir: str | Path, iteration: int, settings: dict[str, Any], search: Any,
                logbook: list[dict[str, Any]]) -> Path:
    """Checkpoint of a CMA-ES run (`evolve.cmaes_job`): the search's JSON + npz under a new
    name, then the index that points to them (atomic, as `save`)."""
    from nbcore.fileio import write_text
    from nbcore.provenance import provenance

    folder = Path(run_dir) / FOLDER
    name = f"cmaes-{iteration:06d}"
    search.save(folder / name)
    data = (folder / f"{name}.npz").read_bytes() + (folder / f"{name}.json").read_bytes()
    doc = {"format": FORMAT, "version": VERSION, "optimizer": "cmaes",
           "generation": int(iteration), "search": name,
           "sha256": hashlib.sha256(data).hexdigest(), "settings": settings,
           "logbook": _enc(logbook), "provenance": provenance(seed=settings.get("seed"))}
    write_text(folder / INDEX, json.dumps(doc, allow_nan=False) + "\n")
    for old in list(folder.glob("cmaes-*.npz")) + list(folder.glob("cmaes-*.json")):
        if old.stem != name:
            old.unlink(missing_ok=True)
    return folder / INDEX


def load_search(run_dir: str | Path) -> tuple[int, dict[str, Any], Any, list[dict[str, Any]]]:
    """(iteration, settings, search, logbook) of a CMA-ES checkpoint; UserError if corrupt."""
    from evolve.cmaes import Restarts

    index = path_of(run_dir)
    where = str(index)
    try:
        doc = json.loads(index.read_text())
        if doc.get("format") != FORMAT or doc.get("optimizer") != "cmaes":
            raise ValueError("not a cmaes checkpoint")
        name = str(doc["search"])
        if Path(name).name != name:
            raise ValueError("search must name a file in the checkpoint folder")
        folder = index.parent
        data = (folder / f"{name}.npz").read_bytes() + (folder / f"{name}.json").read_bytes()
        if hashlib.sha256(data).hexdigest() != doc["sha256"]:
            raise ValueError(f"{name} does not match its SHA-256")
        search = Restarts.load(folder / name)
        return (int(doc["generation"]), dict(doc["settings"]), search,
                [_dec_record(r) for r in doc["logbook"]])
    except FileNotFoundError:
        raise UserError("no checkpoint to resume from, or a file of it is missing",
                        where=where) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError,
            ValueError) as exc:
        raise UserError(f"corrupt or truncated checkpoint: {exc}", where=where) from None
