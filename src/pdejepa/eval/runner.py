"""The closed-loop episode runner: B episodes in lockstep, the problem's exact plant in the loop."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from pdejepa.corruption import Corruption, Sensor
from pdejepa.target import Target
from pdejepa.eval.controllers import Controller, PrivilegedController
from pdejepa.fill import harmonic_fill
from pdejepa.limits import check_episode_seeds


@dataclass(frozen=True)
class Episodes:
    """What a batch of episodes produced."""

    seeds: list[int]
    fields: np.ndarray  # (B, T+1, *state_shape) the true frames, frame 0 the initial state
    actions: np.ndarray  # (B, T) the executed action of each native step
    plan_seconds: np.ndarray  # (B, n_control) wall time of ``act`` per control step, per episode
    returns: np.ndarray  # (B,) the benchmark's native return of each episode, scored by the plant that ran it


def run_episodes(controller: Controller, target: Target, seeds, corruption: Corruption = Corruption(),
                 initial: np.ndarray | None = None, progress: bool = False, fill: bool = False) -> Episodes:
    """Run ``controller`` on its problem's seeded initial states (or the frames ``initial``)
    against ``target``; each action is held ``controller.stride`` native steps (the last one
    possibly shorter) and simulated in float64. ``fill``: the controller receives each
    measurement with its hidden points filled from the observed ones (:func:`harmonic_fill`)
    and no mask. ``progress`` draws a bar."""
    seeds = check_episode_seeds(seeds)
    if not seeds:
        raise ValueError("run_episodes needs at least one episode seed")
    problem = controller.problem
    if initial is not None:
        initial, shape = np.asarray(initial), (len(seeds), *problem.state_shape)
        if initial.dtype.kind not in "iuf" or initial.shape != shape:
            raise ValueError(f"the initial frames must be real numbers of shape {shape} (one frame per seed), "
                             f"got {initial.dtype} of shape {initial.shape}")
        if not np.isfinite(initial).all():
            raise ValueError("the initial frames contain NaN or infinite values")
    controller.reset(target, len(seeds))  # (checks the target against the problem before anything is allocated)
    plant = problem.make_plant()
    state = plant.start(seeds, initial)
    frames0 = plant.frames(state)
    b, n_steps, stride = len(seeds), target.actions.shape[0], controller.stride
    fields = np.empty((b, n_steps + 1) + frames0.shape[1:])
    fields[:, 0] = frames0
    actions = np.empty((b, n_steps))
    sensor = Sensor(corruption, seeds, frames0.shape[1:])
    times = []
    for t in tqdm(range(0, n_steps, stride), desc=controller.name, disable=not progress, leave=False):
        measurement, mask = sensor.measure(fields[:, : t + 1])
        if fill and mask is not None:
            measurement, mask = harmonic_fill(measurement, mask), None
        if isinstance(controller, PrivilegedController):
            controller.observe_state(state, t)
        tic = time.perf_counter()
        a = np.asarray(controller.act(measurement, t, mask), dtype=np.float64)
        times.append(time.perf_counter() - tic)
        if a.shape != (b,):
            raise ValueError(f"controller {controller.name} returned actions of shape {a.shape}, not ({b},)")
        a = problem.check_actions(a, f"the actions of controller {controller.name}")
        for k in range(t, min(t + stride, n_steps)):
            state = plant.step(state, a, k)
            fields[:, k + 1] = plant.frames(state)
            actions[:, k] = a
        plant.check_frames(fields[:, t + 1:k + 2], first_step=t + 1)
    per_episode = np.repeat(np.asarray(times)[None] / b, b, axis=0)
    return Episodes(seeds, fields, actions, per_episode, plant.native_returns(fields, target, actions))
