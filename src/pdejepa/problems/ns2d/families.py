"""The eight action families of the corpus, each a generator of one lid-speed signal.

A generator gets the controller's decision times ``t`` (seconds, one per held action) and a
NumPy ``Generator`` and returns one value per decision in [0, 4]. Parameter ranges are broad
on purpose: the families must reach every state the evaluation tasks visit (levels across
[0, 4], the linear target's -10/s slope, the pulses' flanks of up to ~100/s) without
reproducing any evaluation schedule (see ``docs/data.md``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pdejepa.problems.ns2d import NS2D
from pdejepa.problems.ns2d.targets import ACTION_HIGH, ACTION_LOW

Family = Callable[[np.ndarray, np.random.Generator], np.ndarray]
EPISODE = 0.2  # seconds: 199 native steps of 1e-3 plus the initial frame


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def constant(t, rng):
    """One level ~ U(0, 4); half of them near-constant, with held white jitter of std <= 0.1."""
    jitter = rng.uniform(0.0, 0.1) if rng.random() < 0.5 else 0.0
    return rng.uniform(ACTION_LOW, ACTION_HIGH) + jitter * rng.standard_normal(t.shape)


def ramp(t, rng):
    """Hold a0, ramp linearly to a1 over a log-uniform 5-200 ms, hold a1: slopes ~5 to ~800 /s."""
    a0, a1 = rng.uniform(ACTION_LOW, ACTION_HIGH, 2)
    duration = _log_uniform(rng, 0.005, EPISODE)
    t0 = rng.uniform(0.0, EPISODE - duration)
    return a0 + (a1 - a0) * np.clip((t - t0) / duration, 0.0, 1.0)


def piecewise_constant(t, rng):
    """2-8 segments at uniform random switch times, each a level ~ U(0, 4)."""
    n = rng.integers(2, 9)
    switches = np.sort(rng.uniform(0.0, EPISODE, n - 1))
    return rng.uniform(ACTION_LOW, ACTION_HIGH, n)[np.searchsorted(switches, t)]


def bang_bang(t, rng):
    """Alternation between a low level in [0, 0.5] and a high one in [3.5, 4] (exactly 0 and 4
    half the time), 1-10 switches at uniform random times."""
    lo, hi = (ACTION_LOW, ACTION_HIGH) if rng.random() < 0.5 else (rng.uniform(0, 0.5), rng.uniform(3.5, 4))
    switches = np.sort(rng.uniform(0.0, EPISODE, rng.integers(1, 11)))
    phase = (np.searchsorted(switches, t) + rng.integers(2)) % 2
    return np.where(phase == 1, hi, lo)


def smooth_random(t, rng):
    """White noise smoothed by a Gaussian of log-uniform 3-50 ms, scaled to a random mean in
    [0.5, 3.5] and std in [0.2, 1.2]."""
    scale = _log_uniform(rng, 0.003, 0.05)
    pad = 3 * scale
    grid = np.linspace(-pad, EPISODE + pad, 400)
    noise = rng.standard_normal(grid.shape)
    kernel = np.exp(-0.5 * ((t[:, None] - grid[None, :]) / scale) ** 2)
    x = kernel @ noise
    x = (x - x.mean()) / (x.std() + 1e-12)
    return rng.uniform(0.5, 3.5) + rng.uniform(0.2, 1.2) * x


def pulses(t, rng):
    """A baseline ~ U(0.5, 3.5) plus 1-6 Gaussian bumps with signed amplitudes |c| ~ U(0.3, 2),
    centres ~ U(0, 0.2) and widths log-uniform 4-40 ms, all independent (no fixed pattern)."""
    n = rng.integers(1, 7)
    c = rng.choice([-1.0, 1.0], n) * rng.uniform(0.3, 2.0, n)
    mu = rng.uniform(0.0, EPISODE, n)
    sigma = np.exp(rng.uniform(np.log(0.004), np.log(0.04), n))
    bumps = c[:, None] * np.exp(-0.5 * ((t[None, :] - mu[:, None]) / sigma[:, None]) ** 2)
    return rng.uniform(0.5, 3.5) + bumps.sum(axis=0)


def periodic(t, rng):
    """Sine, triangle or square wave of log-uniform period 20-400 ms, random phase, mean in
    [1, 3], amplitude in [0.2, 2]."""
    phase = 2 * np.pi * t / _log_uniform(rng, 0.02, 0.4) + rng.uniform(0, 2 * np.pi)
    kind = rng.integers(3)
    if kind == 0:
        wave = np.sin(phase)
    elif kind == 1:
        wave = 2 / np.pi * np.arcsin(np.sin(phase))
    else:
        wave = np.sign(np.sin(phase))
    return rng.uniform(1.0, 3.0) + rng.uniform(0.2, 2.0) * wave


def random_walk(t, rng):
    """Gaussian increments of log-uniform std 0.02-0.3 per decision from a start ~ U(0, 4),
    reflected at 0 and 4."""
    x = rng.uniform(ACTION_LOW, ACTION_HIGH) + np.cumsum(
        _log_uniform(rng, 0.02, 0.3) * rng.standard_normal(t.shape))
    span = ACTION_HIGH - ACTION_LOW
    folded = np.mod(x - ACTION_LOW, 2 * span)
    return ACTION_LOW + np.where(folded > span, 2 * span - folded, folded)


GENERATORS: dict[str, Family] = {f.__name__: f for f in (
    constant, ramp, piecewise_constant, bang_bang, smooth_random, pulses, periodic, random_walk)}
assert tuple(GENERATORS) == NS2D.families


def draw(family: str, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One signal of ``family`` at decision times ``t``, clipped to the actuator range."""
    return np.clip(GENERATORS[family](t, rng), ACTION_LOW, ACTION_HIGH)


def decision_times(stride: int, n_steps: int, dt: float) -> np.ndarray:
    """Time of each controller decision: decision j is applied from native step j*stride on
    and, like the targets' schedules (a_k = a(t_{k+1})), sampled at t = (j*stride + 1) dt."""
    return (np.arange(0, n_steps, stride) + 1) * dt


def hold(decisions: np.ndarray, stride: int, n_steps: int) -> np.ndarray:
    """Per-native-step actions: each decision repeated ``stride`` times, cut to ``n_steps``."""
    return np.repeat(decisions, stride, axis=-1)[..., :n_steps]
