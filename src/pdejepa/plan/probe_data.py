"""Predictor-rollout latents paired with true observables: the data a probe is fitted on.

From every start of a dataset trajectory, the encoded history (padded as the planner pads
it) is rolled forward by the frozen predictor with the trajectory's own actions, and each
predicted latent z_hat_{t+h} is paired with the true observable of the field at t+h. The
planner scores exactly such latents, so this is where the probe must be accurate. With a
:class:`~pdejepa.corruption.CorruptionMix` the encoded frames are corrupted measurements
(what a controller would have measured), while the truths stay those of the clean fields.
"""

from __future__ import annotations

import numpy as np
import torch

from pdejepa.corruption import CorruptionMix
from pdejepa.data.actions import latent_step_actions
from pdejepa.problem import Observable, Problem


def measured_frames(fields: torch.Tensor, stride: int, corruption: CorruptionMix,
                    rngs) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(frames (B, J, *grid, C) float32, mask (B, J, *grid) or None): what a controller
    measures of trajectories ``fields`` (B, T+1, *grid, C) at native frames 0, stride, ...,
    trajectory b under a corruption drawn from ``corruption`` with ``rngs[b]``
    (:meth:`CorruptionMix.measure`: noise scaled by the last native frames' RMS, a mask fixed
    for the trajectory). The mask is None when no trajectory hides a pixel, else all ones for
    the trajectories that hide none (which the encoder treats as no mask)."""
    native = fields.detach().cpu().double().numpy()
    times = range(0, native.shape[1], stride)
    frames, masks = [], []
    for f, rng in zip(native, rngs, strict=True):
        m, mask = corruption.measure(f, times, rng)
        frames.append(m)
        masks.append(mask)
    out = torch.as_tensor(np.stack(frames), dtype=torch.float32, device=fields.device)
    if all(m is None for m in masks):
        return out, None
    ones = np.ones(native.shape[2:-1])  # the grid: (ny, nx) for the cavity, (n,) for a 1D problem
    mask = np.stack([ones if m is None else m for m in masks])  # (B, *grid), fixed per trajectory
    mask = torch.as_tensor(mask, dtype=torch.float32, device=fields.device)
    return out, mask[:, None].expand(-1, out.shape[1], *mask.shape[1:])


@torch.inference_mode()
def rollout_latents(model, fields: torch.Tensor, actions: torch.Tensor, observable: Observable,
                    horizon: int = 5, corruption: CorruptionMix | None = None, seed: int = 0,
                    keys=None) -> tuple[torch.Tensor, torch.Tensor]:
    """(latents (n, H, D), observable values (n, H, ...)) from trajectories fields (B, T+1, ny,
    nx, 2) and native actions (B, T): row i holds the H predictions of one start and their truths.

    Latent step j is native frame j * stride; its action is the mean of the native actions
    of its stride window (:func:`~pdejepa.data.actions.latent_step_actions`, the training
    windows' rule; the held action when actions are held for ``stride`` steps). Every start j
    with j + horizon latent steps inside the episode contributes one row per trajectory, rows
    start-major. ``observable`` maps frames (B, J, ny, nx, 2) float64 to values (B, J, ...)
    of any trailing shape (the identity gives the whole fields: values (n, H, ny, nx, 2)).

    ``corruption``: encode, instead of the clean frames, what a controller would have measured
    at those frames (:func:`measured_frames`), trajectory b drawing from
    ``np.random.default_rng([seed, keys[b]])`` (``keys`` default 0..B-1), the mask passed to
    ``model.encode``; the values stay those of the clean fields. None: the clean frames.
    """
    stride = model.config.stride
    frames = fields[:, ::stride].float()  # (B, J, ny, nx, 2)
    if corruption is None:
        z = model.encode(frames)  # (B, J, D)
    else:
        keys = range(fields.shape[0]) if keys is None else keys
        rngs = [np.random.default_rng([seed, int(k)]) for k in keys]
        z = model.encode(*measured_frames(fields, stride, corruption, rngs))
    acts = latent_step_actions(actions, stride).float()  # (B, J - 1) for T = fields - 1 actions
    if acts.shape[-1] < frames.shape[1] - 1:
        raise ValueError(f"{frames.shape[1]} latent frames need {frames.shape[1] - 1} complete "
                         f"{stride}-step action windows, got {acts.shape[-1]} ({actions.shape[-1]} actions)")
    values = torch.as_tensor(observable(frames.double())).float()  # (B, J, ...)
    zs, qs = [], []
    for j in range(frames.shape[1] - horizon):
        z_hist, a_hist = model.pad_history(z[:, : j + 1], acts[:, :j])
        pred = model.rollout(z_hist, a_hist, acts[:, j: j + horizon])  # (B, H, D)
        zs.append(pred)
        qs.append(values[:, j + 1: j + 1 + horizon])
    return torch.cat(zs), torch.cat(qs)


def dataset_rollout_latents(model, dataset, indices, observable: Observable, horizon: int = 5,
                            batch: int = 32, corruption: CorruptionMix | None = None,
                            seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`rollout_latents` over ``dataset`` trajectories ``indices`` (a TrajectoryDataset:
    ``.fields(indices)`` and ``.actions``), in batches of ``batch`` trajectories. With
    ``corruption``, trajectory i draws from ``np.random.default_rng([seed, i])`` (i its
    dataset index), so the draws do not depend on ``batch`` or on the other indices."""
    zs, qs = [], []
    indices = list(indices)
    for i in range(0, len(indices), batch):
        idx = indices[i: i + batch]
        fields = torch.as_tensor(dataset.fields(idx))
        actions = torch.as_tensor(dataset.actions[idx])
        z, q = rollout_latents(model, fields, actions, observable, horizon, corruption, seed, keys=idx)
        zs.append(z)
        qs.append(q)
    return torch.cat(zs), torch.cat(qs)


def identity(fields):
    """The field readout's target: the fields themselves."""
    return fields


def readout_targets(name: str, problem: Problem):
    """What a readout of ``name`` is fitted to predict from the true fields: ``problem``'s
    observable, or (``field``) the fields themselves."""
    return identity if name == "field" else problem.observable(name)


READOUT_TRAJECTORIES = 600  # probe fit's default cap on the train trajectories a readout reads


def readout_split(data, max_trajectories: int = READOUT_TRAJECTORIES) -> tuple[list[int], list[int], list[int]]:
    """The trajectories a readout is fitted on, chooses its ridge on and is scored on (``probe
    fit``'s rule): the first 80 % of the first ``max_trajectories`` train trajectories, the rest
    of them, and every validation trajectory."""
    train = sorted(int(i) for i in data.indices("train"))[:max_trajectories]
    test = sorted(int(i) for i in data.indices("val"))
    n_fit = max(1, int(round(0.8 * len(train))))
    if n_fit >= len(train) or not test:
        raise ValueError("the probe needs at least 2 train and 1 val trajectories")
    return train[:n_fit], train[n_fit:], test
