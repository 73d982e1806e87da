"""Target trajectories: the Gym's default linear target, the paper's aperiodic pulses A, B, C,
a seeded family of unseen random pulse schedules ``random:K``, and any user-given action
schedule, each rolled out from the quiescent cavity with the lid already at the schedule's
initial value (the Gym's convention for its ``target.npz``).

Unseen goals, ``random:K`` (K an integer in 0..2**31-1): the K-th member of a family of
Gaussian-pulse schedules modelled on the paper's A, B, C and fixed before any result,

    a(t) = clip(a0 + sum_k c_k exp(-((t - mu_k) / sigma_k)^2 / 2), 0, 4),

with baseline a0 ~ U(2.0, 2.8), pulse count n uniform in {2, 3, 4}, amplitudes c_k of random
sign (+-1 with probability 1/2) and |c_k| ~ U(0.6, 1.4), centres mu_k ~ U(0.02, 0.18) and
widths sigma_k ~ U(0.006, 0.020), all independent (the ``RANDOM_*`` constants below). Member
K is drawn from ``np.random.default_rng([RANDOM_FAMILY_SEED, K])`` alone, in the order a0, n,
signs, |c|, mu, sigma (each of the last four as one vector of n), with the pulses then listed
by centre: it never depends on numpy's global state or on which members were drawn before.
Sampled like A, B, C (``schedule``): a(0) is the initial lid and the actions are
a_k = a(t_{k+1}), t_j = j dt. ``random_pulses(K)`` gives a member's parameters. Members
K < 100 may be used for tuning; K >= 100 are held out for reporting (``docs/data.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from pathlib import Path

import numpy as np

from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig, rollout
from pdejepa.problems.env_action import real_array
from pdejepa.target import MEMBER_K_MAX, Pulses, Target, member_index, pulse_signal
from pdejepa.threads import torch_threads

# (baseline a0, [(c_k, mu_k, sigma_k), ...]) from the paper's table of pulse parameters.
PULSES: dict[str, tuple[float, list[tuple[float, float, float]]]] = {
    "A": (2.4, [(1.10, 0.040, 0.012), (-1.00, 0.095, 0.015), (1.20, 0.155, 0.010)]),
    "B": (2.2, [(0.90, 0.025, 0.006), (-1.15, 0.055, 0.010), (0.75, 0.112, 0.020), (1.35, 0.170, 0.008)]),
    "C": (2.6, [(-0.65, 0.030, 0.018), (1.25, 0.080, 0.008), (-1.35, 0.128, 0.012), (0.70, 0.178, 0.006)]),
}
TARGET_NAMES = ("linear", "A", "B", "C")
ACTION_LOW, ACTION_HIGH = 0.0, 4.0

# The random:K family (see the module docstring); fixed before any result was seen.
RANDOM_FAMILY_SEED = 31_415_926  # member K is drawn from np.random.default_rng([RANDOM_FAMILY_SEED, K])
RANDOM_PREFIX = "random:"
RANDOM_K_MAX = MEMBER_K_MAX  # K in 0..RANDOM_K_MAX
RANDOM_BASELINE = (2.0, 2.8)  # a0 ~ U(2.0, 2.8)
RANDOM_N_PULSES = (2, 4)  # n uniform in {2, 3, 4} (both ends included)
RANDOM_AMPLITUDE = (0.6, 1.4)  # |c_k| ~ U(0.6, 1.4), sign +-1 with probability 1/2 each
RANDOM_CENTRE = (0.02, 0.18)  # mu_k ~ U(0.02, 0.18); the episode is t in [0, 0.199]
RANDOM_WIDTH = (0.006, 0.020)  # sigma_k ~ U(0.006, 0.020)
_RANDOM_FORM = "random:K with K an integer in 0..2**31-1, e.g. random:100"
FILE_PREFIX = "file:"  # a .npy schedule's target name: file:STEM:SHA (file_target_name)

def random_index(spec: str) -> int | None:
    """K for a spec ``random:K``; None for a spec that does not start with ``random:``; a
    ValueError naming the expected form for a malformed one (``random:``, ``random:x``,
    ``random:-1``, K > 2**31-1)."""
    return member_index(spec, RANDOM_PREFIX, _RANDOM_FORM)


def random_pulses(k: int) -> Pulses:
    """Member K of the random:K family: (a0, [(c_k, mu_k, sigma_k), ...]) ordered by centre,
    drawn from ``np.random.default_rng([RANDOM_FAMILY_SEED, K])`` alone (module docstring)."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= RANDOM_K_MAX:
        raise ValueError(f"random family index must be an integer in 0..2**31-1, got {k!r}")
    rng = np.random.default_rng([RANDOM_FAMILY_SEED, int(k)])
    a0 = float(rng.uniform(*RANDOM_BASELINE))
    n = int(rng.integers(RANDOM_N_PULSES[0], RANDOM_N_PULSES[1] + 1))
    sign = rng.choice([-1.0, 1.0], n)
    c = sign * rng.uniform(*RANDOM_AMPLITUDE, n)
    mu = rng.uniform(*RANDOM_CENTRE, n)
    sigma = rng.uniform(*RANDOM_WIDTH, n)
    order = np.argsort(mu, kind="stable")
    return a0, [(float(c[i]), float(mu[i]), float(sigma[i])) for i in order]


def random_signal(k: int, t: np.ndarray) -> np.ndarray:
    """Member K of the random:K family at times ``t``, clipped to the action range [0, 4]."""
    return np.clip(pulse_signal(random_pulses(k), t), ACTION_LOW, ACTION_HIGH)


def linear_signal(t: np.ndarray) -> np.ndarray:
    """The Gym's default target action a(t) = 4 - 10 t (the paper's text says 3 - 5t; its
    oracle reward of -18.19 fits only this one)."""
    return 4.0 - 10.0 * np.asarray(t, dtype=np.float64)


def schedule(name: str, cfg: NSConfig = DEFAULT_CONFIG) -> tuple[float, np.ndarray]:
    """(initial lid value a(0), actions a_k = a(t_{k+1}) for k = 0..T-1) of a named target
    (linear, A, B, C or random:K)."""
    t = np.arange(cfg.n_frames) * cfg.dt
    k = random_index(name)
    if k is not None:
        sig = random_signal(k, t)
    elif name == "linear":
        sig = linear_signal(t)
    elif name in PULSES:
        sig = pulse_signal(PULSES[name], t)
    else:
        raise ValueError(f"unknown target {name!r}; expected one of {TARGET_NAMES}, {_RANDOM_FORM}, "
                         "or a .npy file")
    return float(sig[0]), sig[1:]


def quiescent_with_lid(lid: float, cfg: NSConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The rest state with the lid already moving: u[-1, 1:-1] = lid, all else 0."""
    f = np.zeros(cfg.field_shape)
    f[-1, 1:-1, 0] = lid
    return f


def target_from_actions(actions: np.ndarray, initial_lid: float | None = None, name: str = "custom",
                        cfg: NSConfig = DEFAULT_CONFIG) -> Target:
    """Roll a user-given schedule (T,) out from the quiescent cavity (lid at ``initial_lid``,
    default the first action)."""
    acts = real_array(actions, "a target schedule")
    if acts.ndim != 1 or acts.shape[0] != cfg.n_steps:
        raise ValueError(f"a target schedule must have shape ({cfg.n_steps},), got {acts.shape}")
    if not np.isfinite(acts).all():
        raise ValueError("the target schedule contains NaN or infinite values")
    if acts.min() < ACTION_LOW or acts.max() > ACTION_HIGH:
        raise ValueError(f"the target schedule leaves the action range [{ACTION_LOW}, {ACTION_HIGH}]")
    lid = float(acts[0]) if initial_lid is None else float(initial_lid)
    # One thread: a one-row rollout runs no slower on it, and MKL rounds one- and two-row
    # products differently under other thread counts, which would make every target (and the
    # corpus's near-target initial states) depend on the machine's thread settings.
    with torch_threads(1):
        fields = rollout(quiescent_with_lid(lid, cfg)[None], acts[None], config=cfg)[0]
    fields.setflags(write=False)
    acts.setflags(write=False)
    return Target(name, acts, fields, lid)


@functools.lru_cache(maxsize=16)
def named_target(name: str, cfg: NSConfig = DEFAULT_CONFIG) -> Target:
    """A named target (linear, A, B, C or random:K), rolled out once per name and config."""
    lid, acts = schedule(name, cfg)
    return target_from_actions(acts, lid, name, cfg)


MAX_FILE_VALUES = 10**6  # a schedule file's values read at most (a header can claim any shape)


def load_target(spec: str, cfg: NSConfig = DEFAULT_CONFIG) -> Target:
    """A target from a name (linear, A, B, C), ``random:K`` or a path to a .npy action schedule.

    ``random:K`` (K an integer in 0..2**31-1) is the K-th member of the seeded random
    Gaussian-pulse family described in the module docstring (``random_pulses(K)`` gives its
    parameters); it depends on K alone. K < 100 may be used for tuning, K >= 100 is held out
    for reporting. A malformed ``random:`` spec raises a ValueError naming the form."""
    k = random_index(spec)
    if k is not None:
        return named_target(f"{RANDOM_PREFIX}{k}", cfg)  # random:007 and random:7 are one target
    if spec in TARGET_NAMES:
        return named_target(spec, cfg)
    path = Path(spec)
    if path.suffix != ".npy" or not path.is_file():
        raise ValueError(f"target must be one of {TARGET_NAMES} or an existing .npy file, got {spec!r} "
                         f"(or {_RANDOM_FORM})")
    unreadable = ValueError(f"cannot read target schedule {path}: it is not a NumPy .npy array file "
                            "(write one with numpy.save)")
    try:
        with open(path, "rb") as f:  # the header's shape, before an array of any size is allocated
            version = np.lib.format.read_magic(f)
            shape = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                     else np.lib.format.read_array_header_2_0)(f)[0]
    except (ValueError, OSError, EOFError):  # not a .npy file at all
        raise unreadable from None
    if math.prod(shape) > MAX_FILE_VALUES:
        raise ValueError(f"target schedule {path} holds an array of shape {shape}: a schedule is one action per "
                         "control step")
    try:
        acts = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError):  # pickled or truncated
        raise unreadable from None
    if not isinstance(acts, np.ndarray) or not np.issubdtype(acts.dtype, np.number):
        raise ValueError(f"target schedule {path} must hold a numeric array, got {getattr(acts, 'dtype', type(acts))}")
    target = target_from_actions(acts, cfg=cfg)
    return dataclasses.replace(target, name=file_target_name(path, target.actions))


def file_target_name(path: Path, actions: np.ndarray) -> str:
    """A schedule file's target name, ``file:STEM:SHA`` (SHA: the first 12 hex digits of its actions'
    SHA-256): never a named target's (a file linear.npy is not ``linear``), and two files of one stem
    but other schedules are two targets (results pair, and optima match, by the target's name)."""
    return f"{FILE_PREFIX}{path.stem}:{hashlib.sha256(actions.tobytes()).hexdigest()[:12]}"
