"""Predictor-rollout latents paired with true observables: the data a probe is fitted on.

From every start of a dataset trajectory, the encoded history (padded as the planner pads
it) is rolled forward by the frozen predictor with the trajectory's own actions, and each
predicted latent z_hat_{t+h} is paired with the true observable of the field at t+h. The
planner scores exactly such latents, so this is where the probe must be accurate.
"""

from __future__ import annotations

import torch

from pdejepa.plan.observables import Observable


def strided_actions(actions: torch.Tensor, stride: int) -> torch.Tensor:
    """The action of each latent step: the first native action of its ``stride``-step window."""
    return actions[..., ::stride]


@torch.inference_mode()
def rollout_latents(model, fields: torch.Tensor, actions: torch.Tensor, observable: Observable,
                    horizon: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """(latents (n, H, D), observable values (n, H)) from trajectories fields (B, T+1, ny, nx, 2)
    and native actions (B, T): row i holds the H predictions of one start and their truths.

    Latent step j is native frame j * stride. Every start j with j + horizon latent steps
    inside the episode contributes one row per trajectory.
    """
    stride = model.config.stride
    frames = fields[:, ::stride].float()  # (B, J, ny, nx, 2)
    z = model.encode(frames)  # (B, J, D)
    acts = strided_actions(actions, stride).float()  # (B, >= J - 1)
    values = torch.as_tensor(observable(frames.double())).float()  # (B, J)
    zs, qs = [], []
    for j in range(frames.shape[1] - horizon):
        z_hist, a_hist = model.pad_history(z[:, : j + 1], acts[:, :j])
        pred = model.rollout(z_hist, a_hist, acts[:, j: j + horizon])  # (B, H, D)
        zs.append(pred)
        qs.append(values[:, j + 1: j + 1 + horizon])
    return torch.cat(zs), torch.cat(qs)


def dataset_rollout_latents(model, dataset, indices, observable: Observable, horizon: int = 5,
                            batch: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`rollout_latents` over ``dataset`` trajectories ``indices`` (a TrajectoryDataset:
    ``.fields(indices)`` and ``.actions``), in batches of ``batch`` trajectories."""
    zs, qs = [], []
    indices = list(indices)
    for i in range(0, len(indices), batch):
        idx = indices[i: i + batch]
        fields = torch.as_tensor(dataset.fields(idx))
        actions = torch.as_tensor(dataset.actions[idx])
        z, q = rollout_latents(model, fields, actions, observable, horizon)
        zs.append(z)
        qs.append(q)
    return torch.cat(zs), torch.cat(qs)
