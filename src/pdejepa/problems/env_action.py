"""What every problem's gymnasium env and simulator check of their inputs: one finite real action
clipped to its Box (as gymnasium's own wrappers clip), real-valued arrays, and a reset seed the
benchmark's ``np.random.seed`` accepts, each with a clear error for anything else."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np
import torch

from pdejepa.limits import MAX_GYM_SEED, check_int


def check_positive(config, names: tuple[str, ...], what: str) -> None:
    """A ValueError naming each of ``config``'s settings ``names`` that is not a finite number > 0
    (a zero step or viscosity divides by zero, a NaN one simulates NaN, a negative density runs)."""
    bad = {k: getattr(config, k) for k in names}
    bad = {k: v for k, v in bad.items()
           if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0)}
    if bad:
        kind = "a finite number" if len(bad) == 1 else "finite numbers"
        raise ValueError(f"{what}'s {', '.join(bad)} must be {kind} > 0, got "
                         + ", ".join(f"{k}={v!r}" for k, v in bad.items()))


def check_real(x, what: str):
    """``x`` (an array, a tensor or a number) unchanged; a ValueError naming ``what`` for complex or
    non-numeric values (NumPy would drop an imaginary part with only a warning)."""
    if isinstance(x, torch.Tensor):
        if x.is_complex() or x.dtype == torch.bool:
            raise ValueError(f"{what} must be real numbers, got a {x.dtype} tensor")
    elif np.asarray(x).dtype.kind not in "iuf":
        raise ValueError(f"{what} must be real numbers, got {np.asarray(x).dtype} values")
    return x


def real_array(x, what: str) -> np.ndarray:
    """``x`` as a float64 array, after :func:`check_real`."""
    check_real(x, what)
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x).astype(np.float64)


def check_episodes(u0, policy, n_steps: int):
    """The 1D simulators' ``rollout`` input: ``u0`` (B >= 1, nx) real and finite, as float64 NumPy
    (a tensor as it is); ``policy`` a callable or real, finite actions (B, K >= n_steps)."""
    check_real(u0, "the initial states")
    lib = torch if isinstance(u0, torch.Tensor) else np
    u = u0 if lib is torch else np.asarray(u0, dtype=np.float64)
    if u.ndim != 2:
        raise ValueError(f"the initial states must be (B, nx), got shape {tuple(u.shape)}")
    if u.shape[0] == 0:
        raise ValueError("rollout of an empty batch: the initial states must hold at least one episode")
    if not lib.isfinite(u).all():
        raise ValueError("the initial states contain NaN or infinite values")
    if not callable(policy):
        check_real(policy, "the actions")
        a = policy if isinstance(policy, torch.Tensor) else np.asarray(policy)
        if a.ndim != 2 or a.shape[0] != u.shape[0] or a.shape[1] < n_steps:
            raise ValueError(f"the actions must be (B, K) with B = {u.shape[0]} and K >= {n_steps}, got {tuple(a.shape)}")
        if not (torch.isfinite(a) if isinstance(a, torch.Tensor) else np.isfinite(a)).all():
            raise ValueError("the actions contain NaN or infinite values")
    return u


def step_actions(policy, u, k: int):
    """Control step ``k``'s actions of a rollout: the callable ``policy``'s answer to states ``u``
    (B, nx), checked to be B real, finite values, or column ``k`` of the checked action array."""
    if not callable(policy):
        return policy[:, k]
    a = check_real(policy(u), f"the policy's actions at step {k}")
    finite = torch.isfinite(a).all() if isinstance(a, torch.Tensor) else np.isfinite(np.asarray(a)).all()
    if not finite:
        raise ValueError(f"the policy's actions at step {k} contain NaN or infinite values")
    return a


def one_action(action, low: float, high: float, what: str) -> tuple[float, float]:
    """(the number given, that number clipped to [low, high]); ValueError naming ``what``
    (e.g. "lid speed") for another shape, a complex, NaN or infinite value."""
    a = real_array(action, f"the action ({what})").reshape(-1)
    if a.size != 1:
        raise ValueError(f"the action is one {what}, got shape {np.shape(action)}")
    if not np.isfinite(a).all():
        raise ValueError(f"the action must be finite, got {a[0]}")
    return float(a[0]), float(np.clip(a[0], low, high))


def check_reset(seed, options) -> dict:
    """The reset's options as a dict, after checking ``seed`` (None or an integer in 0..2**32-1)
    and ``options`` (None or a mapping): before anything of the env changes."""
    if seed is not None:
        check_int(seed, "seed", 0, MAX_GYM_SEED)  # (None, or one the Gym's np.random.seed takes)
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict (or None), got {type(options).__name__}")
    return dict(options or {})
