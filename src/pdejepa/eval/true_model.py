"""True-model MPPI, for every problem: the JEPA controller's solver with the exact plant in place of
the world model, started from the true state. What a perfect world model would reach with this
planner: a privileged baseline.

Its cost is the problem's choice (``Problem.true_model_point``): an operating point's cost string
read on the true states (the ``field`` readout is the state itself, each probe the observable's
own formula), or, with none, minus the plant's native reward of the held native steps
(``Plant.native_cost``). The plant rolls the candidates out (``Plant.candidate_rollout``); the
problem says in what precision and how many episodes at a time (memory)."""

from __future__ import annotations

import math

import numpy as np
import torch

from pdejepa.plan.costs import Goal, Readouts
from pdejepa.plan.mppi import MPPIConfig, initial_plan, solve
from pdejepa.controller import PrivilegedController
from pdejepa.plan.operating_point import OperatingPoint, SetpointIntegrator
from pdejepa.problem import Problem
from pdejepa.target import window_means


# What one plan holds at once, in copies of its candidates' frames: the plant's list of frames and
# their stack, and the cost's differences to the goal and the simulator step's temporaries (measured
# at GiB sizes, one thread: 2.1x the frames on the two 1D problems, 3.0x on the cavity, whose
# native cost reads every frame)
CANDIDATE_COPIES = 4


def planned_together(problem: Problem, episodes: int) -> int:
    """How many of ``episodes`` one plan rolls out together (the problem's ``true_model_chunk``)."""
    return min(episodes, problem.true_model_chunk or episodes)


def candidate_bytes(problem: Problem, samples: int, horizon: int, episodes: int) -> int:
    """About the memory one plan of ``episodes`` takes: the frames after every native step of every
    candidate (``Plant.candidate_rollout``: each of the ``horizon`` values held ``hold`` native steps)
    of the episodes planned together, in the problem's precision, ``CANDIDATE_COPIES`` times."""
    itemsize = torch.empty((), dtype=getattr(torch, problem.true_model_dtype)).element_size()
    frames = planned_together(problem, episodes) * samples * horizon * problem.hold * math.prod(problem.state_shape)
    return CANDIDATE_COPIES * frames * itemsize


class TrueModelMPPI(PrivilegedController):
    """``stride`` (default the problem's hold) > 1 plans as a stride-S world model does: each
    planned value held S native steps, replanned every S steps, the cost reading the state after
    each held value."""

    name = "true-mppi"

    def __init__(self, problem: Problem, mppi: MPPIConfig = MPPIConfig(), seed: int = 0,
                 point: OperatingPoint | None = None, stride: int | None = None) -> None:
        self.problem, self.seed, self.point = problem, seed, point
        self.stride = problem.hold if stride is None else stride
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1, got {self.stride}")
        self.plant = problem.make_plant()
        self.dtype = getattr(torch, problem.true_model_dtype)
        self.chunk = problem.true_model_chunk
        if point is None:
            self.objective, self.mppi = None, mppi.within(problem)
            return
        self.objective = point.objective
        self.objective.check_problem(problem)
        if "latent" in self.objective.needs("goal"):
            raise ValueError(f"true-model MPPI scores true states: its cost {point.cost!r} cannot compare latents")
        self.mppi = point.solver(mppi.within(problem))
        self.objective.check_horizon(self.mppi.horizon)  # scored steps within 1..H, checked before any episode
        if self.mppi.refine_steps:
            raise ValueError("true-model MPPI samples the simulator, which gives no gradients: refine steps "
                             "(--refine-steps) apply to latent-MPPI controllers")
        self.readouts = Readouts(field=lambda s: s.flatten(-len(problem.state_shape)), field_shape=problem.state_shape,
                                 probes=dict(problem.observables))

    def reset(self, target, n_episodes):
        super().reset(target, n_episodes)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.plan = initial_plan(n_episodes, self.mppi, dtype=self.dtype)
        self.warm = False  # the first plan starts cold from a_init
        self.integrator = None
        if self.objective is None:
            return
        fields = torch.as_tensor(np.array(target.fields), dtype=torch.float64)
        if self.point.fixed:  # a fixed goal: the target's final state
            fields = fields[-1:]
        self.goals = {"field": fields.flatten(1)}
        self.integrator = SetpointIntegrator.of(self.point, self.problem, n_episodes)
        if self.integrator is not None and self.chunk is not None:
            raise ValueError(f"{self.problem.name}'s true-model MPPI plans in chunks of episodes; integral action "
                             "needs them planned together")
        for part in self.objective.needs("goal") - {"field"}:
            setpoint = self.point.setpoint
            self.goals[part] = torch.tensor([setpoint], dtype=torch.float64) if setpoint is not None else \
                torch.as_tensor(self.problem.observable(part)(fields))
        if self.point.goal_window:
            self.goals = {part: window_means(v, self.stride) for part, v in self.goals.items()}

    def observe_state(self, state, t):
        self.state = state

    def _goal(self, t: int) -> Goal:
        """Native step t's goal: the fixed one, or the target's frames t + stride h, h = 1..H (clamped)."""
        h = torch.arange(1, self.mppi.horizon + 1)
        goal = {part: v[0] if self.point.fixed else v[(t + self.stride * h).clamp(max=v.shape[0] - 1)]
                for part, v in self.goals.items()}
        if self.integrator is not None:
            goal[self.integrator.part] = self.integrator.goal(torch.float64, "cpu")
        return Goal(fields=goal.pop("field"), values=goal)

    def act(self, measurement, t, mask=None):
        if self.objective is None:
            cost = self.plant.native_cost(self.target, t, self.stride, self.mppi.horizon)
        else:
            if self.integrator is not None:
                self.integrator.update(measurement)
            cost = self.objective.bind(self._goal(t), self.readouts, self.stride, self.problem)
        mppi = self.mppi if self.warm else self.mppi.first_plan()
        chunk = planned_together(self.problem, self.n_episodes)
        actions = []
        for lo in range(0, self.n_episodes, chunk):
            sl = slice(lo, lo + chunk)
            result = solve(self._rollout(self.plant.take(self.state, sl), t), cost, self.plan[sl], mppi, self.generator)
            self.plan[sl] = result.warm_start
            actions.append(result.action)
        self.warm = True
        return torch.cat(actions).double().numpy()

    def _rollout(self, state, t: int):
        """Candidates (B, N, H) -> the plant's frames after every native step (the native reward's
        cost), or after each held value (a cost string's), from ``state`` at native step ``t``."""
        def run(candidates: torch.Tensor) -> torch.Tensor:
            frames = self.plant.candidate_rollout(state, candidates, t, self.stride, self.dtype)
            return frames if self.objective is None else frames[:, :, self.stride - 1::self.stride]

        return run
