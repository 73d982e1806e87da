"""g_phi (the residual latent predictor) and d_psi (the action decoder)."""

from __future__ import annotations

import torch
from torch import nn

from pdejepa.model.config import ModelConfig


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


class ResidualPredictor(nn.Module):
    """Delta z_t = g(z_{t-K+1..t}, a_{t-K+1..t}); the caller adds it to z_t."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        k, d = cfg.history, cfg.latent_dim
        self.net = mlp([k * d + k, *cfg.predictor_hidden, d])

    def forward(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        """z_hist (B, K, D), a_hist (B, K) already normalised -> (B, D)."""
        return self.net(torch.cat([z_hist.flatten(1), a_hist], dim=-1))


class ActionDecoder(nn.Module):
    """a_{t-1} from the displacement z_t - z_{t-1} (Delta-JEPA): keeps the latent action-sensitive."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.net = mlp([cfg.latent_dim, cfg.decoder_hidden, 1])

    def forward(self, dz: torch.Tensor) -> torch.Tensor:
        return self.net(dz).squeeze(-1)
