"""The JEPA training objective on a batch of windows, as an nn.Module (so DDP can wrap it).

A window holds K history frames and H future frames at the model's stride, with the K+H-1
actions between them. The K history frames are encoded masked; the H+1 frames from the
current one on are encoded unmasked (the targets). The predictor rolls H steps from the
masked context; gradients flow through the predictor and both encoder branches (no
stop-gradient, no EMA).
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from pdejepa.model.world_model import WorldModel
from pdejepa.train import losses
from pdejepa.train.config import TrainConfig

Gather = Callable[[torch.Tensor], torch.Tensor]


def episode_start_pads(u: torch.Tensor, k: int, pad_prob: float) -> torch.Tensor:
    """How many of K history latents to pad, per window, from uniforms u (B, 2): with probability
    ``pad_prob`` 1..K-2 (a history cut short by the episode's start), else 0."""
    if k <= 1:
        return torch.zeros(u.shape[0], dtype=torch.long, device=u.device)
    return torch.where(u[:, 0] < pad_prob, 1 + (u[:, 1] * (k - 1)).long().clamp(max=k - 2), 0)


def pad_like_episode_start(z_ctx: torch.Tensor, actions: torch.Tensor, n_pad: torch.Tensor, pad_action: float):
    """Make the first ``n_pad`` history latents copies of latent ``n_pad`` and the actions
    between them ``pad_action``: the planner's rule for histories shorter than K."""
    k = z_ctx.shape[1]
    j = torch.arange(k, device=z_ctx.device)
    src = torch.maximum(j[None], n_pad[:, None])  # (B, K)
    z = torch.gather(z_ctx, 1, src[..., None].expand_as(z_ctx))
    pad = j[None, : k - 1] < n_pad[:, None]
    a = actions.clone()
    a[:, : k - 1] = torch.where(pad, torch.full_like(a[:, : k - 1], pad_action), a[:, : k - 1])
    return z, a


class TrainingObjective(nn.Module):
    def __init__(self, model: WorldModel, cfg: TrainConfig) -> None:
        super().__init__()
        self.model = model
        self.cfg = cfg

    def forward(self, fields: torch.Tensor, actions: torch.Tensor, masks: torch.Tensor,
                n_pad: torch.Tensor, gather: Gather | None = None) -> dict[str, torch.Tensor]:
        """fields (B, K+H, g, g, 2) raw; actions (B, K+H-1); masks (B, K, g, g); n_pad (B,) in [0, K-1].

        ``gather`` concatenates a tensor over data-parallel ranks (with gradients) so the VICReg
        statistics are those of the global batch.
        """
        cfg, k = self.cfg, self.model.config.history
        b, h = fields.shape[0], fields.shape[1] - k
        ctx, tgt = fields[:, :k], fields[:, k - 1:]
        ones = torch.ones(b, h + 1, *masks.shape[2:], dtype=masks.dtype, device=masks.device)
        z_all = self.model.encode(torch.cat([ctx, tgt], 1), torch.cat([masks, ones], 1))
        z_ctx, z_tgt = z_all[:, :k], z_all[:, k:]
        z_ctx, actions = pad_like_episode_start(z_ctx, actions, n_pad, self.model.config.pad_action)
        z_pred = self.model.rollout(z_ctx, actions[:, : k - 1], actions[:, k - 1:])

        g = gather or (lambda x: x)
        zp = g(z_pred.reshape(-1, z_pred.shape[-1]).float())
        zr = g(z_tgt.reshape(-1, z_tgt.shape[-1]).float())
        dz = z_tgt[:, 1:] - z_tgt[:, :-1]
        terms = {
            "roll": losses.rollout_loss(z_pred.float(), z_tgt[:, 1:].float()),
            "var": losses.vicreg_variance(zp, cfg.gamma, cfg.vicreg_eps) + losses.vicreg_variance(zr, cfg.gamma, cfg.vicreg_eps),
            "cov": losses.vicreg_covariance(zp) + losses.vicreg_covariance(zr),
            "str": losses.straightening_loss(z_tgt.float(), cfg.cos_eps),
            "act": losses.action_decoding_loss(self.model.action_decoder(dz).float(), actions[:, k - 1:].float()),
        }
        terms["total"] = (terms["roll"] + cfg.w_var * terms["var"] + cfg.w_cov * terms["cov"]
                          + cfg.w_str * terms["str"] + cfg.w_act * terms["act"])
        return terms
