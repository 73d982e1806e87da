"""``pdejepa/NavierStokes2D-v0``: the lid-driven cavity as a gymnasium environment.

A drop-in for PDE Control Gym's NavierStokes2D (same scheme, same reward, same seeded
initial conditions), stepping the exact fast solver of :mod:`pdejepa.problems.ns2d.solver` on NumPy.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pdejepa.problems.env_action import check_reset, one_action, real_array
from pdejepa.problems.ns2d.initial_conditions import gym_initial_condition
from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig, require_finite_frames, solver
from pdejepa.problems.ns2d.targets import ACTION_HIGH, ACTION_LOW, Target, load_target, target_from_actions
from pdejepa.problems.ns2d import reward as ns2d_reward


class NavierStokes2DEnv(gym.Env):
    """Boundary control of the 2D lid-driven cavity.

    Observation: the velocity field (21, 21, 2). Action: the lid speed in ``Box(0, 4, (1,))``
    (the Gym declares [-1, 1] by mistake); an action outside it is clipped and flagged in
    ``info["action_clipped"]``, a NaN or infinite one raises ``ValueError``.
    Reward: the Gym's ``-||U - U*||^2 / (2*21*21) - 0.05 (a - 2)^2`` on the new frame.
    The episode terminates after 199 steps.

    ``reset(seed=s)`` draws the Gym's constant initial condition for seed s;
    ``reset(options={"initial_fields": F, "initial_pressure": P, "target": T})`` sets them,
    T being a target name (linear, A, B, C), a .npy path, a (199,) action schedule or a
    :class:`Target` of the cavity, checked as a schedule is (default: the Gym's linear target).
    """

    metadata = {"render_modes": []}

    def __init__(self, target: Any = "linear", config: NSConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        self._sim = solver(config)
        self._default_target = self._resolve_target(target)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=config.field_shape, dtype=np.float64)
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, shape=(1,), dtype=np.float32)
        self._state = None
        self._k = 0
        self.target = self._default_target

    def _resolve_target(self, target: Any) -> Target:
        if isinstance(target, Target):
            return self._check_target(target)
        if isinstance(target, str):
            return load_target(target, self.config)
        return target_from_actions(real_array(target, "the target's actions"), cfg=self.config)

    def _check_target(self, target: Target) -> Target:
        """A given :class:`Target` as read-only float64 copies, refused unless it is one of this
        cavity's (another problem's has other shapes): the reward reads its frame k at step k,
        so a short, non-finite or out-of-range one would fail or score NaN mid-episode."""
        cfg = self.config
        actions = real_array(target.actions, f"the actions of target {target.name!r}")
        fields = real_array(target.fields, f"the fields of target {target.name!r}")
        if actions.shape != (cfg.n_steps,) or fields.shape != (cfg.n_frames, *cfg.field_shape):
            raise ValueError(f"target {target.name!r} is not a cavity target: it needs actions ({cfg.n_steps},) and "
                             f"fields {(cfg.n_frames, *cfg.field_shape)}, got {actions.shape} and {fields.shape}")
        if not (np.isfinite(actions).all() and np.isfinite(fields).all()):
            raise ValueError(f"target {target.name!r} contains NaN or infinite values")
        if actions.min() < ACTION_LOW or actions.max() > ACTION_HIGH:
            raise ValueError(f"the actions of target {target.name!r} leave the action range "
                             f"[{ACTION_LOW}, {ACTION_HIGH}]")
        actions.setflags(write=False)
        fields.setflags(write=False)
        return dataclasses.replace(target, actions=actions, fields=fields)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # Everything that can fail is checked before the env changes: a failed reset leaves
        # the env as it was (its episode, target and random stream).
        options = check_reset(seed, options)
        seed = None if seed is None else int(seed)  # gymnasium takes a Python int only (not np.int64)
        keys = [k for k in options if not isinstance(k, str)]
        if keys:
            raise ValueError(f"reset options are named by strings, got the key {keys[0]!r}")
        unknown = set(options) - {"initial_fields", "initial_pressure", "target"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}")
        target = self._resolve_target(options["target"]) if "target" in options else self._default_target
        fields = None
        if "initial_fields" in options:
            fields = real_array(options["initial_fields"], "initial_fields")
            if fields.shape != self.config.field_shape:
                raise ValueError(f"initial_fields must be {self.config.field_shape}, got {fields.shape}")
            if not np.isfinite(fields).all():
                raise ValueError("initial_fields contains NaN or infinite values")
        pressure = None
        if "initial_pressure" in options:
            pressure = self._pressure(options["initial_pressure"])
        super().reset(seed=seed)
        if fields is None:
            draw_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
            fields, p = gym_initial_condition(draw_seed, self.config)
            pressure = self._pressure(p) if pressure is None else pressure
        self.target = target
        self._state = self._sim.initial_state(fields, self._pressure(0.0) if pressure is None else pressure)
        self._k = 0
        return fields.copy(), {"time_index": 0}

    def _pressure(self, p) -> np.ndarray:
        """A pressure field (ny, nx) from a scalar or an array of that shape, finite."""
        shape = (self.config.ny, self.config.nx)
        p = real_array(p, "initial_pressure")
        if p.shape not in ((), shape):
            raise ValueError(f"initial_pressure must be a number or {shape}, got shape {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("initial_pressure contains NaN or infinite values")
        return np.broadcast_to(p, shape).copy()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if self._k >= self.config.n_steps:
            raise RuntimeError("the episode has ended: call reset()")
        given, applied = one_action(action, ACTION_LOW, ACTION_HIGH, "lid speed")
        state = self._sim.step(self._state, np.asarray(applied))
        obs = state.fields
        try:
            require_finite_frames(obs[None, None], first_step=self._k + 1)
        except ValueError:
            self._state = None  # the episode cannot go on: reset() starts a new one
            raise
        self._state, self._k = state, self._k + 1
        reward = float(ns2d_reward.frame_reward(obs, self.target.fields[self._k], applied))
        info = {"time_index": self._k, "applied_action": applied, "action_clipped": applied != given}
        return obs.copy(), reward, self._k >= self.config.n_steps, False, info
