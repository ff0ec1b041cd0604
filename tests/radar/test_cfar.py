from __future__ import annotations

import numpy as np

from radar.pipeline import AltitudePipeline, PipelineConfig


def test_false_alarm_rate_on_noise_only_frames(params):
    pfa = 0.02
    pipe = AltitudePipeline(params, PipelineConfig(pfa=pfa))
    rng = np.random.default_rng(11)
    n = 1500
    shape = (params.n_rx, params.n_chirps, params.n_samples)
    hits = 0
    for _ in range(n):
        x = 3.0 * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        hits += pipe.process(np.round(x).astype(np.complex64)).reason != "no_detection"
    rate = hits / n
    # 1500 frames at 2 %: about 30 hits, so a factor of 2.5 either way is far outside noise
    assert pfa / 2.5 < rate < pfa * 2.5, rate
