"""The radar altitude as the controller sees it: Gaussian noise, delay, dropouts, outliers.

The Gaussian part is SPEC's counter-based noise (`snnir.noise`), so that a simulation with
noise only reproduces the SPEC episode of the evolution exactly. Delay, dropouts and outliers
(for the reliability tests) draw from their own generator, keyed by (seed, episode), so that
turning them on never changes the Gaussian samples.

    reading_k = h_{k - delay} + n_k                      (h_j = h_0 for j < 0)
    dropout (probability p_drop): no new reading, the last one is held (what the runtime does)
    outlier (probability p_out):  reading replaced by U(outlier_low, outlier_high)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from nbcore.errors import UserError

#: Default radar noise [m] (the training noise; the radar's +-0.2 m is about two sigma).
DEFAULT_NOISE_STD = 0.1


@dataclass(frozen=True)
class SensorConfig:
    noise_std: float = DEFAULT_NOISE_STD   # Gaussian std [m]
    delay_steps: int = 0                   # readings lag the true altitude by this many steps
    dropout_p: float = 0.0                 # probability that a step has no new reading
    outlier_p: float = 0.0                 # probability that a reading is an outlier
    outlier_low: float = 0.0               # outliers are uniform in [low, high] [m] (the
    outlier_high: float = 4.0              # authors gate detections to 0-4 m)

    def __post_init__(self) -> None:
        if not self.noise_std >= 0:
            raise UserError(f"sensor noise must be >= 0, got {self.noise_std}")
        if self.delay_steps < 0:
            raise UserError(f"sensor delay must be >= 0 steps, got {self.delay_steps}")
        for name in ("dropout_p", "outlier_p"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise UserError(f"sensor {name} must be in [0, 1), got {v}")
        if not self.outlier_low <= self.outlier_high:
            raise UserError("sensor outlier_low must be <= outlier_high")

    @property
    def gaussian_only(self) -> bool:
        return self.delay_steps == 0 and self.dropout_p == 0 and self.outlier_p == 0


class SensorModel:
    """One episode's radar: `measure(h_true, n_k)` once per step, `n_k` the Gaussian sample
    (from `noise()`, SPEC's values)."""

    def __init__(self, config: SensorConfig | None = None, seed: int = 0,
                 episode: int = 0) -> None:
        self.config = config or SensorConfig()
        self.seed = int(seed)
        self.reset(episode)

    def noise(self, n_episodes: int, n_steps: int) -> np.ndarray:
        """SPEC's Gaussian noise (R, T) of this sensor's std and seed."""
        from snnir.noise import episode_noise

        return episode_noise(self.seed, n_episodes, n_steps, self.config.noise_std)

    def reset(self, episode: int = 0) -> None:
        self.episode = int(episode)
        # a separate stream per (seed, episode): the Gaussian samples never move
        self._rng = np.random.Generator(np.random.PCG64([self.seed % 2**63, self.episode,
                                                         0x5E05]))
        self._history: deque[float] = deque(maxlen=self.config.delay_steps + 1)
        self._last: float | None = None
        self.dropped = 0
        self.outliers = 0

    def measure(self, h_true: float, n_k: float) -> float:
        cfg = self.config
        if not self._history:
            self._history.extend([h_true] * (cfg.delay_steps + 1))   # h_j = h_0 for j < 0
        else:
            self._history.append(h_true)
        if cfg.gaussian_only:
            reading = h_true + n_k          # SPEC's order of operations, bit for bit
        else:
            drop = self._rng.random() < cfg.dropout_p
            out = self._rng.random() < cfg.outlier_p
            spurious = self._rng.uniform(cfg.outlier_low, cfg.outlier_high)
            if drop and self._last is not None:
                self.dropped += 1
                return self._last
            reading = self._history[0] + n_k
            if out:
                self.outliers += 1
                reading = spurious
        self._last = reading
        return reading
