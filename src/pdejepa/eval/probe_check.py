"""How well a probe reads the latents a planner would score on a task's own trajectories.

The probe's R^2 is measured on held-out corpus trajectories; a planner, though, scores
rollouts along the evaluation target, which the corpus excludes by construction. Here the
target's schedule (held ``stride`` native steps, as a planner acts) is replayed from the
benchmark's seeded initial states on the problem's exact plant, and every start's predictor rollout
is read by the probe against the observable of the true fields. A bias here is what a
planner steering on the probe inherits.
"""

from __future__ import annotations

import numpy as np
import torch

from pdejepa.eval.controllers import RecordedController
from pdejepa.eval.runner import run_episodes
from pdejepa.problem import Observable, Problem, get_problem
from pdejepa.controller import hold
from pdejepa.target import Target
from pdejepa.plan.probe import r2_score
from pdejepa.plan.probe_data import rollout_latents


def replay_fields(target: Target, seeds, stride: int, problem: str | Problem) -> tuple[torch.Tensor, torch.Tensor]:
    """(frames (B, T+1, *state_shape), native actions (B, T)) of the target's schedule held
    ``stride`` native steps, as a planner acts, from each seed's seeded initial state on the
    problem's plant."""
    problem = get_problem(problem)
    n_steps = target.actions.shape[0]
    actions = hold(torch.tensor(target.actions[::stride]), stride, n_steps).expand(len(seeds), n_steps).double()
    episodes = run_episodes(RecordedController(actions.numpy(), problem), target, list(seeds))
    return torch.from_numpy(episodes.fields), actions


def replay_probe_errors(model, probe, target: Target, seeds, observable: Observable,
                        horizon: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """(errors q_hat - q, truths q), both (J, B, H): start j (native frame j * stride), episode
    b, rollout step h, for the held target schedule replayed from each seed's initial state."""
    fields, actions = replay_fields(target, seeds, model.config.stride, model.config.problem)
    z, q = rollout_latents(model, fields, actions, observable, horizon)  # rows start-major
    errors = probe(z) - q
    return errors.reshape(-1, len(seeds), horizon), q.reshape(-1, len(seeds), horizon)


def summarise_errors(errors: torch.Tensor, truths: torch.Tensor, stride: int, windows: int = 4) -> dict:
    """Bias and RMS error by rollout step, overall and over ``windows`` equal spans of starts."""
    def by_step(e: torch.Tensor) -> dict:
        return {"bias_by_step": e.mean(dim=(0, 1)).tolist(), "rmse_by_step": e.square().mean(dim=(0, 1)).sqrt().tolist()}

    spans = np.array_split(np.arange(errors.shape[0]), windows)
    return {"r2": r2_score(errors + truths, truths), **by_step(errors),
            "windows": [{"native_frames": [int(s[0]) * stride, int(s[-1]) * stride], **by_step(errors[s])}
                        for s in spans if len(s)]}
