"""E_theta: a small ViT that maps a (possibly masked) state to one latent vector.

A state is a square grid of ``grid`` points along each of ``dims`` axes (2 for the cavity's
21 x 21 field, 1 for the transport PDE's 100 nodes), cut into patches of ``patch`` points per axis.

How the mask enters (our choice; the paper leaves it open): both ways at once.
 * Every point carries one more channel, the mask itself, and hidden points are zeroed, so a
   partially hidden patch tells the encoder which of its values are real.
 * A patch whose points are all hidden carries no information, so its embedding is
   replaced by a learned mask token (as in MAE / I-JEPA), rather than the embedding of zeros.
A field with no mask and a field with a mask of all ones therefore encode identically, and
the values under hidden pixels never reach the network.
"""

from __future__ import annotations

import torch
from torch import nn

from pdejepa.model.config import ModelConfig


class Block(nn.Module):
    """Pre-norm transformer block."""

    def __init__(self, width: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm2 = nn.LayerNorm(width)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.mlp(self.norm2(x))


class ViTEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        p = cfg.patch
        self.patch_embed = nn.Linear((cfg.channels + 1) * p ** cfg.dims, cfg.width)
        self.mask_token = nn.Parameter(torch.zeros(cfg.width))
        self.pos = nn.Parameter(torch.randn(cfg.n_tokens, cfg.width) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.width, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(cfg.width) if cfg.final_norm else nn.Identity()
        self.head = nn.Linear(cfg.width * (cfg.n_tokens if cfg.pool == "concat" else 1), cfg.latent_dim)
        nn.init.normal_(self.mask_token, std=0.02)

    def patches(self, fields: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, g[, g], C) fields and (N, g[, g]) mask -> (N, T, (C+1)*p^dims) patch vectors and
        (N, T) flags of fully hidden patches."""
        cfg = self.cfg
        n, g, p = fields.shape[0], cfg.grid, cfg.patch
        observed = torch.where(mask[..., None] > 0, fields, 0.0)  # (a NaN where nothing was measured stays out)
        x = torch.cat([observed, mask[..., None]], dim=-1)  # (N, g[, g], C+1)
        if cfg.dims == 1:
            hidden = mask.reshape(n, g // p, p).sum(dim=2) == 0
            return x.reshape(n, g // p, p * (cfg.channels + 1)), hidden
        x = x.reshape(n, g // p, p, g // p, p, cfg.channels + 1).permute(0, 1, 3, 2, 4, 5)
        x = x.reshape(n, cfg.n_tokens, p * p * (cfg.channels + 1))
        hidden = mask.reshape(n, g // p, p, g // p, p).sum(dim=(2, 4)).reshape(n, cfg.n_tokens) == 0
        return x, hidden

    def forward(self, fields: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """fields (..., g[, g], C) already scaled; mask (..., g[, g]), 1 = observed -> (..., latent_dim)."""
        d = self.cfg.dims
        lead = fields.shape[:-(d + 1)]
        f = fields.reshape(-1, *fields.shape[-(d + 1):])
        m = torch.ones(f.shape[:-1], dtype=f.dtype, device=f.device) if mask is None else \
            mask.reshape(-1, *mask.shape[-d:]).to(f.dtype)
        x, hidden = self.patches(f, m)
        tok = self.patch_embed(x)
        tok = torch.where(hidden[..., None], self.mask_token.to(tok.dtype), tok) + self.pos
        for blk in self.blocks:
            tok = blk(tok)
        tok = self.norm(tok)
        z = self.head(tok.flatten(1) if self.cfg.pool == "concat" else tok.mean(dim=1))
        return z.reshape(*lead, -1)
