"""True-model MPPI for the transport PDE: the JEPA controller's solver and cost string, with the
exact plant in place of the world model.

The candidates are rolled out by the plant's exact affine step from the true state, and the
cost's observable terms read the true observables of the simulated states (its ``field`` term
their values), so the only difference from the learned controller is the model. A baseline
with full model knowledge: it sees the true state (a :class:`PrivilegedController`).
"""

from __future__ import annotations

import numpy as np
import torch

from pdejepa.problems.transport1d import solver as tp
from pdejepa.problems.controller import PrivilegedController
from pdejepa.plan.costs import Goal, OperatingPoint, Readouts, SetpointIntegrator
from pdejepa.plan.mppi import MPPIConfig, initial_plan, solve
from pdejepa.problems.transport1d import TRANSPORT1D


class ExactMPPI(PrivilegedController):
    """``stride`` > 1 plans as a stride-S world model does: each planned value held S control steps,
    replanned every S steps, the cost reading the state after each held value (the JEPA
    controller's ceiling with a perfect model; docs/transport_control.md)."""

    name = "true-mppi"
    problem = TRANSPORT1D

    def __init__(self, point: OperatingPoint, mppi: MPPIConfig = MPPIConfig(), seed: int = 0,
                 config: tp.TransportConfig = tp.DEFAULT_CONFIG, stride: int = TRANSPORT1D.hold) -> None:
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        self.stride = stride
        self.objective = point.objective
        self.objective.check_problem(self.problem)
        if "latent" in self.objective.needs("goal"):
            raise ValueError(f"true-model MPPI scores true states: its cost {point.cost!r} cannot compare latents")
        self.point, self.mppi, self.seed = point, point.solver(mppi.within(self.problem)), seed
        self.sim, self.config = tp.solver(config), config
        # exact readouts: the "latents" this planner scores are the simulated states themselves
        self.readouts = Readouts(field=lambda s: s.flatten(-2), field_shape=self.problem.state_shape,
                                 probes={n: f for n, f in self.problem.observables.items()})

    def reset(self, target, n_episodes):
        super().reset(target, n_episodes)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.plan = initial_plan(n_episodes, self.mppi, dtype=torch.float64)
        self.warm = False  # the first plan starts cold from a_init
        fields = torch.as_tensor(np.array(target.fields), dtype=torch.float64)
        if self.point.fixed:  # a fixed goal: the target's final state
            fields = fields[-1:]
        self.goals = {"field": fields.flatten(1)}
        self.integrator = SetpointIntegrator.of(self.point, self.problem, n_episodes)
        for part in self.objective.needs("goal") - {"field"}:
            setpoint = self.point.setpoint
            self.goals[part] = torch.tensor([setpoint], dtype=torch.float64) if setpoint is not None else \
                torch.as_tensor(self.problem.observable(part)(fields))

    def _goal(self, t: int) -> Goal:
        """Control step t's goal: the fixed one, or the target's frames t + stride h, h = 1..H (clamped)."""
        h = torch.arange(1, self.mppi.horizon + 1)
        goal = {part: v[0] if self.point.fixed else v[(t + self.stride * h).clamp(max=v.shape[0] - 1)]
                for part, v in self.goals.items()}
        if self.integrator is not None:
            goal[self.integrator.part] = self.integrator.goal(torch.float64, "cpu")
        return Goal(fields=goal.pop("field"), values=goal)

    def observe_state(self, state, t):
        self.state, self.t = torch.as_tensor(np.asarray(state, dtype=np.float64)), t

    def _rollout(self, candidates: torch.Tensor) -> torch.Tensor:
        """Candidates (B, N, H) -> the exact states after each planner step (each value held
        ``stride`` control steps), (B, N, H, nx, 1)."""
        u = self.state[:, None].expand(*candidates.shape[:2], -1)
        out = []
        for h in range(candidates.shape[2]):
            for k in range(self.stride):
                u = self.sim.step(u, candidates[..., h], min(self.t + h * self.stride + k, self.config.n_steps - 1))
            out.append(u)
        return torch.stack(out, dim=2)[..., None]

    def act(self, measurement, t, mask=None):
        if self.integrator is not None:
            self.integrator.update(measurement)
        cost = self.objective.bind(self._goal(t), self.readouts, self.stride, self.problem)
        result = solve(self._rollout, cost, self.plan, self.mppi if self.warm else self.mppi.first_plan(),
                       self.generator)
        self.plan, self.warm = result.warm_start, True
        return result.action.numpy()
