"""The closed-loop episode runner: B episodes in lockstep, the exact simulator in the loop."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from pdejepa.corruption import Corruption, Sensor
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import require_finite_frames, solver
from pdejepa.envs.targets import ACTION_HIGH, ACTION_LOW, Target
from pdejepa.eval.controllers import Controller, PrivilegedController


@dataclass(frozen=True)
class Episodes:
    """What a batch of episodes produced."""

    seeds: list[int]
    fields: np.ndarray  # (B, T+1, ny, nx, 2) the true fields, frame 0 the initial condition
    actions: np.ndarray  # (B, T) the executed action of each native step
    plan_seconds: np.ndarray  # (B, n_control) wall time of ``act`` per control step, per episode


def run_episodes(controller: Controller, target: Target, seeds, corruption: Corruption = Corruption(),
                 initial: tuple[np.ndarray, np.ndarray] | None = None, progress: bool = False) -> Episodes:
    """Run ``controller`` on the Gym's seeded initial conditions (or ``initial`` = (fields,
    pressure)) against ``target``; each action is held ``controller.stride`` native steps
    (the last one possibly shorter) and simulated in float64. ``progress`` draws a bar."""
    seeds = [int(s) for s in seeds]
    fields0, pressure0 = gym_initial_conditions(seeds) if initial is None else initial
    b, n_steps, stride = len(seeds), target.actions.shape[0], controller.stride
    sim = solver()
    state = sim.initial_state(torch.from_numpy(np.array(fields0, dtype=np.float64)),
                              torch.from_numpy(np.array(pressure0, dtype=np.float64)))
    fields = np.empty((b, n_steps + 1) + fields0.shape[1:])
    fields[:, 0] = fields0
    actions = np.empty((b, n_steps))
    sensor = Sensor(corruption, seeds, fields0.shape[1:])
    controller.reset(target, b)
    times = []
    for t in tqdm(range(0, n_steps, stride), desc=controller.name, disable=not progress, leave=False):
        measurement, mask = sensor.measure(fields[:, : t + 1])
        if isinstance(controller, PrivilegedController):
            controller.observe_state(state, t)
        tic = time.perf_counter()
        a = np.asarray(controller.act(measurement, t, mask), dtype=np.float64)
        times.append(time.perf_counter() - tic)
        if a.shape != (b,) or not np.isfinite(a).all() or a.min() < ACTION_LOW or a.max() > ACTION_HIGH:
            raise ValueError(f"controller {controller.name} returned invalid actions {a!r}")
        for k in range(t, min(t + stride, n_steps)):
            state = sim.step(state, torch.from_numpy(a))
            fields[:, k + 1] = state.fields.numpy()
            actions[:, k] = a
        require_finite_frames(fields[:, t + 1:k + 2], first_step=t + 1)
    per_episode = np.repeat(np.asarray(times)[None] / b, b, axis=0)
    return Episodes(seeds, fields, actions, per_episode)
