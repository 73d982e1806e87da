"""Measurement corruptions (the paper's corrupted-observation diagnostic). They touch only what
the controller sees: the simulator and the target stay clean.

``Corruption`` and ``Sensor`` are what the evaluation measures through; ``CorruptionMix`` is a
distribution over such corruptions, for fitting probes on corrupted measurements (see
:func:`pdejepa.plan.probe_data.rollout_latents`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np


def recent_rms(history: np.ndarray, window: int) -> np.ndarray:
    """Each channel's RMS over the last ``window`` frames of ``history`` (B, t+1, *grid, C), or
    over all of them when there are fewer: (B, C). The scale of :class:`Corruption`'s noise."""
    recent = history[:, -window:]
    return np.sqrt(np.mean(np.square(recent), axis=tuple(range(1, recent.ndim - 1))))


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


def hidden_points(missing: float, n_points: int) -> int:
    """How many of a grid's ``n_points`` a ``missing`` share hides: the nearest whole number."""
    return int(round(missing * n_points))


class Sensor:
    """Measures a batch of episodes; per-episode random streams keyed by the episode seed, so a
    seed sees the same mask and noise whatever else is in the batch."""

    def __init__(self, corruption: Corruption, seeds, field_shape: tuple[int, ...]) -> None:
        self._setup(corruption, [np.random.default_rng([corruption.seed, int(s)]) for s in seeds], field_shape)

    @classmethod
    def from_streams(cls, corruption: Corruption, rngs, field_shape: tuple[int, ...]) -> "Sensor":
        """A sensor drawing each episode's mask and noise from the given streams (one
        ``np.random.Generator`` per episode) instead of streams keyed by seeds."""
        sensor = cls.__new__(cls)
        sensor._setup(corruption, list(rngs), field_shape)
        return sensor

    def _setup(self, corruption: Corruption, rngs: list, field_shape: tuple[int, ...]) -> None:
        """``field_shape``: one frame, (*grid, C); the mask hides points of the grid."""
        self.corruption = corruption
        self.rngs = rngs
        grid = tuple(field_shape[:-1])
        n_points = int(np.prod(grid))
        self.mask = None
        if corruption.missing > 0:
            n_hidden = hidden_points(corruption.missing, n_points)
            self.mask = np.ones((len(self.rngs),) + grid)
            for m, rng in zip(self.mask, self.rngs):
                m.reshape(-1)[rng.choice(n_points, n_hidden, replace=False)] = 0.0

    def measure(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(measurement (B, *grid, C), mask (B, *grid) or None) from the clean frames so far (B, t+1, *grid, C)."""
        current = history[:, -1]
        if self.corruption.clean:
            return current, None
        out = current.copy()
        if self.corruption.noise > 0:
            rms = recent_rms(history, self.corruption.window)  # (B, 2)
            noise = np.stack([rng.standard_normal(current.shape[1:]) for rng in self.rngs])
            out += self.corruption.noise * rms.reshape(rms.shape[0], *[1] * (current.ndim - 2), -1) * noise
        if self.mask is not None:
            out *= self.mask[..., None]
        return out, self.mask


# ---------------------------------------------------------------- a mix, for fitting probes
MIX_MODELS = ("noise", "missing")  # in canonical spec order
_MIX_LIMITS = {"noise": 10.0, "missing": 1.0}  # exclusive upper bounds of a level
_MIX_FORM = ("expected a comma-separated list like 'noise:0.05-0.15,missing:0.05-0.25': each of "
             "noise, missing at most once, with a level 'x' or a range 'lo-hi', finite, 0 <= lo <= hi, "
             "noise < 10, missing < 1")
_NUMBER = r"(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"\s*({_NUMBER})\s*(?:-\s*({_NUMBER})\s*)?")


@dataclass(frozen=True)
class CorruptionMix:
    """A distribution over measurement corruptions, to fit probes on what a controller measures
    under a corruption rather than on clean fields.

    ``noise`` and ``missing`` are each a level range ``(lo, hi)`` in :class:`Corruption`'s
    units (noise: the noise std as a fraction of each channel's recent RMS; missing: the
    fraction of hidden pixels), or None when the mix does not use that model.

    Sampling rule (:meth:`draw`, one trajectory at a time): choose uniformly one of {clean} +
    the listed models (so with both listed: clean, noise and missing 1/3 each), then its level
    uniformly in its range. The trajectory is then measured as the evaluation measures an
    episode (:class:`Sensor`, with ``window`` = :class:`Corruption`'s default of 10 native
    frames): noise is redrawn for every measured frame, scaled by the RMS over the last
    ``window`` native frames up to it; a missing-pixel mask is drawn once and fixed for the
    whole trajectory. ``str(mix)`` (= ``mix.spec``) is the canonical spec,
    :func:`parse_corruption_mix`'s input.
    """

    noise: tuple[float, float] | None = None
    missing: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        ranges = self.ranges
        if not ranges:
            raise ValueError(f"a corruption mix needs at least one model; {_MIX_FORM}")
        for name, rng in ranges.items():
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: need a (lo, hi) pair, got {rng!r}; {_MIX_FORM}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi < _MIX_LIMITS[name]):
                raise ValueError(f"{name}: bad range {lo!r}-{hi!r}; {_MIX_FORM}")
            object.__setattr__(self, name, (lo, hi))

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """The listed models' level ranges, in canonical order."""
        return {name: getattr(self, name) for name in MIX_MODELS if getattr(self, name) is not None}

    @property
    def spec(self) -> str:
        """The canonical spec string, e.g. ``noise:0.05-0.15,missing:0.2`` (a single level
        where lo == hi); ``parse_corruption_mix(mix.spec) == mix``."""
        return ",".join(f"{name}:{lo!r}" if lo == hi else f"{name}:{lo!r}-{hi!r}"
                        for name, (lo, hi) in self.ranges.items())

    def __str__(self) -> str:
        return self.spec

    def draw(self, rng: np.random.Generator) -> Corruption:
        """One trajectory's corruption (model, then level: the sampling rule above) from ``rng``;
        ``Corruption()`` (clean) when the draw is clean."""
        choices = (None,) + tuple(self.ranges)
        name = choices[int(rng.integers(len(choices)))]
        if name is None:
            return Corruption()
        lo, hi = self.ranges[name]
        return Corruption(**{name: float(rng.uniform(lo, hi))})

    def measure(self, fields: np.ndarray, times, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """What a controller measures of one trajectory's clean native frames ``fields`` (T+1,
        ny, nx, 2) at native frames ``times`` under a corruption drawn from the mix:
        (measurements (len(times), ny, nx, 2), the fixed mask (ny, nx) with 1 = observed, or
        None when no pixel is hidden). Everything is drawn from ``rng``: first the corruption
        (:meth:`draw`), then the mask and the noise as a :class:`Sensor` draws them."""
        sensor = Sensor.from_streams(self.draw(rng), [rng], fields.shape[1:])
        frames = np.stack([sensor.measure(fields[None, : t + 1])[0][0] for t in times])
        return frames, None if sensor.mask is None else sensor.mask[0]


def parse_corruption_mix(spec: str) -> CorruptionMix:
    """A :class:`CorruptionMix` from a spec like ``noise:0.05-0.15,missing:0.05-0.25`` (or
    ``noise:0.1``, a single level); ValueError, showing the expected form, for anything else."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"empty corruption mix {spec!r}; {_MIX_FORM}")
    ranges: dict[str, tuple[float, float]] = {}
    for item in spec.split(","):
        name, sep, levels = item.partition(":")
        name = name.strip()
        match = _RANGE.fullmatch(levels)
        if not sep or name not in MIX_MODELS or match is None:
            raise ValueError(f"bad corruption mix item {item.strip()!r} in {spec!r}; {_MIX_FORM}")
        if name in ranges:
            raise ValueError(f"{name} listed twice in {spec!r}; {_MIX_FORM}")
        lo = float(match.group(1))
        ranges[name] = (lo, float(match.group(2)) if match.group(2) is not None else lo)
    return CorruptionMix(**ranges)
