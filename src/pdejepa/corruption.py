"""Measurement corruptions (the paper's corrupted-observation diagnostic). They touch only what
the controller sees: the simulator and the target stay clean."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Corruption:
    """``noise``: Gaussian noise with std ``noise`` x each velocity channel's RMS over the last
    ``window`` native frames (per episode, redrawn every measurement); ``missing``: a fixed
    random mask per episode hiding that fraction of pixels (zeroed, and reported as a mask)."""

    noise: float = 0.0
    missing: float = 0.0
    window: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.noise and 0.0 <= self.missing < 1.0) or self.window < 1:
            raise ValueError(f"need noise >= 0, 0 <= missing < 1, window >= 1: {self}")

    @property
    def clean(self) -> bool:
        return self.noise == 0.0 and self.missing == 0.0


class Sensor:
    """Measures a batch of episodes; per-episode random streams keyed by the episode seed, so a
    seed sees the same mask and noise whatever else is in the batch."""

    def __init__(self, corruption: Corruption, seeds, field_shape: tuple[int, int, int]) -> None:
        self.corruption = corruption
        self.rngs = [np.random.default_rng([corruption.seed, int(s)]) for s in seeds]
        ny, nx, _ = field_shape
        self.mask = None
        if corruption.missing > 0:
            n_hidden = int(round(corruption.missing * ny * nx))
            self.mask = np.ones((len(self.rngs), ny, nx))
            for m, rng in zip(self.mask, self.rngs):
                m.reshape(-1)[rng.choice(ny * nx, n_hidden, replace=False)] = 0.0

    def measure(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(measurement (B, ny, nx, 2), mask or None) from the clean frames so far (B, t+1, ny, nx, 2)."""
        current = history[:, -1]
        if self.corruption.clean:
            return current, None
        out = current.copy()
        if self.corruption.noise > 0:
            recent = history[:, -self.corruption.window:]
            rms = np.sqrt(np.mean(np.square(recent), axis=(1, 2, 3)))  # (B, 2)
            noise = np.stack([rng.standard_normal(current.shape[1:]) for rng in self.rngs])
            out += self.corruption.noise * rms[:, None, None, :] * noise
        if self.mask is not None:
            out *= self.mask[..., None]
        return out, self.mask
