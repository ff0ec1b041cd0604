"""With a calibration file the pipeline's output is the one it had before self-calibration.

The digests below were made from the code of commit 0450fcc (before issue 16's changes) with
`_digests()` of this file. Each case is digested twice: the exact float64 bytes (the promise:
bit-identical on the machine they were made on) and values rounded to 1e-9 (what must hold
on any machine: BLAS kernels chosen per CPU may move the last bit of a matmul).
"""

from __future__ import annotations

import hashlib
import warnings

import numpy as np

from radar.calibration import background_from
from radar.frames import RadarParams
from radar.pipeline import AltitudePipeline, PipelineConfig, process_recording
from radar.simulate import Scene, altitude_profile, simulate_recording

#: the simulator's defaults of 0450fcc, spelled out so that later defaults do not move them
LEGACY_SCENE = dict(n_scatterers=64, footprint_deg=3.0, multipath_db=-12.0,
                    clutter=((0.08, 0.0), (0.22, -12.0)), clutter_jitter=0.02, dc_codes=20.0,
                    noise_codes=3.0, adc=True, floor=True, hardware_seed=0)
CASES = {
    "fit_-5dB": (-5.0, "fit", 0),
    "fit_+10dB": (10.0, "fit", 1),
    "parabolic_0dB": (0.0, "parabolic", 2),
}
EXPECTED = {
    "fit_-5dB": ("a67bf276e025f08ad19f3be1", "cd41eae87ef5b6236cd34c92"),
    "fit_+10dB": ("7108ab422237aa17686666fb", "e0aa4936c2b3e418bf064343"),
    "parabolic_0dB": ("78237715277b8f14c769ef23", "f4782651551f55dc6cdd16b4"),
}
EXPECTED_CSV = ("b888ef6cd2cbb433894e587f", "e664e04ca748dd2ee9577987")


def _recording(snr: float, seed: int):
    params = RadarParams()
    scene = Scene(snr_db=snr, **LEGACY_SCENE)
    t, h, v = altitude_profile([0.4, 1.0, 2.5, 3.8], dwell=2.0, climb_rate=1.0,
                               frame_period=params.frame_period, wobble=0.02)
    rec = simulate_recording(params, scene, h, v, t, seed=seed)
    cal = simulate_recording(params, scene.without_floor(), np.ones(40), np.zeros(40),
                             seed=seed + 100)
    return rec, background_from(cal)


def _digest(out: dict[str, np.ndarray], decimals: int | None) -> str:
    h = hashlib.sha256()
    for key in ("range", "velocity", "snr_db"):
        x = np.asarray(out[key], np.float64)
        if decimals is not None:
            x = np.round(x, decimals) + 0.0          # + 0.0: -0.0 and 0.0 hash alike
        h.update(x.tobytes())
    h.update(np.asarray(out["valid"], bool).tobytes())
    h.update(",".join(out["reason"].tolist()).encode())
    return h.hexdigest()[:24]


def _digests() -> dict[str, tuple[str, str]]:
    found = {}
    for name, (snr, refine, seed) in CASES.items():
        rec, bg = _recording(snr, seed)
        pipe = AltitudePipeline(rec.params, PipelineConfig(refine=refine), bg)
        out = process_recording(rec.iq, pipe)
        found[name] = (_digest(out, None), _digest(out, 9))
    return found


def _csv_digests(tmp) -> tuple[str, str]:
    """`radar altitude --calibration`: the columns it had (the first seven) of every row."""
    from neuroblimp.cli import main
    from radar.calibration import save_calibration
    from radar.frames import save_recording

    rec, _ = _recording(0.0, 3)
    cal = simulate_recording(rec.params, Scene(snr_db=0.0, **LEGACY_SCENE).without_floor(),
                             np.ones(40), np.zeros(40), seed=103)
    save_recording(tmp / "f.npz", rec)
    save_calibration(tmp / "cal.npz", cal)
    assert main(["radar", "altitude", str(tmp / "f.npz"), "--calibration",
                 str(tmp / "cal.npz"), "-o", str(tmp / "a.csv")]) == 0
    rows = [ln.split(",")[:7] for ln in (tmp / "a.csv").read_text().splitlines()
            if not ln.startswith("#")]
    exact = hashlib.sha256("\n".join(",".join(r) for r in rows).encode()).hexdigest()[:24]
    rounded = [[c if i in (0, 5) or not c else f"{float(c):.9f}" for i, c in enumerate(r)]
               for r in rows[1:]]
    rnd = hashlib.sha256(repr((rows[0], rounded)).encode()).hexdigest()[:24]
    return exact, rnd


def test_calibrated_output_is_unchanged():
    found = _digests()
    for name, (exact, rounded) in EXPECTED.items():
        assert found[name][1] == rounded, f"{name}: output changed with a calibration"
        if found[name][0] != exact:
            warnings.warn(f"{name}: same to 1e-9 but not bit-identical on this machine "
                          "(BLAS kernel?)", stacklevel=1)



def test_altitude_csv_with_calibration_is_unchanged(tmp_path):
    exact, rounded = _csv_digests(tmp_path)
    assert rounded == EXPECTED_CSV[1], "radar altitude --calibration: the CSV changed"
    if exact != EXPECTED_CSV[0]:
        warnings.warn("CSV same to 1e-9 but not bit-identical on this machine",
                      stacklevel=1)


if __name__ == "__main__":
    import pathlib
    import tempfile

    for k, v in _digests().items():
        print(f'    "{k}": {v!r},')
    with tempfile.TemporaryDirectory() as d:
        print("EXPECTED_CSV =", _csv_digests(pathlib.Path(d)))
