"""The blimp's altitude dynamics: a discrete second-order linear plant and its continuous form.

    h_k = -d1 h_{k-1} - d2 h_{k-2} + n1 u_{k-1} + n2 u_{k-2}        (deviations from the
                                                                      operating altitude)

`Plant` is that model with its time step, input unit and provenance; it is what `plant.json`
holds and what `simulate`, `evolve` and `fly --sim` take with `--plant`. The paper's double
integrator (eq. 8: d1 = -2, d2 = 1) is a special case. The default is the authors' identified
30 Hz range model (input in motor speed units) converted to the 5 Hz loop and to volts through
its continuous equivalent and a zero-order hold, with speed s = 10 u / 3.3 (our assumption:
u = 3.3 V is full speed). Its coefficients are stored below as literals so that importing the
default on the Pi needs only numpy; `tests/blimp/test_model.py` recomputes them with scipy.

`ContinuousModel` (DC gain, two time constants, one zero) is where domain randomization
perturbs: the discrete coefficients are far too sensitive (1 + d1 + d2 is 6e-4 at 5 Hz and
1.8e-5 at 30 Hz, so a 0.001 % change of d2 can make the plant unstable).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from nbcore.errors import UserError, require

#: Full-scale motor command [V] (the paper's u_max).
U_MAX = 3.3
#: Full motor speed in the authors' units.
SPEED_MAX = 10.0
#: Speed units per volt: s = 10 u / 3.3 (assumption, see blimp/README.md).
SPEED_PER_VOLT = SPEED_MAX / U_MAX

INPUT_UNITS = ("V", "speed")
PLANT_FORMAT = "neuroblimp-plant"
#: A pole may sit this far outside the unit circle and still count as on it (rounding of
#: identified or resampled coefficients); further out, the plant is refused as unstable.
POLE_TOLERANCE = 1e-9
PLANT_VERSION = 1

#: The authors' identified range model at 30 Hz, input in motor speed units (docs/REFERENCES.md).
AUTHORS_30HZ_NUM = (0.0, -0.000969428630164, 0.001018772629138)
AUTHORS_30HZ_DEN = (1.0, -1.990293321618669, 0.990311599031747)
AUTHORS_DT = 1.0 / 30.0

#: Its exact continuous equivalent (inverse ZOH by the matrix logarithm), speed units:
#: G(s) = (B1 s + B0) / (s^2 + A1 s + A0). docs/REFERENCES.md prints these rounded.
AUTHORS_CONT_B1 = -0.029969726101803224
AUTHORS_CONT_B0 = 0.04462619605972352
AUTHORS_CONT_A1 = 0.2920691663722472
AUTHORS_CONT_A0 = 0.01652990103026376

#: The default plant: the continuous model above, ZOH at 0.2 s, input scaled to volts.
#: Recomputed from the 30 Hz model with scipy in the tests (must agree to 1e-12).
DEFAULT_D1 = -1.9426172947315878
DEFAULT_D2 = 0.9432595144817658
DEFAULT_N1 = -0.014988637560797127
DEFAULT_N2 = 0.020242628666129227
DEFAULT_DT = 0.2


@dataclass(frozen=True)
class Plant:
    """h_k = -d1 h_{k-1} - d2 h_{k-2} + n1 u_{k-1} + n2 u_{k-2}, one step per `dt` seconds.

    `h` is the deviation from `operating_point` (the altitude, in metres, around which the
    model was identified); `u` is in `input_unit` ("V" for the controllers' motor voltage,
    "speed" for the authors' motor speed units)."""

    d1: float
    d2: float
    n1: float
    n2: float
    dt: float = DEFAULT_DT
    input_unit: str = "V"
    operating_point: float = 0.0
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)
    provenance: dict[str, Any] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for k in ("d1", "d2", "n1", "n2", "dt", "operating_point"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise UserError(f"must be a number, got {v!r}", where=f"$.{k}")
            if not math.isfinite(float(v)):
                raise UserError(f"must be finite, got {v!r}", where=f"$.{k}")
            object.__setattr__(self, k, float(v))
        if self.dt <= 0:
            raise UserError(f"must be > 0, got {self.dt!r}", where="$.dt")
        if self.input_unit not in INPUT_UNITS:
            raise UserError(f"must be one of {', '.join(INPUT_UNITS)}, got {self.input_unit!r}",
                            where="$.input_unit")

    # ------------------------------------------------------------------ constructors

    @classmethod
    def double_integrator(cls, a1: float, a2: float, dt: float = DEFAULT_DT,
                          **kw: Any) -> Plant:
        """The paper's eq. (8): h = (a1 z^-1 + a2 z^-2) / (1 - 2 z^-1 + z^-2) u."""
        return cls(-2.0, 1.0, a1, a2, dt, **kw)

    @classmethod
    def from_tf(cls, num: Any, den: Any, dt: float, **kw: Any) -> Plant:
        """From num [0, n1, n2] and den [1, d1, d2] in powers of z^-1."""
        num = [float(x) for x in num]
        den = [float(x) for x in den]
        if len(num) != 3 or len(den) != 3 or num[0] != 0.0 or den[0] == 0.0:
            raise UserError("need num [0, n1, n2] and den [1, d1, d2]")
        d0 = den[0]
        return cls(den[1] / d0, den[2] / d0, num[1] / d0, num[2] / d0, dt, **kw)

    # ------------------------------------------------------------------ properties

    @property
    def structure(self) -> str:
        """"double_integrator" for the paper's eq. (8), else "full"."""
        return "double_integrator" if (self.d1, self.d2) == (-2.0, 1.0) else "full"

    @property
    def num(self) -> tuple[float, float, float]:
        return (0.0, self.n1, self.n2)

    @property
    def den(self) -> tuple[float, float, float]:
        return (1.0, self.d1, self.d2)

    def poles(self) -> np.ndarray:
        """Roots of z^2 + d1 z + d2."""
        return np.roots([1.0, self.d1, self.d2])

    def pole_magnitudes(self) -> tuple[float, float]:
        """|z| of both poles, in closed form (np.roots is off by ~1e-8 at a double pole such as
        the double integrator's z = 1, too much for a 1e-9 tolerance)."""
        d1, d2 = self.d1, self.d2
        disc = d1 * d1 - 4.0 * d2
        if disc < 0:                              # a complex pair: |z|^2 = z z* = d2
            r = math.sqrt(d2)
            return (r, r)
        s = math.sqrt(disc)
        big = (-d1 - s) / 2.0 if d1 > 0 else (-d1 + s) / 2.0   # no cancellation
        small = d2 / big if big != 0.0 else 0.0
        return (abs(big), abs(small))

    def check_poles(self, what: str = "plant") -> Plant:
        """Refuse a pole outside the unit circle (|z| > 1 + POLE_TOLERANCE): an unstable plant,
        whose open loop leaves float64 within a flight. Poles on the circle (the paper's double
        integrator, z = 1 twice) are accepted: a marginally stable plant is the paper's."""
        mags = self.pole_magnitudes()
        if max(mags) > 1.0 + POLE_TOLERANCE:
            bad = max(self.poles(), key=abs)
            z = f"{bad.real:.9g}" if abs(bad.imag) < 1e-12 else f"{bad:.9g}"
            raise UserError(f"the {what} is unstable: pole z = {z} lies outside the unit "
                            f"circle (|z| = {max(mags):.9g} > 1; d1 {self.d1:.9g}, d2 "
                            f"{self.d2:.9g})")
        return self

    def is_stable(self) -> bool:
        """Both poles strictly inside the unit circle (the Jury conditions, exact for order 2).

        The double integrator is not (its poles sit on the circle): it is still a valid plant
        for the paper's structure, so loading never requires stability; the places that do
        (identified full models, randomized samples) call `check_stable`."""
        return abs(self.d2) < 1.0 and abs(self.d1) < 1.0 + self.d2

    def check_stable(self, what: str = "plant") -> Plant:
        if not self.is_stable():
            p = ", ".join(f"{z:.6g}" for z in self.poles())
            raise UserError(f"the {what} is unstable: poles {p} (d1 {self.d1:.9g}, "
                            f"d2 {self.d2:.9g})")
        return self

    def dc_gain(self) -> float:
        """Steady-state metres per input unit (inf for the double integrator)."""
        den = 1.0 + self.d1 + self.d2
        return (self.n1 + self.n2) / den if den != 0.0 else math.inf

    def time_constants(self) -> tuple[float, ...]:
        """-dt / ln(p) of the real, positive poles, in seconds (empty when complex)."""
        p = self.poles()
        if np.any(np.abs(p.imag) > 1e-12) or np.any(p.real <= 0) or np.any(p.real >= 1):
            return ()
        return tuple(sorted((-self.dt / math.log(float(z.real)) for z in p), reverse=True))

    # ------------------------------------------------------------------ conversions

    def in_volts(self) -> Plant:
        """The same plant with u in volts (s = 10 u / 3.3)."""
        if self.input_unit == "V":
            return self
        return replace(self, n1=self.n1 * SPEED_PER_VOLT, n2=self.n2 * SPEED_PER_VOLT,
                       input_unit="V")

    def linear(self) -> Any:
        """The SPEC episode's `snnir.episode.LinearPlant` (input in volts, as networks emit)."""
        from snnir.episode import LinearPlant

        p = self.in_volts()
        return LinearPlant(p.d1, p.d2, p.n1, p.n2, p.dt)

    def step(self, h: Any, h_prev: Any, u: Any, u_prev: Any) -> Any:
        """h_{k+1} from (h_k, h_{k-1}, u_k, u_{k-1}), in SPEC's order of operations."""
        return -self.d1 * h - self.d2 * h_prev + self.n1 * u + self.n2 * u_prev

    def simulate(self, u: Any, x0: float = 0.0, x_prev: float = 0.0,
                 u_prev: float = 0.0) -> np.ndarray:
        """Open-loop deviations x_k (k = 0 .. T-1) for inputs u_k, SPEC's recursion
        x_{k+1} = step(x_k, x_{k-1}, u_k, u_{k-1}) from x_0 = x0, x_{-1} = x_prev,
        u_{-1} = u_prev (all zero: from rest)."""
        u = np.asarray(u, dtype=np.float64).ravel()
        x = np.empty(u.size)
        h, h_prev, up = float(x0), float(x_prev), float(u_prev)
        for k in range(u.size):
            x[k] = h
            h, h_prev = self.step(h, h_prev, u[k], up), h
            up = u[k]
        return x

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the controllable canonical form of this transfer function."""
        a = np.array([[-self.d1, -self.d2], [1.0, 0.0]])
        return a, np.array([[1.0], [0.0]]), np.array([[self.n1, self.n2]])

    def continuous_tf(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((b1, b0), (a1, a0)) of G(s) = (b1 s + b0) / (s^2 + a1 s + a0), the continuous
        system whose ZOH at dt is this plant (matrix logarithm; needs scipy)."""
        linalg = require("scipy.linalg", "sim")
        a, b, c = self.state_space()
        m = np.zeros((3, 3))
        m[:2, :2], m[:2, 2:], m[2, 2] = a, b, 1.0
        p = self.poles()
        if np.any((np.abs(p.imag) < 1e-12) & (p.real <= 0)):
            raise UserError(f"no continuous equivalent: a pole on the negative real axis "
                            f"({', '.join(f'{z:.6g}' for z in p)})")
        log = linalg.logm(m)
        if np.max(np.abs(np.imag(log))) > 1e-9:
            raise UserError("no real continuous equivalent of this plant")
        lg = np.real(log) / self.dt
        ac, bc = lg[:2, :2], lg[:2, 2:]
        return _tf_of_ss(ac, bc, c)

    def resample(self, dt: float) -> Plant:
        """The same continuous dynamics sampled with a ZOH every `dt` seconds (needs scipy)."""
        if abs(dt - self.dt) < 1e-15:
            return self
        (b1, b0), (a1, a0) = self.continuous_tf()
        d1, d2, n1, n2 = zoh(b1, b0, a1, a0, dt)
        if self.structure == "double_integrator":
            d1, d2 = -2.0, 1.0      # exact by construction; keep the structure recognisable
        return replace(self, d1=d1, d2=d2, n1=n1, n2=n2, dt=dt, provenance=None)

    # ------------------------------------------------------------------ plant.json

    def to_dict(self, provenance: dict[str, Any] | None = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "format": PLANT_FORMAT, "version": PLANT_VERSION,
            "d1": self.d1, "d2": self.d2, "n1": self.n1, "n2": self.n2, "dt": self.dt,
            "input_unit": self.input_unit, "operating_point": self.operating_point,
            "structure": self.structure,
        }
        if self.name:
            d["name"] = self.name
        if self.meta:
            d["meta"] = self.meta
        prov = provenance if provenance is not None else self.provenance
        if prov:
            d["provenance"] = prov
        return d

    @classmethod
    def from_dict(cls, obj: Any, *, source: str | None = None) -> Plant:
        def where(path: str) -> str:
            return f"{source}: {path}" if source else path

        if not isinstance(obj, dict):
            raise UserError("a plant must be a JSON object", where=where("$"))
        if obj.get("format", PLANT_FORMAT) != PLANT_FORMAT:
            raise UserError(f"format must be {PLANT_FORMAT!r}, got {obj.get('format')!r}",
                            where=where("$.format"))
        if obj.get("version", PLANT_VERSION) != PLANT_VERSION:
            raise UserError(f"unsupported version {obj.get('version')!r} (this reads "
                            f"{PLANT_VERSION})", where=where("$.version"))
        known = {"format", "version", "d1", "d2", "n1", "n2", "dt", "input_unit",
                 "operating_point", "structure", "name", "meta", "provenance"}
        for k in obj:
            if k not in known:
                raise UserError(f"unknown field (known: {', '.join(sorted(known))})",
                                where=where(f"$.{k}"))
        for k in ("d1", "d2", "n1", "n2", "dt"):
            if k not in obj:
                raise UserError("missing", where=where(f"$.{k}"))
        for k in ("meta", "provenance"):
            if k in obj and not isinstance(obj[k], dict):
                raise UserError("must be an object", where=where(f"$.{k}"))
        for k in ("name", "input_unit"):
            if k in obj and not isinstance(obj[k], str):
                raise UserError("must be a string", where=where(f"$.{k}"))
        try:
            plant = cls(obj["d1"], obj["d2"], obj["n1"], obj["n2"], obj["dt"],
                        input_unit=obj.get("input_unit", "V"),
                        operating_point=obj.get("operating_point", 0.0),
                        name=obj.get("name", ""), meta=dict(obj.get("meta", {})),
                        provenance=obj.get("provenance"))
        except UserError as exc:
            raise UserError(exc.message, where=where(exc.where or "$")) from None
        if "structure" in obj and obj["structure"] != plant.structure:
            raise UserError(f"says {obj['structure']!r} but the coefficients are "
                            f"{plant.structure!r}", where=where("$.structure"))
        try:
            return plant.check_poles()
        except UserError as exc:
            raise UserError(exc.message, where=where("$.d1, $.d2")) from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Plant:
        """plant.json: strict JSON (`nbcore.fileio.read_json`), fields checked, and a pole
        outside the unit circle refused (`check_poles`)."""
        from nbcore.fileio import read_json

        return cls.from_dict(read_json(path), source=str(path))

    def save(self, path: str | os.PathLike[str], *, seed: int | None = None,
             **extra: Any) -> None:
        """Write plant.json atomically with this run's provenance (an unstable plant is refused:
        nothing writes a plant.json that `load` would refuse)."""
        from nbcore.fileio import write_json

        self.check_poles()
        from nbcore.provenance import provenance

        write_json(path, self.to_dict(provenance(seed=seed, **extra)))


def _tf_of_ss(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[tuple[float, float],
                                                                    tuple[float, float]]:
    """((b1, b0), (a1, a0)) of C (sI - A)^-1 B for a 2x2 A: den s^2 - tr(A) s + det(A),
    num (CB) s + C (A - tr(A) I) B (adj(sI - A) = sI + A - tr(A) I for 2x2)."""
    tr = float(np.trace(a))
    det = float(a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
    b1 = float((c @ b).item())
    b0 = float((c @ (a - tr * np.eye(2)) @ b).item())
    return (b1, b0), (-tr, det)


def zoh(b1: float, b0: float, a1: float, a0: float, dt: float) -> tuple[float, float, float,
                                                                        float]:
    """(d1, d2, n1, n2) of the ZOH discretization of (b1 s + b0) / (s^2 + a1 s + a0)
    (scipy.signal.cont2discrete on the controllable canonical state space)."""
    signal = require("scipy.signal", "sim")
    a = np.array([[-a1, -a0], [1.0, 0.0]])
    b = np.array([[1.0], [0.0]])
    c = np.array([[b1, b0]])
    ad, bd, cd, _, _ = signal.cont2discrete((a, b, c, np.zeros((1, 1))), dt, method="zoh")
    (n1, n2), (m1, m0) = _tf_of_ss(ad, bd, cd)
    # discrete den z^2 - tr z + det = z^2 + d1 z + d2
    return m1, m0, n1, n2


# ---------------------------------------------------------------------------- defaults


def authors_30hz(unit: str = "V") -> Plant:
    """The authors' identified 30 Hz range model (docs/REFERENCES.md), in speed units or volts."""
    p = Plant.from_tf(AUTHORS_30HZ_NUM, AUTHORS_30HZ_DEN, AUTHORS_DT, input_unit="speed",
                      name="authors-30Hz")
    return p if unit == "speed" else replace(p.in_volts(), name="authors-30Hz-V")


def default_plant() -> Plant:
    """The project's default: the authors' model at 5 Hz, input in volts (numpy only)."""
    return Plant(DEFAULT_D1, DEFAULT_D2, DEFAULT_N1, DEFAULT_N2, DEFAULT_DT, input_unit="V",
                 name="authors-5Hz-V",
                 meta={"derivation": "authors' 30 Hz model -> continuous (inverse ZOH) -> ZOH "
                       "at 0.2 s; s = 10 u / 3.3"})


def load_plant(path: str | os.PathLike[str] | None) -> Plant:
    """`--plant PATH`, or the default plant when PATH is None."""
    return default_plant() if path is None else Plant.load(path)


# ---------------------------------------------------------------------------- continuous


@dataclass(frozen=True)
class ContinuousModel:
    """G(s) = gain (1 - s/zero) / ((1 + tau1 s)(1 + tau2 s)), input in `input_unit`.

    The physically meaningful parameters that domain randomization perturbs. `zero` is the
    zero's location in rad/s (positive: right half plane, the authors' model has 1.489);
    None for no zero."""

    gain: float
    tau1: float
    tau2: float
    zero: float | None
    input_unit: str = "speed"

    def tf(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((b1, b0), (a1, a0)) of (b1 s + b0) / (s^2 + a1 s + a0)."""
        tt = self.tau1 * self.tau2
        b0 = self.gain / tt
        b1 = 0.0 if self.zero is None else -self.gain / (self.zero * tt)
        return (b1, b0), ((self.tau1 + self.tau2) / tt, 1.0 / tt)

    def discretize(self, dt: float = DEFAULT_DT, unit: str = "V", **kw: Any) -> Plant:
        """ZOH at dt; with unit "V" the input is scaled by s = 10 u / 3.3."""
        (b1, b0), (a1, a0) = self.tf()
        d1, d2, n1, n2 = zoh(b1, b0, a1, a0, dt)
        p = Plant(d1, d2, n1, n2, dt, input_unit=self.input_unit, **kw)
        return p.in_volts() if unit == "V" else p

    @classmethod
    def from_plant(cls, plant: Plant) -> ContinuousModel:
        """The continuous parameters of a discrete plant with two real stable poles."""
        (b1, b0), (a1, a0) = plant.continuous_tf()
        disc = a1 * a1 - 4 * a0
        if disc < 0 or a0 <= 0 or a1 <= 0:
            raise UserError("domain randomization needs two real, stable poles; this plant "
                            f"has s^2 + {a1:.6g} s + {a0:.6g}")
        r = math.sqrt(disc)
        p1, p2 = (-a1 + r) / 2, (-a1 - r) / 2        # both < 0
        return cls(b0 / a0, -1 / p1, -1 / p2, (b0 / -b1) if b1 != 0 else None,
                   plant.input_unit)

    def perturbed(self, rng: np.random.Generator, pct: float) -> ContinuousModel:
        """Each of gain, tau1, tau2 and zero scaled by an independent U(1 - x, 1 + x)."""
        if not 0.0 <= pct < 100.0:
            raise UserError(f"perturbation must be in [0, 100) %, got {pct}")
        x = pct / 100.0
        f = rng.uniform(1 - x, 1 + x, size=4)
        return ContinuousModel(self.gain * f[0], self.tau1 * f[1], self.tau2 * f[2],
                               None if self.zero is None else self.zero * f[3],
                               self.input_unit)


#: The authors' model in continuous form (gain 2.70 m/speed unit, tau 13.0 s and 4.64 s,
#: RHP zero 1.489 rad/s).
AUTHORS_CONTINUOUS = ContinuousModel(
    AUTHORS_CONT_B0 / AUTHORS_CONT_A0,
    *sorted((2.0 / (AUTHORS_CONT_A1 + s * math.sqrt(AUTHORS_CONT_A1 ** 2 - 4 * AUTHORS_CONT_A0))
             for s in (-1.0, 1.0)), reverse=True),
    AUTHORS_CONT_B0 / -AUTHORS_CONT_B1,
)


def randomized_plants(n: int, pct: float, seed: int, *, base: ContinuousModel | None = None,
                      dt: float = DEFAULT_DT, unit: str = "V") -> list[Plant]:
    """`n` plants with the continuous parameters of `base` (default: the authors' model)
    perturbed by +-pct %, each discretized with a ZOH and checked stable."""
    base = AUTHORS_CONTINUOUS if base is None else base
    rng = np.random.Generator(np.random.PCG64(seed))
    out = []
    for i in range(n):
        m = base.perturbed(rng, pct)
        p = m.discretize(dt, unit, name=f"randomized-{i}",
                         meta={"gain": m.gain, "tau1": m.tau1, "tau2": m.tau2, "zero": m.zero,
                               "pct": pct, "seed": seed})
        out.append(p.check_stable(f"randomized plant {i}"))
    return out
