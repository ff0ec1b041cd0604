"""SNN templates: known control laws (P, PD, PI) built from SPEC's primitives, for any edges
and any H; starting points for evolution (`evolve --init template`) and readable baselines.

Building blocks (SPEC section 2; bins j = #{edges <= e}):

- **Thermometer neuron** (memoryless): tau_v = 0, alpha_v = 1, theta = 1/2, W[i, j] in {0, 1}:
  z_i = W[i, j]. A positive neuron of threshold edge b_m fires iff e >= b_m (bins j >= m + 1),
  a negative one iff e < b_m (bins j <= m). Errors between the smallest positive and the largest
  negative threshold fire nothing: a dead zone (the motors have one anyway).
- **Fast trace**: tau_t = 0, alpha_t = 1, so X_i = z_i. With thresholds t_1 < ... < t_K on a
  side and readout weights w_i = Y_i - Y_{i-1}, the output is the staircase
  u = u_max tanh(Y_i) for e in [t_i, t_{i+1}), Y_i = atanh(clip(Kp r_i / u_max, +-0.995)),
  r_i the midpoint of the step (the last: halfway to the outermost edge, or half a
  step past it): **P** with a dead zone.
- **Fast-minus-slow pair**: a second neuron with the same W and a slow trace tau_t = lam,
  alpha_t = 1 - lam (unit DC gain: X_slow -> z for constant z). Readout (1 + g) w_i on the fast
  and -g w_i on the slow neuron gives y = s + g (s - LP_lam(s)): the P staircase s at DC plus
  g (s - LP(s)) ~ g lam / (1 - lam) dt ds/dt, a lead (filtered derivative): **PD**.
- **Integrator**: tau_t = 1, alpha_t = 1, a thermometer neuron at the dead-zone edge: X counts
  the steps with e beyond it. A positive and a negative one with readout +-w_I,
  w_I = Ki dt r_1 / u_max, add the integral of the relay sign(e) (dead zone included):
  **PI**. SPEC section 12's fixed point turns the decay 1 into 4095/4096, so a quantized PI
  leaks with a time constant of 4096 steps (819 s at 5 Hz); `tests/snnir/test_templates.py`
  measures it.

- **PID**: the PD pairs plus `integrators` thermometer neurons at the innermost thresholds
  (half on each side) with the integrator trace: their readout increments
  Ki dt (r_i - r_{i-1}) / u_max integrate the inner staircase, i.e. the error clipped to the
  outermost integrator level, which bounds the wind-up during a large set-point change.

All parameters stay inside the SPEC search domains, so a template is a valid genome.
`GAINS` names each kind's gains with the box a search over them (`evolve --space gains`) keeps
them in, and `DEFAULTS` the values a template starts from.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snnir import network as net_mod
from snnir.nodes import PAPER_EDGES

KINDS = ("p", "pd", "pi", "pid")

#: Each kind's gains and their search box (low, high): kp [V/m], kd_gain (lead gain g),
#: slow (the slow trace's decay lam), ki [V/(m s)]
GAINS: dict[str, dict[str, tuple[float, float]]] = {
    "p": {"kp": (0.2, 6.0)},
    "pd": {"kp": (0.2, 6.0), "kd_gain": (0.0, 20.0), "slow": (0.3, 0.95)},
    "pi": {"kp": (0.2, 6.0), "ki": (0.0, 1.0)},
    "pid": {"kp": (0.2, 6.0), "kd_gain": (0.0, 20.0), "slow": (0.3, 0.95), "ki": (0.0, 1.0)},
}

#: The gains a template starts from (BENCHMARKS.md, "Control ablation")
DEFAULTS: dict[str, dict[str, float]] = {
    "p": {"kp": 2.0},
    "pd": {"kp": 2.0, "kd_gain": 3.0, "slow": 0.7},
    "pi": {"kp": 2.0, "ki": 0.05},
    "pid": {"kp": 2.0, "kd_gain": 4.0, "slow": 0.7, "ki": 0.05},
}


def _sides(edges: np.ndarray, n_pos: int, n_neg: int) -> tuple[list[int], list[int]]:
    """Edge indices of the positive (edges > 0) and negative (edges < 0) thresholds, spread
    evenly over each side from the dead-zone edge outwards (repeats when too few edges)."""
    pos = [m for m, b in enumerate(edges) if b > 0]
    neg = [m for m, b in enumerate(edges) if b < 0][::-1]     # from the dead zone outwards

    def pick(side: list[int], k: int) -> list[int]:
        if k == 0 or not side:
            return []
        if k == 1:
            return [side[0]]
        return [side[round(i * (len(side) - 1) / (k - 1))] for i in range(k)]

    return pick(pos, n_pos), pick(neg, n_neg)


def _levels(edges: np.ndarray, idx: list[int], kp: float, u_max: float) -> np.ndarray:
    """Readout increments w_i of a thermometer side (|edges| increasing)."""
    t = np.abs(edges[idx])
    side = edges[edges > 0] if edges[idx[0]] > 0 else -edges[edges < 0]
    top = float(side.max())
    r = np.empty(len(t))
    for i in range(len(t)):
        if i + 1 < len(t) and t[i + 1] > t[i]:
            r[i] = 0.5 * (t[i] + t[i + 1])
        elif t[i] < top:
            r[i] = 0.5 * (t[i] + top)           # the last level: halfway to the outer edge
        else:
            step = t[i] - t[i - 1] if i > 0 and t[i] > t[i - 1] else t[i]
            r[i] = t[i] + 0.5 * step
    y = np.arctanh(np.clip(kp * r / u_max, -0.995, 0.995))
    w = np.diff(np.concatenate([[0.0], y]))
    # repeated thresholds (more neurons than edges) share their level's increment
    for m in set(idx):
        same = [i for i, x in enumerate(idx) if x == m]
        w[same] = w[same].sum() / len(same)
    return w


def _thermometer(edges: np.ndarray, idx: list[int], positive: bool) -> np.ndarray:
    """Input weights (len(idx), N) of thermometer neurons."""
    n = len(edges) + 1
    w = np.zeros((len(idx), n))
    for i, m in enumerate(idx):
        if positive:
            w[i, m + 1:] = 1.0
        else:
            w[i, : m + 1] = 1.0
    return w


def _integral_levels(edges: np.ndarray, idx: list[int], ki: float, dt: float,
                     u_max: float) -> np.ndarray:
    """Readout increments of integrator neurons at the thresholds `idx` (one side, from the
    dead zone outwards): Ki dt times the step of the level midpoints, so that the summed
    traces integrate the staircase of the error."""
    out = []
    for m in idx:
        nxt = m + 1 if edges[m] > 0 else m - 1
        far = abs(edges[nxt]) if 0 <= nxt < len(edges) and (edges[nxt] > 0) == (edges[m] > 0) \
            else 2.0 * abs(edges[m])
        out.append(0.5 * (abs(edges[m]) + far))
    r = np.diff(np.concatenate([[0.0], out]))
    return ki * dt * r / u_max


def min_hidden(kind: str, integrators: int = 6) -> int:
    """The fewest neurons a template of `kind` is built from."""
    return {"pi": 3, "pid": integrators + 1}.get(kind, 1)


def template(kind: str, edges: Any = PAPER_EDGES, hidden: int = 5, *, kp: float = 4.0,
             kd_gain: float = 1.0, slow: float = 0.8, ki: float = 0.05, integrators: int = 6,
             u_max: float = 3.3, dt: float = 0.2,
             meta: dict[str, Any] | None = None) -> net_mod.Network:
    """An SNN of `hidden` neurons implementing `kind` (p, pd, pi, pid) on `edges`:
    kp [V/m], kd_gain g and slow trace decay lam (PD, PID), ki [V/(m s)] (PI, PID), and for
    PID the number of integrator neurons (the rest are PD pairs)."""
    if kind not in KINDS:
        raise ValueError(f"unknown template {kind!r} (expected {', '.join(KINDS)})")
    e = np.asarray(edges, dtype=np.float64)
    h = int(hidden)
    if kind == "pid" and integrators < 2:
        raise ValueError("a pid template needs at least 2 integrator neurons")
    if h < min_hidden(kind, integrators):
        raise ValueError(f"a {kind} template needs at least {min_hidden(kind, integrators)} "
                         "neurons")
    rows: list[np.ndarray] = []
    tau_t: list[float] = []
    alpha_t: list[float] = []
    w_out: list[float] = []

    def add(w_in: np.ndarray, w: np.ndarray, decay: float, gain: float) -> None:
        for row, wi in zip(w_in, w):
            rows.append(row)
            tau_t.append(decay)
            alpha_t.append(gain)
            w_out.append(float(wi))

    def p_part(n: int, scale: float = 1.0, decay: float = 0.0, gain: float = 1.0) -> None:
        n_pos = (n + 1) // 2
        pos, neg = _sides(e, n_pos, n - n_pos)
        if pos:
            add(_thermometer(e, pos, True), scale * _levels(e, pos, kp, u_max), decay, gain)
        if neg:
            add(_thermometer(e, neg, False), -scale * _levels(e, neg, kp, u_max), decay, gain)

    def pd_part(n: int) -> None:
        pairs = n // 2
        if pairs == 0:
            p_part(n)
            return
        p_part(pairs, 1.0 + kd_gain)
        p_part(pairs, -kd_gain, slow, 1.0 - slow)
        if n % 2:       # a spare neuron at the outermost positive edge, silent readout
            top = [m for m, b in enumerate(e) if b > 0][-1:] or [len(e) - 1]
            add(_thermometer(e, top, True), np.zeros(1), 0.0, 1.0)

    if kind == "p":
        p_part(h)
    elif kind == "pd":
        pd_part(h)
    elif kind == "pid":
        pd_part(h - integrators)
        n_pos = (integrators + 1) // 2
        pos = [m for m, b in enumerate(e) if b > 0][:n_pos]
        neg = [m for m, b in enumerate(e) if b < 0][::-1][:integrators - n_pos]
        if pos:
            add(_thermometer(e, pos, True), _integral_levels(e, pos, ki, dt, u_max), 1.0, 1.0)
        if neg:
            add(_thermometer(e, neg, False), -_integral_levels(e, neg, ki, dt, u_max), 1.0,
                1.0)
    else:
        p_part(h - 2)
        pos, neg = _sides(e, 1, 1)
        r1 = abs(e[pos[0]]) if pos else 0.1
        w_i = ki * dt * r1 / u_max
        if pos:
            add(_thermometer(e, pos, True), np.array([w_i]), 1.0, 1.0)
        if neg:
            add(_thermometer(e, neg, False), np.array([-w_i]), 1.0, 1.0)
    w_in = np.vstack(rows)
    n_h = w_in.shape[0]
    one = np.ones(n_h)
    return net_mod.snn(w_in, 0.5 * one, 0.0 * one, one, np.array(tau_t), np.array(alpha_t),
                       np.clip(np.array(w_out), -5.0, 5.0), edges=e, u_max=u_max, dt=dt,
                       meta=meta or {"name": f"template-{kind}", "template": kind})


def staircase(edges: Any, e: float, kp: float, hidden: int, u_max: float = 3.3) -> float:
    """The static output the P template gives for error e (for tests and plots)."""
    net = template("p", edges, hidden, kp=kp, u_max=u_max)
    from snnir.reference import compile as ref_compile

    c = ref_compile(net)
    return float(c.step(float(e)))


def from_gains(kind: str, edges: Any, hidden: int, gains: dict[str, float], *,
               u_max: float = 3.3, dt: float = 0.2,
               meta: dict[str, Any] | None = None) -> net_mod.Network:
    """`template` with the gains of `kind` from `gains` (the others at `DEFAULTS`)."""
    g = {**DEFAULTS[kind], **{k: float(v) for k, v in gains.items() if k in GAINS[kind]}}
    return template(kind, edges, hidden, u_max=u_max, dt=dt, meta=meta, **g)


__all__ = ["DEFAULTS", "GAINS", "KINDS", "from_gains", "min_hidden", "staircase", "template"]
