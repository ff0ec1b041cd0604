"""System identification of the blimp from a teleoperation log (`neuroblimp identify`).

Model: h_k = op + x_k,  x_k = -d1 x_{k-1} - d2 x_{k-2} + n1 u_{k-1} + n2 u_{k-2}: the plant
describes deviations around an operating altitude `op` (the paper subtracts the mean), so op
is fitted with the coefficients, and so are the two initial deviations x_0, x_1 (the blimp is
not at rest when a log starts, and with 13 s time constants the start matters for a minute).

Two structures:
- "paper": the paper's eq. (8), d1 = -2, d2 = 1 fixed. The simulated output is linear in
  (n1, n2, op, x_0, x_1), so the NRMSAE optimum is one linear least-squares solve.
- "full": d1, d2 as well. Plain equation-error least squares on noisy altitude is badly biased
  for poles this close to 1 (it returns d1 near -0.6 for a true -1.99: noise dominates the
  regressors), so (d1, d2) start from least squares on a smoothed altitude and are refined by
  minimizing the simulated-output NRMSAE with scipy.optimize.least_squares; for each (d1, d2)
  the linear parameters are solved exactly (variable projection), so the search is 2-D.
  The search runs in s = 1 + d1 + d2 = (1 - p1)(1 - p2) and r = 1 - d2, which are of the size
  of the poles' distances from 1 and keep the problem well scaled.

Errors are computed by simulating the whole log from its start with the fitted model (output
error, not one-step prediction); the fit uses all but a held-out tail, and RMSAE/NRMSAE are
reported on both parts. NRMSAE = RMSAE / std(h over the whole log).

Flight logs (`teleop`, `fly`) have readings the radar could not give: rows with `valid` 0 or an
empty altitude are skipped, and the log splits into segments where readings are missing or the
time steps by more than `MAX_GAP` median steps. Each segment is simulated from its own start
with its own initial deviations (two more linear parameters per segment; the coefficients and
the operating altitude are shared), and each segment's last `holdout` fraction is held out.
Segments shorter than `MIN_SEGMENT` samples are dropped (a note says so).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from blimp.model import Plant
from nbcore.errors import UserError, require

MIN_SAMPLES = 50
MIN_DURATION_S = 20.0
#: relative deviation of a sampling interval from the median that still counts as even
EVEN_TOLERANCE = 0.01
#: a step longer than this many median intervals splits the log into segments
MAX_GAP = 3.0
#: segments with fewer samples are dropped (two initial deviations each cost two parameters)
MIN_SEGMENT = 25


@dataclass
class Log:
    """A validated log: evenly sampled segments, concatenated (`segments`: [start, stop) index
    ranges; one segment for a log without gaps)."""

    t: np.ndarray
    u: np.ndarray
    h: np.ndarray
    dt: float
    source: str = ""
    altitude_column: str = "h"
    notes: list[str] = field(default_factory=list)
    resampled: bool = False
    segments: list[tuple[int, int]] = field(default_factory=list)
    skipped_rows: int = 0

    def __post_init__(self) -> None:
        if not self.segments:
            self.segments = [(0, int(self.t.size))]

    def fit_mask(self, holdout: float) -> np.ndarray:
        """True for the samples the fit uses: all but each segment's last `holdout` part."""
        mask = np.zeros(self.t.size, dtype=bool)
        for a, b in self.segments:
            mask[a:a + int(round((b - a) * (1.0 - holdout)))] = True
        return mask


def read_log(path: str | os.PathLike[str], *, resample: bool = True) -> Log:
    """Read an identify log: columns t, u and h or altitude, optionally `valid` (a flight log
    of `teleop` or `fly`); `#` lines skipped."""
    from nbcore.fileio import read_csv

    data = read_csv(path, required=("t", "u"))
    src = str(path)
    col = "h" if "h" in data else "altitude" if "altitude" in data else None
    if col is None:
        raise UserError(f"missing column h (or altitude); has {', '.join(data)}", where=src)
    return check_log(data["t"], data["u"], data[col], source=src, altitude_column=col,
                     resample=resample, valid=data.get("valid"))


def check_log(t: Any, u: Any, h: Any, *, source: str = "", altitude_column: str = "h",
              resample: bool = True, valid: Any = None) -> Log:
    """Validate a log, skip its invalid readings, split it at gaps and make each segment's
    sampling even: one-line errors for what cannot be used."""
    where = source or None
    cols = {"t": t, "u": u, altitude_column: h}
    arrs = {}
    for name, v in cols.items():
        a = np.asarray(v)
        if a.dtype == object:
            raise UserError(f"column {name!r} is not all numbers", where=where)
        a = a.astype(np.float64).ravel()
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size and name != altitude_column:
            raise UserError(f"column {name!r} has NaN or empty cells ({bad.size}, first at "
                            f"data row {bad[0] + 1})", where=where)
        arrs[name] = a
    t, u, h = arrs["t"], arrs["u"], arrs[altitude_column]
    if not t.size == u.size == h.size:
        raise UserError("columns of different lengths", where=where)
    if t.size < MIN_SAMPLES:
        raise UserError(f"too short: {t.size} samples, need at least {MIN_SAMPLES}",
                        where=where)
    dts = np.diff(t)
    bad = np.flatnonzero(dts <= 0)
    if bad.size:
        i = bad[0]
        raise UserError(f"time is not increasing at data row {i + 2} (t = {t[i + 1]:g} after "
                        f"{t[i]:g})", where=where)
    dt = float(np.median(dts))
    ok = np.isfinite(h)
    if valid is not None:
        ok &= np.asarray(valid, dtype=np.float64).ravel() > 0
    notes: list[str] = []
    skipped = int(t.size - ok.sum())
    if skipped:
        notes.append(f"{skipped} rows without a valid altitude skipped")
    # segments: runs of usable rows, cut where rows are missing or the time jumps
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        raise UserError(f"no valid {altitude_column} reading", where=where)
    cut = np.flatnonzero((np.diff(idx) > 1) | (np.diff(t[idx]) > MAX_GAP * dt)) + 1
    runs = [r for r in np.split(idx, cut)]
    kept = [r for r in runs if r.size >= MIN_SEGMENT]
    if len(kept) < len(runs):
        short = len(runs) - len(kept)
        notes.append(f"{short} segment(s) shorter than {MIN_SEGMENT} samples dropped")
    if len(kept) > 1:
        notes.append(f"split at gaps into {len(kept)} segments, fitted with their own initial "
                     "deviations")
    total = sum(r.size for r in kept)
    if total < MIN_SAMPLES:
        raise UserError(f"too short: {total} usable samples, need at least {MIN_SAMPLES}",
                        where=where)
    span = sum(float(t[r[-1]] - t[r[0]]) for r in kept)
    if span < MIN_DURATION_S:
        raise UserError(f"too short: {span:.3g} s of usable readings, need at least "
                        f"{MIN_DURATION_S:g} s (the blimp's time constants are about 13 s and "
                        "4.6 s)", where=where)
    parts, resampled, worst = [], False, 0.0
    for r in kept:
        ts, us, hs = t[r], u[r], h[r]
        d = np.diff(ts)
        jitter = float(np.max(np.abs(d - dt)) / dt) if d.size else 0.0
        if jitter > EVEN_TOLERANCE:
            if not resample:
                raise UserError(f"uneven sampling: steps vary by up to {100 * jitter:.1f} % of "
                                f"the median {dt:.3g} s; refusing (resampling is off)",
                                where=where)
            n = int(math.floor((ts[-1] - ts[0]) / dt + 1e-9)) + 1
            grid = ts[0] + dt * np.arange(n)
            hs = np.interp(grid, ts, hs)
            # u is a held command: take the value in force at each grid instant (no averaging)
            k = np.searchsorted(ts, grid + 1e-9 * dt, side="right") - 1
            us = us[np.clip(k, 0, us.size - 1)]
            ts = grid
            resampled = True
            worst = max(worst, jitter)
        parts.append((ts, us, hs))
    if resampled:
        notes.append(f"uneven sampling (steps vary by up to {100 * worst:.1f} %): resampled to "
                     f"one sample every {dt:.6g} s (altitude linear, u held)")
    segments, a = [], 0
    for ts, _, _ in parts:
        segments.append((a, a + ts.size))
        a += ts.size
    t = np.concatenate([p_[0] for p_ in parts])
    u = np.concatenate([p_[1] for p_ in parts])
    h = np.concatenate([p_[2] for p_ in parts])
    if np.ptp(u) < 1e-9:
        raise UserError(f"the input u is constant ({u[0]:g}): nothing to identify; log a "
                        "flight with varied commands", where=where)
    return Log(t, u, h, dt, source, altitude_column, notes, resampled, segments, skipped)


# ---------------------------------------------------------------------------- simulation


def _responses(d1: float, d2: float, u: np.ndarray,
               segments: list[tuple[int, int]] | None = None) -> np.ndarray:
    """Basis of the simulated output for fixed (d1, d2): the output is linear in
    (n1, n2, x0 and x1 of each segment, op), one column each; each segment is simulated from
    its own start."""
    segments = segments or [(0, u.size)]
    basis = np.zeros((u.size, 3 + 2 * len(segments)))
    for s_, (a, b) in enumerate(segments):
        us = u[a:b]
        basis[a:b, 0] = _sim(d1, d2, 1.0, 0.0, us, 0.0, 0.0)
        basis[a:b, 1] = _sim(d1, d2, 0.0, 1.0, us, 0.0, 0.0)
        basis[a:b, 2 + 2 * s_] = _sim(d1, d2, 0.0, 0.0, us, 1.0, 0.0)
        basis[a:b, 3 + 2 * s_] = _sim(d1, d2, 0.0, 0.0, us, 0.0, 1.0)
    basis[:, -1] = 1.0
    return basis


def _sim(d1: float, d2: float, n1: float, n2: float, u: np.ndarray, x0: float,
         x1: float) -> np.ndarray:
    """x_k as `Plant.simulate` computes it, through scipy's lfilter (fast in the fit loop)."""
    signal = require("scipy.signal", "sim")
    n = u.size
    x = np.empty(n)
    x[0] = x0
    if n > 1:
        x[1] = x1
    if n > 2:
        b, a = [0.0, n1, n2], [1.0, d1, d2]
        # y[m] = x[m+2] with input w[m] = u[m+2]; past outputs (x1, x0), past inputs (u1, u0)
        zi = signal.lfiltic(b, a, [x1, x0], [u[1], u[0]])
        x[2:], _ = signal.lfilter(b, a, u[2:], zi=zi)
    return x


def _solve_linear(basis: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients of the basis columns and the residual; columns scaled for
    conditioning."""
    scale = np.maximum(np.linalg.norm(basis, axis=0), 1e-300)
    coef, *_ = np.linalg.lstsq(basis / scale, h, rcond=None)
    coef = coef / scale
    return coef, basis @ coef - h


@dataclass
class Fit:
    """One identified structure: the plant, its linear extras and its errors."""

    structure: str
    plant: Plant
    x0: float
    x1: float
    h_model: np.ndarray
    errors: dict[str, float]

    def summary(self) -> dict[str, Any]:
        p = self.plant
        poles = p.poles()
        return {
            "structure": self.structure,
            "d1": p.d1, "d2": p.d2, "n1": p.n1, "n2": p.n2, "dt": p.dt,
            "operating_point": p.operating_point,
            "poles": [[float(z.real), float(z.imag)] for z in poles],
            "stable": p.is_stable(),
            "dc_gain": p.dc_gain() if math.isfinite(p.dc_gain()) else None,
            "time_constants": list(p.time_constants()),
            "x0": self.x0, "x1": self.x1,
            **self.errors,
        }


def _errors(h: np.ndarray, model: np.ndarray, fit: np.ndarray) -> dict[str, float]:
    norm = float(np.std(h)) or 1.0
    out = {}
    for name, sl in (("fit", fit), ("holdout", ~fit)):
        d = model[sl] - h[sl]
        r = float(np.sqrt(np.mean(d * d))) if d.size else float("nan")
        out[f"rmsae_{name}"] = r
        out[f"nrmsae_{name}"] = r / norm
    d = model - h
    out["rmsae"] = float(np.sqrt(np.mean(d * d)))
    out["nrmsae"] = out["rmsae"] / norm
    return out


def _fit_given_poles(d1: float, d2: float, log: Log, fit: np.ndarray, structure: str,
                     unit: str) -> Fit:
    basis = _responses(d1, d2, log.u, log.segments)
    h = log.h
    op = 0.0
    paper = (d1, d2) == (-2.0, 1.0)
    if paper:
        # A double integrator's free response already holds any constant, so op is not
        # identifiable: fix it at the mean (as the paper does) and let x0, x1 take the rest.
        basis = basis[:, :-1]
        op = float(np.mean(h[fit]))
        h = h - op
    fit_basis = basis[fit]
    scaled = fit_basis / np.maximum(np.linalg.norm(fit_basis, axis=0), 1e-300)
    if np.linalg.matrix_rank(scaled, tol=1e-10) < fit_basis.shape[1]:
        raise UserError("the input does not excite the plant enough to identify it (the "
                        "regressors are linearly dependent); log a flight with varied "
                        "commands", where=log.source or None)
    coef, _ = _solve_linear(fit_basis, h[fit])
    n1, n2, x0, x1 = (float(c) for c in coef[:4])
    if not paper:
        op = float(coef[-1])
    plant = Plant(d1, d2, n1, n2, log.dt, input_unit=unit, operating_point=op)
    model = basis @ coef + (op if paper else 0.0)
    return Fit(structure, plant, x0, x1, model, _errors(log.h, model, fit))


def fit_paper(log: Log, fit: np.ndarray, unit: str = "V") -> Fit:
    """The paper's structure (double integrator): exact output-error least squares."""
    return _fit_given_poles(-2.0, 1.0, log, fit, "double_integrator", unit)


def smoothed_arx(log: Log, fit: np.ndarray) -> tuple[float, float]:
    """(d1, d2) from equation-error least squares on a smoothed altitude (the initial guess),
    over the fitted part of every segment."""
    signal = require("scipy.signal", "sim")
    rows = []
    for a, b in log.segments:
        sel = np.flatnonzero(fit[a:b]) + a
        h, u = log.h[sel], log.u[sel]
        if h.size < 7:
            continue
        # a ~2 s quadratic Savitzky-Golay window (odd length): removes radar noise, keeps
        # the slow dynamics (time constants of seconds) nearly untouched
        win = max(5, int(round(2.0 / log.dt)) | 1)
        if win >= h.size:
            win = (h.size - 1) | 1 if h.size % 2 == 0 else h.size - 2
        y = signal.savgol_filter(h, win, 2)
        rows.append((np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2],
                                      np.ones(y.size - 2)]), y[2:]))
    a_ = np.concatenate([r[0] for r in rows])
    y_ = np.concatenate([r[1] for r in rows])
    coef, *_ = np.linalg.lstsq(a_, y_, rcond=None)
    return float(coef[0]), float(coef[1])


def _from_sr(s: float, r: float) -> tuple[float, float]:
    d2 = 1.0 - r
    return s - 1.0 - d2, d2


def fit_full(log: Log, fit: np.ndarray, unit: str = "V") -> Fit:
    """All four coefficients: smoothed least squares, then output-error refinement."""
    optimize = require("scipy.optimize", "sim")
    h = log.h[fit]
    n_fit = int(fit.sum())
    norm = float(np.std(log.h)) or 1.0
    u = log.u

    def resid(x: np.ndarray) -> np.ndarray:
        d1, d2 = _from_sr(x[0], x[1])
        basis = _responses(d1, d2, u, log.segments)[fit]
        if not np.all(np.isfinite(basis)) or np.max(np.abs(basis)) > 1e12:
            return np.full(n_fit, 1e6)
        _, res = _solve_linear(basis, h)
        return res / (norm * math.sqrt(n_fit))          # sum of squares = NRMSAE^2

    starts = []
    d1, d2 = smoothed_arx(log, fit)
    s0, r0 = 1.0 + d1 + d2, 1.0 - d2
    if 0 < s0 < 1 and 0 < r0 < 1:
        starts.append((s0, r0))
    # generic starts (time constants in seconds) for when the smoothed guess is poor; the
    # last is nearly the paper's double integrator
    for t1, t2 in ((13.0, 4.6), (30.0, 2.0), (5.0, 1.0), (1e4, 1e3)):
        p1, p2 = math.exp(-log.dt / t1), math.exp(-log.dt / t2)
        starts.append(((1 - p1) * (1 - p2), 1 - p1 * p2))
    best = None
    for s, r in starts:
        res = optimize.least_squares(resid, x0=[s, r], x_scale=[abs(s) or 1e-4, abs(r) or 1e-2],
                                     method="lm", xtol=1e-12, ftol=1e-12, max_nfev=400)
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    d1, d2 = _from_sr(*best.x)
    return _fit_given_poles(d1, d2, log, fit, "full", unit)


def identify(log: Log, *, holdout: float = 0.2, unit: str = "V") -> dict[str, Fit]:
    """Both structures fitted on the log without each segment's last `holdout` fraction."""
    if not 0.0 <= holdout < 0.9:
        raise UserError(f"--holdout must be in [0, 0.9), got {holdout}")
    fit = log.fit_mask(holdout)
    n_fit = int(fit.sum())
    if n_fit < MIN_SAMPLES:
        raise UserError(f"too short: {n_fit} samples left to fit after the held-out tail, "
                        f"need at least {MIN_SAMPLES}", where=log.source or None)
    return {"paper": fit_paper(log, fit, unit), "full": fit_full(log, fit, unit)}


def figure(log: Log, fits: dict[str, Fit], holdout: float,
           path: str | os.PathLike[str]) -> None:
    """A PNG like the paper's Fig. 5: model vs measured altitude over the motor commands."""
    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import savefig

    t0 = log.t[0]
    fig, (ax, bx) = plt.subplots(2, 1, sharex=True, figsize=(8, 5),
                                 gridspec_kw={"height_ratios": [2, 1]})
    full = fits["full"]
    pm = fits.get("paper")
    lo, hi = np.min(log.h), np.max(log.h)
    pad = 0.5 * (hi - lo + 1e-9)
    fit = log.fit_mask(holdout)
    for k, (a, b) in enumerate(log.segments):     # one line per segment: gaps stay gaps
        t, h, m = log.t[a:b] - t0, log.h[a:b], full.h_model[a:b]
        first = k == 0
        ax.plot(t, h, color="k", lw=1, label=r"$h_{real}$" if first else None)
        ax.plot(t, m, color="tab:red", lw=1.2, label=rf"$h_{{model}}$ (full, RMSAE "
                rf"{full.errors['rmsae']:.3f} m)" if first else None)
        ax.fill_between(t, h, m, color="tab:blue", alpha=0.3, lw=0)
        if pm is not None:
            ax.plot(t, np.clip(pm.h_model[a:b], lo - pad, hi + pad), color="tab:green",
                    lw=0.8, ls="--", label=f"paper eq. 8 (RMSAE {pm.errors['rmsae']:.3f} m)"
                    if first else None)
        n = int(fit[a:b].sum())
        if n < b - a:
            for axis in (ax, bx):
                axis.axvline(t[n], color="0.5", ls=":", lw=1)
            if first:
                ax.text(t[n], hi + 0.2 * pad, " held out", va="top", fontsize=8, color="0.4")
        bx.step(t, log.u[a:b], where="post", color="tab:purple", lw=1)
    ax.set_ylabel("altitude [m]")
    ax.legend(loc="best", fontsize=8)
    bx.set_ylabel(f"u [{full.plant.input_unit}]")
    bx.set_xlabel("time [s]")
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)
