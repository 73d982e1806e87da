"""Bounds on the sizes a user passes (candidates, horizons, iterations, batches, ranges), checked
before anything is allocated, so that a typo is a one-line error naming the option and its limit,
never an allocator traceback or a machine swapped to death. Limits that depend on the machine are
derived from the memory it has free."""

from __future__ import annotations

import argparse
import os

import numpy as np

MAX_SAMPLES = 65_536  # MPPI candidates per episode
MAX_ITERATIONS = 1_000  # MPPI refinements per plan
MAX_NOISE_BETA = 4.0  # the sampling noise's spectral exponent (1/f^beta over the horizon)
MAX_OPTIMAL_ITERATIONS = 100_000  # Adam steps of the optimal schedule (100x the largest default)
MAX_TRAIN_STEPS = 10_000_000  # optimiser steps of one training run (the paper's preset: 60,000)
MAX_STEPS_WINDOW = 10_000  # rollout steps a cost term may name (@a-b); a horizon is far shorter
MAX_RANGE_MEMBERS = 10_000  # members of a seeded goal family audited in one command
MAX_SEED = 2**63 - 1  # torch.Generator.manual_seed's range
MAX_GYM_SEED = 2**32 - 1  # an episode's seed: the Gym draws its initial states after np.random.seed(s)
# The planner sums weighted costs in float32 (max 3.4e38): weights up to 1e12 (the committed
# points' reach 100) leave the terms' values 26 decades before a cost overflows to inf and the
# MPPI weights turn NaN.
MAX_WEIGHT = 1e12
# The MPPI weights divide float32 costs by the temperature, which rounds to 0 below float32's
# smallest normal (1.2e-38): NaN weights. 1e-12 lies far below the committed points' (>= 0.004)
# and the tuner's range (two decades either side of a point's).
MIN_TEMPERATURE = 1e-12
# A setpoint's squared error times MAX_WEIGHT over a horizon's steps stays below float32's max
# up to |setpoint| ~ 1e13; 1e9 keeps four decades of that, and the committed setpoints are O(1).
MAX_SETPOINT = 1e9
# Float32 noise of a sigma past 3.4e38 is inf (and NaN where the draw is 0); the box clips any
# sigma far beyond its width, so 1e12 refuses nothing that plans differently.
MAX_SIGMA = 1e12


def max_threads() -> int:
    """The most intra-op threads a command may ask torch for: four per core of this machine (past
    the cores, threads only wait on each other; thousands would exhaust its memory)."""
    return 4 * (os.cpu_count() or 1)


def available_memory() -> int:
    """Bytes this machine has free (MemAvailable), or its total memory where that is not known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_fits(nbytes: float, option: str) -> None:
    """A ValueError naming ``option`` when about ``nbytes`` would not fit in half the free memory."""
    free = available_memory()
    if nbytes > free / 2:
        raise ValueError(f"{option} asks for about {nbytes / 2**30:.1f} GiB, more than half of the "
                         f"{free / 2**30:.1f} GiB this machine has free; choose a smaller value")


def check_int(value: int, option: str, lo: int, hi: int) -> int:
    """``value`` as an int when it is an integer (a NumPy one too, not a bool) in lo..hi; a
    ValueError naming ``option`` and the range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{option} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


def check_episode_seeds(seeds) -> list[int]:
    """``seeds`` (an iterable of integers: range(3), [0, 7]) as ints, each in 0..MAX_GYM_SEED: a
    string would run its characters as seeds ("10": 1 and 0), a float or bool be truncated."""
    if isinstance(seeds, (str, bytes)):
        raise TypeError(f"episode seeds are integers, e.g. range(3) or [0, 7], got the text {seeds!r} "
                        "(pdejepa.eval.simulate.parse_seeds reads '0-49')")
    return [check_int(s, "an episode seed (the Gym's np.random.seed)", 0, MAX_GYM_SEED) for s in seeds]


def positive_int(text: str) -> int:
    """An argparse type: a count of at least 1 (the benchmark scripts' repeats, steps, episodes)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
    return value
