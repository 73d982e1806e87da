"""Target trajectories: the Gym's default linear target, the paper's aperiodic pulses A, B, C,
and any user-given action schedule, each rolled out from the quiescent cavity with the lid
already at the schedule's initial value (the Gym's convention for its ``target.npz``)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdejepa.envs.ns2d import DEFAULT_CONFIG, NSConfig, rollout
from pdejepa.threads import torch_threads

# (baseline a0, [(c_k, mu_k, sigma_k), ...]) from the paper's table of pulse parameters.
PULSES: dict[str, tuple[float, list[tuple[float, float, float]]]] = {
    "A": (2.4, [(1.10, 0.040, 0.012), (-1.00, 0.095, 0.015), (1.20, 0.155, 0.010)]),
    "B": (2.2, [(0.90, 0.025, 0.006), (-1.15, 0.055, 0.010), (0.75, 0.112, 0.020), (1.35, 0.170, 0.008)]),
    "C": (2.6, [(-0.65, 0.030, 0.018), (1.25, 0.080, 0.008), (-1.35, 0.128, 0.012), (0.70, 0.178, 0.006)]),
}
TARGET_NAMES = ("linear", "A", "B", "C")
ACTION_LOW, ACTION_HIGH = 0.0, 4.0


@dataclass(frozen=True)
class Target:
    """A target: its generating actions (T,) and its fields (T+1, ny, nx, 2)."""

    name: str
    actions: np.ndarray
    fields: np.ndarray
    initial_lid: float


def pulse_signal(name: str, t: np.ndarray) -> np.ndarray:
    """a_X(t) = a0 + sum_k c_k exp(-((t - mu_k) / sigma_k)^2 / 2)."""
    a0, pulses = PULSES[name]
    t = np.asarray(t, dtype=np.float64)
    return a0 + sum(c * np.exp(-0.5 * ((t - mu) / s) ** 2) for c, mu, s in pulses)


def linear_signal(t: np.ndarray) -> np.ndarray:
    """The Gym's default target action a(t) = 4 - 10 t (the paper's text says 3 - 5t; its
    oracle reward of -18.19 fits only this one)."""
    return 4.0 - 10.0 * np.asarray(t, dtype=np.float64)


def schedule(name: str, cfg: NSConfig = DEFAULT_CONFIG) -> tuple[float, np.ndarray]:
    """(initial lid value a(0), actions a_k = a(t_{k+1}) for k = 0..T-1) of a named target."""
    t = np.arange(cfg.n_frames) * cfg.dt
    if name == "linear":
        sig = linear_signal(t)
    elif name in PULSES:
        sig = pulse_signal(name, t)
    else:
        raise ValueError(f"unknown target {name!r}; expected one of {TARGET_NAMES} or a .npy file")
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
    acts = np.asarray(actions, dtype=np.float64)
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
    lid, acts = schedule(name, cfg)
    return target_from_actions(acts, lid, name, cfg)


def load_target(spec: str, cfg: NSConfig = DEFAULT_CONFIG) -> Target:
    """A target from a name (linear, A, B, C) or a path to a .npy action schedule."""
    if spec in TARGET_NAMES:
        return named_target(spec, cfg)
    path = Path(spec)
    if path.suffix != ".npy" or not path.is_file():
        raise ValueError(f"target must be one of {TARGET_NAMES} or an existing .npy file, got {spec!r}")
    try:
        acts = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError):  # pickled, truncated or not a .npy file at all
        raise ValueError(f"cannot read target schedule {path}: it is not a NumPy .npy array file "
                         "(write one with numpy.save)") from None
    if not isinstance(acts, np.ndarray) or not np.issubdtype(acts.dtype, np.number):
        raise ValueError(f"target schedule {path} must hold a numeric array, got {getattr(acts, 'dtype', type(acts))}")
    return target_from_actions(acts, name=path.stem, cfg=cfg)
