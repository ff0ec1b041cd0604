"""Tracking and effort metrics of a closed-loop run: the keys of `metrics.json`.

All take the sampled reference `h_ref`, the true altitude `h`, the command `u` (same length)
and the step `dt`. A segment is a maximal run of constant reference (one set-point or
waypoint).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Tolerance band of `time_in_band` and `settling_time` [m] (the radar's +-0.2 m).
BAND = 0.2


def rmsae(h_ref: Any, h: Any) -> float:
    """sqrt(mean (h_ref - h)^2) [m], the paper's fitness."""
    d = np.asarray(h_ref, float) - np.asarray(h, float)
    return float(np.sqrt(np.mean(d * d)))


def control_effort(u: Any, dt: float) -> float:
    """Integral of |u| over the run [V s] (rectangle rule: u is held for dt)."""
    return float(np.sum(np.abs(np.asarray(u, float))) * dt)


def total_variation(u: Any) -> float:
    """sum |u_k - u_{k-1}| [V]: how much the command moves (servo flips, chatter)."""
    u = np.asarray(u, float)
    return float(np.sum(np.abs(np.diff(u)))) if u.size > 1 else 0.0


def time_in_band(h_ref: Any, h: Any, band: float = BAND) -> float:
    """Fraction of samples with |h_ref - h| <= band, in [0, 1]."""
    d = np.abs(np.asarray(h_ref, float) - np.asarray(h, float))
    return float(np.mean(d <= band))


def segments(h_ref: Any) -> list[tuple[int, int]]:
    """[start, stop) index ranges of constant reference."""
    r = np.asarray(h_ref, float)
    if r.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(r) != 0) + 1
    edges = [0, *cuts.tolist(), r.size]
    return list(zip(edges[:-1], edges[1:]))


def segment_metrics(h_ref: Any, h: Any, dt: float, band: float = BAND) -> list[dict[str, Any]]:
    """Per segment: reference, overshoot [m] (beyond the reference in the direction of the
    step from the previous reference, or from h_0 for the first), settling time [s] from the
    segment's start until |h_ref - h| stays within `band` to its end (None: never settles),
    and RMSAE."""
    r = np.asarray(h_ref, float)
    x = np.asarray(h, float)
    out = []
    prev = x[0] if x.size else 0.0
    for a, b in segments(r):
        ref = float(r[a])
        direction = np.sign(ref - prev)
        over = float(max(0.0, np.max(direction * (x[a:b] - ref)))) if direction else 0.0
        outside = np.flatnonzero(np.abs(x[a:b] - ref) > band)
        if outside.size == 0:
            settle: float | None = 0.0
        elif outside[-1] == b - a - 1:
            settle = None
        else:
            settle = float((outside[-1] + 1) * dt)
        out.append({"h_ref": ref, "start_s": a * dt, "duration_s": (b - a) * dt,
                    "overshoot": over, "settling_time": settle,
                    "rmsae": rmsae(r[a:b], x[a:b])})
        prev = ref
    return out


def overshoot(h_ref: Any, h: Any, dt: float = 1.0) -> float:
    """The largest overshoot of any segment [m]."""
    seg = segment_metrics(h_ref, h, dt)
    return max((s["overshoot"] for s in seg), default=0.0)


def settling_time(h_ref: Any, h: Any, dt: float, band: float = BAND) -> float:
    """Mean settling time over the segments [s]; a segment that never settles counts as its
    whole duration (a pessimistic bound that keeps the number finite)."""
    seg = segment_metrics(h_ref, h, dt, band)
    if not seg:
        return 0.0
    return float(np.mean([s["duration_s"] if s["settling_time"] is None else s["settling_time"]
                          for s in seg]))


def compute(h_ref: Any, h: Any, u: Any, dt: float, band: float = BAND, *,
            per_segment: bool = True) -> dict[str, Any]:
    """All metrics of one run: the `metrics.json` keys."""
    seg = segment_metrics(h_ref, h, dt, band)
    settle = [s["duration_s"] if s["settling_time"] is None else s["settling_time"]
              for s in seg]
    out: dict[str, Any] = {
        "rmsae": rmsae(h_ref, h),
        "control_effort": control_effort(u, dt),
        "total_variation": total_variation(u),
        "overshoot": max((s["overshoot"] for s in seg), default=0.0),
        "settling_time": float(np.mean(settle)) if settle else 0.0,
        "settled_segments": sum(s["settling_time"] is not None for s in seg),
        "time_in_band": time_in_band(h_ref, h, band),
        "band": band,
        "duration_s": len(np.asarray(h)) * dt,
        "dt": dt,
    }
    if per_segment:
        out["segments"] = seg
    return out
