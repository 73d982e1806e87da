"""The optimal open-loop schedule, for every problem: Adam on the held actions through the plant's
differentiable rollout from each episode's true initial state, projected onto the action box after
every step, with a cosine-decayed learning rate. The plant is deterministic, so open loop is closed
loop: the bound no controller with the same action hold can beat (up to the optimiser), and the
reference every result's regret is measured to. The problem supplies the plant's differentiable
return and its settings (``Problem.optimal``): the step size, a constant start or the plant's own
(a problem whose reward jumps starts inside the region that earns it), and whether the best
schedule seen is kept."""

from __future__ import annotations

import math

import numpy as np
import torch

from pdejepa.controller import PrivilegedController
from pdejepa.problem import OptimalSpec, Problem


def optimise_schedule(plant, state, target, spec: OptimalSpec, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """(held actions (B, n_control), return (B,)) of the best schedule found from each true
    initial ``state`` (the plant's), float64."""
    problem = plant.problem
    n_control = math.ceil(target.actions.shape[0] / problem.hold)
    returns = plant.schedule_returns(state, target)  # held actions (B, n_control) -> returns (B,), differentiable
    if spec.init is None:
        start, start_returns = plant.start_schedule(state, target)
        a = torch.tensor(start, dtype=torch.float64, requires_grad=True)
    else:
        batch = plant.frames(state).shape[0]
        a = torch.full((batch, n_control), spec.init, dtype=torch.float64, requires_grad=True)
    if spec.keep_best:
        best, best_returns = a.detach().numpy().copy(), (start_returns.copy() if spec.init is None
                                                         else returns(a).detach().numpy())

        def keep_better(r: torch.Tensor) -> None:
            got = r.detach().numpy()
            better = got > best_returns
            best[better], best_returns[better] = a.detach().numpy()[better], got[better]
    opt = torch.optim.Adam([a], lr=spec.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, iterations)
    for _ in range(iterations):
        opt.zero_grad()
        r = returns(a)
        if spec.keep_best:
            keep_better(r)
        (-r.sum()).backward()
        opt.step()
        sched.step()
        with torch.no_grad():
            a.clamp_(problem.action_low, problem.action_high)
    with torch.no_grad():
        r = returns(a)
    if spec.keep_best:
        keep_better(r)
        return best, best_returns
    return a.detach().numpy().copy(), r.numpy()


class OptimalSchedule(PrivilegedController):
    """Plays the schedule optimised from each episode's true initial state (found at its first
    step, inside ``act``, so that the evaluation's planning time counts the optimisation)."""

    name = "optimal"

    def __init__(self, problem: Problem, iterations: int | None = None) -> None:
        if problem.optimal is None:
            raise ValueError(f"{problem.name} has no optimal schedule (its plant gives no differentiable return)")
        iterations = problem.optimal.iterations if iterations is None else iterations
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"the optimiser needs iterations >= 1, got {iterations!r}")
        self.problem, self.spec, self.iterations = problem, problem.optimal, iterations
        self.stride = problem.hold
        self.plant = problem.make_plant()

    @property
    def config(self) -> dict:
        """The optimiser's settings (results.json records them)."""
        return {"iterations": self.iterations, "lr": self.spec.lr, "init": self.spec.init,
                "keep_best": self.spec.keep_best, "stride": self.stride}

    def observe_state(self, state, t: int) -> None:
        if t == 0:
            self.state = state

    def act(self, measurement, t, mask=None):
        if t == 0:
            self.schedule, self.expected = optimise_schedule(self.plant, self.state, self.target, self.spec,
                                                             self.iterations)
        return self.schedule[:, t // self.stride]
