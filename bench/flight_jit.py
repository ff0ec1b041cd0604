"""A compiled (numba) twin of `snnir.flight.run_flight` for the control research: the same
episode, lane by lane in scalar code on all cores (numba prange), equal to the numpy model to
1e-9 (`tests/snnir/test_flight_jit.py`). It is a research tool and the template for the Rust
port (same step order, same draws, which it takes from `snnir.flight`'s streams); without numba
`evaluate` falls back to `snnir.flight.run_flight`.

    from flight_jit import evaluate
    f = evaluate("snn", genomes, FlightModel(), refs, seed, effort=0.0, hidden=5, edges=E)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

try:  # pragma: no cover - optional
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover
    numba = None

from snnir import flight as fl
from snnir.noise import gaussian, stream_seed, uniform

SNN, PID, ANN = 0, 1, 2


def _pack(kind: str, genomes: np.ndarray, dt: float, **net_opts: Any) -> dict[str, Any]:
    from snnir.genome import from_genome
    from snnir.reference import Batch

    nets = [from_genome(kind, g, dt=dt, **net_opts) for g in np.atleast_2d(genomes)]
    p = Batch(nets).params
    if kind == "snn":
        return {"code": SNN, "edges": np.ascontiguousarray(p.edges, dtype=np.float64),
                "w": np.ascontiguousarray(p.w), "theta": p.theta, "tau_v": p.tau_v,
                "alpha_v": p.alpha_v, "tau_t": p.tau_t, "alpha_t": p.alpha_t,
                "w_out": p.w_out, "u_max": float(p.u_max)}
    if kind == "pid":
        return {"code": PID, "kp": p.kp, "ki": p.ki, "kd": p.kd, "u_max": float(p.u_max),
                "pdt": float(p.dt)}
    (w1, b1), (w2, b2), (w3, b3) = p.layers
    return {"code": ANN, "w1": w1, "b1": b1, "w2": w2, "b2": b2, "w3": w3, "b3": b3,
            "u_max": float(p.u_max)}


def evaluate(kind: str, genomes: Any, model: fl.FlightModel, references: Any, seed: int, *,
             effort: float = 0.0, per_episode: bool = False, h0: Any = None,
             **net_opts: Any) -> np.ndarray:
    """`snnir.episode.evaluate_population` of a flight scenario, compiled."""
    res = run(kind, genomes, model, references, seed, h0=h0, **net_opts)
    refs = np.atleast_2d(references)
    f = res["rmsae"] + effort * res["tv"] / refs.shape[1]
    return f if per_episode else f.mean(axis=1)


def run(kind: str, genomes: Any, model: fl.FlightModel, references: Any, seed: int, *,
        h0: Any = None, record: bool = False, **net_opts: Any) -> dict[str, np.ndarray]:
    """`rmsae` and `tv` (B, R); with `record`, `h` (B, R, K): the true altitude at the ticks."""
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    refs = np.ascontiguousarray(np.atleast_2d(np.asarray(references, dtype=np.float64)))
    if numba is None:
        from snnir.genome import from_genome
        from snnir.reference import Batch

        nets = [from_genome(kind, row, dt=model.dt, **net_opts) for row in g]
        return fl.run_flight(Batch(nets), model, refs, seed, h0=h0, record=record)
    n_ep, n_ticks = refs.shape
    tl = fl.timeline(model, n_ticks)
    f_n = max(tl.n_frames, 1)
    start = np.zeros(n_ticks + 2, dtype=np.int64)
    ft = np.zeros(f_n)
    fj = np.zeros(f_n, dtype=np.int64)
    i = 0
    for k in range(1, n_ticks + 1):
        start[k] = i
        for _n, t, j in tl.ticks[k]:
            ft[i], fj[i] = t, j
            i += 1
    start[n_ticks + 1] = i
    eps, fr = np.arange(n_ep), np.arange(1, f_n + 1)
    err = gaussian(stream_seed(seed, fl.STREAM_RADAR_ERROR), eps, fr)
    val = uniform(stream_seed(seed, fl.STREAM_RADAR_VALID), eps, fr)
    drop = uniform(stream_seed(seed, fl.STREAM_DROPOUT), eps, fr) if model.dropout \
        else np.ones((n_ep, f_n))
    noise = gaussian(seed, eps, fr) if model.noise_std else np.zeros((n_ep, f_n))
    plants = np.ascontiguousarray(model.fine_plants(seed, n_ep))
    h0s = np.full(n_ep, model.h0) if h0 is None else np.broadcast_to(
        np.asarray(h0, dtype=np.float64), (n_ep,)).copy()
    radar = model.radar_model()
    rt = (np.asarray(radar.altitude, dtype=np.float64), np.asarray(radar.p_valid, np.float64),
          np.asarray(radar.bias, np.float64), np.asarray(radar.sd, np.float64))
    f, a, s = model.filter, model.actuator, model.supervisor
    fcode = {"median": 0, "authors": 1, "none": 2}[f.method]
    fpar = np.array([f.window, f.keep, f.min_readings, f.max_climb_rate, f.margin,
                     f.stale_timeout, f.reacquire, f.gate[0], f.gate[1], fcode], float)
    apar = np.array([a.u_max, a.speed_max, a.dead_zone, a.hysteresis, a.duty_levels or 0,
                     a.servo_flip_s, a.up_deg, a.down_deg, a.substep], float)
    spar = np.array([s.stale_timeout, s.zero_s, s.descent_u, s.descent_s, s.resume_valid,
                     s.envelope[0], s.envelope[1], s.envelope_u], float)
    mpar = np.array([model.dt, model.fine_steps, model.floor, model.noise_std, model.dropout])
    p = _pack(kind, g, model.dt, **net_opts)
    b = g.shape[0]
    rms = np.zeros((b, n_ep))
    tv = np.zeros((b, n_ep))
    hrec = np.zeros((b, n_ep, n_ticks) if record else (1, 1, 1))
    if p["code"] == SNN:
        ctrl = (p["edges"], p["w"], p["theta"], p["tau_v"], p["alpha_v"], p["tau_t"],
                p["alpha_t"], p["w_out"])
    elif p["code"] == PID:
        e0 = np.zeros(1)
        ctrl = (e0, np.stack([p["kp"], p["ki"], p["kd"]], axis=1)[:, :, None], e0[None, :],
                e0[None, :], e0[None, :], e0[None, :], e0[None, :], e0[None, :])
    else:       # a 1-n1-n2-1 ANN in the slots: w = W2, theta = W1, tau_v = b1, alpha_v = b2,
        #         tau_t = W3, alpha_t = b3
        if len(net_opts.get("hidden") or (3, 2)) != 2:
            raise NotImplementedError("the compiled twin flies ANNs of two hidden layers")
        ctrl = (np.zeros(1), np.ascontiguousarray(p["w2"]), np.ascontiguousarray(p["w1"][:, :, 0]),
                np.ascontiguousarray(p["b1"]), np.ascontiguousarray(p["b2"]),
                np.ascontiguousarray(p["w3"][:, 0, :]), np.ascontiguousarray(p["b3"]),
                np.zeros((b, 1)))
    _kernel(p["code"], p["u_max"], model.dt, *ctrl, refs, h0s, plants, err, val, drop, noise,
            start, ft, fj, *rt, fpar, apar, spar, mpar, rms, tv, hrec, record)
    out = {"rmsae": rms, "tv": tv}
    if record:
        out["h"] = hrec
    return out


if numba is not None:  # pragma: no branch

    @njit(cache=True)
    def _interp(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
        n = xs.shape[0]
        if x <= xs[0]:
            return ys[0]
        if x >= xs[n - 1]:
            return ys[n - 1]
        lo, hi = 0, n - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if xs[mid] <= x:
                lo = mid
            else:
                hi = mid
        # numpy.interp's formula
        slope = (ys[hi] - ys[lo]) / (xs[hi] - xs[lo])
        return slope * (x - xs[lo]) + ys[lo]

    @njit(cache=True)
    def _vertical(angle: float, up: float, down: float) -> float:
        span = down - up
        if span == 0:
            return 1.0
        x = (angle - up) / span
        if x <= 0.0:
            return 1.0
        if x >= 1.0:
            return -1.0
        return math.cos(math.pi * x)

    @njit(cache=True)
    def _duty(u: float, direction: float, apar: np.ndarray) -> tuple[float, float]:
        """(speed, duty) of the mapping for a saturated u and the servo side."""
        u_max, speed_max, dz, levels = apar[0], apar[1], apar[2], apar[4]
        speed = abs(u) * speed_max / u_max if u * direction > 0 else 0.0
        if speed <= 0.0 or speed < dz:
            return 0.0, 0.0
        duty = (6.375 + 3.625 * min(speed, speed_max)) / 45.0
        if levels > 0:
            duty = np.round(duty * levels) / levels
        duty = min(max(duty, 0.0), 1.0)
        if duty == 0.0:
            speed = 0.0
        return speed, duty

    @njit(cache=True)
    def _side(u: float, direction: float, hyst: float) -> float:
        if u > hyst:
            return 1.0
        if u < -hyst:
            return -1.0
        return direction

    @njit(cache=True, parallel=True)
    def _kernel(code, u_max, dt, edges, w, theta, tau_v, alpha_v, tau_t, alpha_t, w_out,
                refs, h0s, plants, err, val, drop, noise, start, ft, fj, r_alt, r_pv, r_bias,
                r_sd, fpar, apar, spar, mpar, rms, tv, hrec, record):
        b, n_ep = rms.shape
        n_ticks = refs.shape[1]
        m = int(mpar[1])
        floor, noise_std, p_drop = mpar[2], mpar[3], mpar[4]
        fdt = dt / m
        win, keep, minr = int(fpar[0]), fpar[1], int(fpar[2])
        rate, margin, f_stale, reacq = fpar[3], fpar[4], fpar[5], int(fpar[6])
        g0, g1, fmeth = fpar[7], fpar[8], int(fpar[9])
        a_umax, a_smax, hyst, levels, flip_s, up, down, substep = (
            apar[0], apar[1], apar[3], apar[4], apar[5], apar[6], apar[7], apar[8])
        dz = apar[2]
        n_sub = max(1, math.ceil(fdt / substep - 1e-9))
        s_stale, zero_s, descent_u, descent_s = spar[0], spar[1], spar[2], spar[3]
        resume_valid, env_lo, env_hi, env_u = int(spar[4]), spar[5], spar[6], spar[7]
        hn = theta.shape[1] if code == 0 else 1
        for lane in prange(b * n_ep):
            net, r = lane // n_ep, lane % n_ep
            d1, d2, n1, n2 = plants[r, 0], plants[r, 1], plants[r, 2], plants[r, 3]
            h0 = h0s[r]
            x = 0.0
            xp = 0.0
            vp = 0.0
            uw = 0.0
            dir2 = 1.0
            angle = up
            dirty = True
            volts = 0.0
            target = up
            sign = 1.0
            dir1 = 1.0
            buf = np.zeros(max(win, 1))
            cnt = 0
            t_last = np.nan
            est = np.nan
            t_est = np.nan
            rej_t = np.zeros(max(reacq, 1))
            rej_r = np.zeros(max(reacq, 1))
            n_rej = 0
            alt = np.nan
            t_valid = -np.inf
            mode = 0
            t_fault = np.nan
            valid_run = 0
            v = np.zeros(hn)
            xs = np.zeros(hn)
            integ = 0.0
            e_prev = 0.0
            sq = 0.0
            tvs = 0.0
            u_prev = 0.0
            bad = False
            for k in range(1, n_ticks + 1):
                jdone = 0
                for fi in range(start[k], start[k + 1] + 1):
                    last = fi == start[k + 1]
                    jt = m if last else fj[fi]
                    # ---- advance the fine plant to jt
                    for _ in range(jdone, jt):
                        if dirty:
                            dir2 = _side(uw, dir2, hyst)
                            sp, du = _duty(uw, dir2, apar)
                            if levels > 0:
                                sq2 = (45.0 * du - 6.375) / 3.625
                                if du <= 0.0 or sq2 < dz or sq2 <= 0:
                                    sp = 0.0
                                else:
                                    sp = min(sq2, a_smax)
                            volts = (0.0 if du == 0.0 else sp) * a_umax / a_smax
                            target = up if dir2 > 0 else down
                            sign = (1.0 if dir2 > 0 else -1.0) if down != up else 1.0
                            dirty = False
                        if flip_s == 0.0 or angle == target:
                            angle = target
                            vv = volts * sign
                        else:
                            rt = abs(down - up) / flip_s
                            hs = fdt / n_sub
                            acc = 0.0
                            a = angle
                            for _s in range(n_sub):
                                a0 = a
                                dd = target - a0
                                if abs(dd) <= rt * hs:
                                    a = target
                                else:
                                    a = a0 + math.copysign(rt * hs, dd)
                                acc = acc + _vertical(0.5 * (a0 + a), up, down)
                            angle = a
                            vv = volts * (acc / n_sub)
                        xn = -d1 * x - d2 * xp + n1 * vv + n2 * vp
                        xp = x
                        x = xn
                        vp = vv
                    jdone = max(jdone, jt)
                    if h0 + x < floor:
                        h0 = floor
                        x = 0.0
                        xp = 0.0
                        vp = 0.0
                        dir2 = 1.0
                        angle = up
                        dirty = True
                    if last:
                        break
                    # ---- a radar frame
                    t = ft[fi]
                    n = fi                                  # frame number - 1
                    if p_drop > 0 and drop[r, n] < p_drop:
                        continue
                    h = h0 + x
                    hr = max(h, 0.05)
                    pv = _interp(hr, r_alt, r_pv)
                    reading = hr + _interp(hr, r_alt, r_bias) + _interp(hr, r_alt, r_sd) * \
                        err[r, n]
                    if noise_std != 0.0:
                        reading = reading + noise_std * noise[r, n]
                    ok = (val[r, n] < pv) and reading >= g0 and reading <= g1
                    # filter.update(t, reading, ok)
                    if ok and math.isfinite(reading) and g0 <= reading <= g1:
                        plaus = True
                        if not math.isnan(est):
                            plaus = abs(reading - est) <= margin + rate * abs(t - t_est)
                        if plaus:
                            if cnt >= win:
                                for q in range(win - 1):
                                    buf[q] = buf[q + 1]
                                buf[win - 1] = reading
                            else:
                                buf[cnt] = reading
                                cnt += 1
                            t_last = t
                            n_rej = 0
                        else:
                            if n_rej >= reacq:
                                for q in range(reacq - 1):
                                    rej_t[q] = rej_t[q + 1]
                                    rej_r[q] = rej_r[q + 1]
                                rej_t[reacq - 1] = t
                                rej_r[reacq - 1] = reading
                            else:
                                rej_t[n_rej] = t
                                rej_r[n_rej] = reading
                                n_rej += 1
                            if n_rej >= reacq:
                                cons = True
                                for q in range(1, reacq):
                                    if not (abs(rej_r[q] - rej_r[0]) <= margin + rate *
                                            abs(rej_t[q] - rej_t[0])):
                                        cons = False
                                if cons:
                                    cnt = 0
                                    for q in range(reacq):
                                        if cnt >= win:
                                            for qq in range(win - 1):
                                                buf[qq] = buf[qq + 1]
                                            buf[win - 1] = rej_r[q]
                                        else:
                                            buf[cnt] = rej_r[q]
                                            cnt += 1
                                        t_last = rej_t[q]
                                    n_rej = 0
                    stale = (not math.isnan(t_last)) and (t - t_last > f_stale)
                    if stale:
                        cnt = 0
                        t_last = np.nan
                        est = np.nan
                        alt = np.nan
                    elif cnt < minr:
                        alt = np.nan
                    else:
                        if fmeth == 2:
                            val_est = buf[cnt - 1]
                        elif fmeth == 0 and cnt == 3:      # median of 3 without a sort
                            b0, b1, b2 = buf[0], buf[1], buf[2]
                            val_est = max(min(b0, b1), min(max(b0, b1), b2))
                        elif fmeth == 0:
                            srt = np.sort(buf[:cnt])
                            val_est = 0.5 * (srt[(cnt - 1) // 2] + srt[cnt // 2])
                        else:
                            srt = np.sort(buf[:cnt])
                            kk = max(1, int(np.round(cnt * keep / win)))
                            lo = (cnt - kk) // 2
                            val_est = srt[lo:lo + kk].sum() / kk
                        est = val_est
                        t_est = t
                        alt = val_est
                    if ok:
                        t_valid = t
                # ---- the tick
                t_k = k * dt
                fresh = (not math.isnan(alt)) and (t_k - t_valid <= s_stale + 1e-9)
                override = np.nan
                resumed = False
                if not fresh:
                    valid_run = 0
                    if mode == 1 or mode == 5:
                        t_fault = t_k
                        mode = 2
                    if mode == 2 and t_k - t_fault >= zero_s - 1e-9:
                        mode = 3
                    if mode == 3 and t_k - t_fault >= zero_s + descent_s - 1e-9:
                        mode = 4
                    override = descent_u if mode == 3 else 0.0
                else:
                    hold = False
                    if mode == 0 or mode == 2 or mode == 3 or mode == 4:
                        valid_run += 1
                        if valid_run < resume_valid:
                            override = descent_u if mode == 3 else 0.0
                            hold = True
                        else:
                            resumed = True
                            mode = 1
                    if not hold:
                        if not (env_lo <= alt <= env_hi):
                            mode = 5
                            override = env_u if alt < env_lo else -env_u
                        elif mode == 5:
                            resumed = True
                            mode = 1
                href = min(max(refs[r, k - 1], env_lo), env_hi)
                if math.isnan(override):
                    e = href - alt
                    if code == 0:
                        if resumed:
                            for i in range(hn):
                                v[i] = 0.0
                                xs[i] = 0.0
                        j = 0
                        ne = edges.shape[0]
                        while j < ne and edges[j] <= e:
                            j += 1
                        acc = 0.0
                        for i in range(hn):
                            vi = tau_v[net, i] * v[i] + alpha_v[net, i] * w[net, i, j]
                            z = vi >= theta[net, i]
                            if z:
                                vi = 0.0
                            v[i] = vi
                            xs[i] = tau_t[net, i] * xs[i] + alpha_t[net, i] * (1.0 if z else 0.0)
                            if i == 0:
                                acc = w_out[net, 0] * xs[0]
                            else:
                                acc = acc + w_out[net, i] * xs[i]
                        u = u_max * math.tanh(acc)
                    elif code == 2:
                        n1h, n2h = theta.shape[1], alpha_v.shape[1]
                        h1 = np.empty(n1h)
                        for i in range(n1h):
                            h1[i] = math.tanh(theta[net, i] * e + tau_v[net, i])
                        acc3 = 0.0
                        for i in range(n2h):
                            acc2 = w[net, i, 0] * h1[0]
                            for jj in range(1, n1h):
                                acc2 = acc2 + w[net, i, jj] * h1[jj]
                            h2 = math.tanh(acc2 + alpha_v[net, i])
                            if i == 0:
                                acc3 = tau_t[net, 0] * h2
                            else:
                                acc3 = acc3 + tau_t[net, i] * h2
                        u = min(max(acc3 + alpha_t[net, 0], -u_max), u_max)
                    else:
                        kp, ki, kd = w[net, 0, 0], w[net, 1, 0], w[net, 2, 0]
                        if resumed:
                            integ = 0.0
                            e_prev = e
                        i_new = integ + ki * dt * (e + e_prev) / 2.0
                        u_star = kp * e + kd * (e - e_prev) / dt + i_new
                        u = min(max(u_star, -u_max), u_max)
                        if u == u_star:
                            integ = i_new
                        e_prev = e
                    if not math.isfinite(u):
                        bad = True
                        u = 0.0
                else:
                    u = override
                # loop mapping
                us = min(max(u, -a_umax), a_umax)
                dir1 = _side(us, dir1, hyst)
                _sp, du1 = _duty(us, dir1, apar)
                uw = us if du1 > 0.0 else 0.0
                dirty = True
                dd = href - (h0 + x)
                if record:
                    hrec[net, r, k - 1] = h0 + x
                sq += dd * dd
                tvs += abs(us - u_prev)
                u_prev = us
            val_r = math.sqrt(sq / n_ticks)
            rms[net, r] = np.inf if (bad or not math.isfinite(val_r)) else val_r
            tv[net, r] = tvs
