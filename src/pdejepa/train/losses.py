"""The paper's loss terms, each a plain function of tensors (tested against the formulas)."""

from __future__ import annotations

import torch


def rollout_loss(z_pred: torch.Tensor, z_target: torch.Tensor) -> torch.Tensor:
    """L_roll = (1/H) sum_h ||z_hat_{t+h} - z_target_{t+h}||^2, averaged over the batch. (B, H, D)."""
    return (z_pred - z_target).pow(2).sum(-1).mean()


def covariance(z: torch.Tensor) -> torch.Tensor:
    """C(Z) = Z~^T Z~ / (N - 1) for Z (N, D)."""
    zc = z - z.mean(dim=0, keepdim=True)
    return zc.T @ zc / (z.shape[0] - 1)


def vicreg_variance(z: torch.Tensor, gamma: float = 0.4, eps: float = 1e-4) -> torch.Tensor:
    """(1/D) sum_j max(0, gamma - sqrt(C_jj + eps)) for Z (N, D)."""
    var = z.var(dim=0, unbiased=True)
    return torch.relu(gamma - torch.sqrt(var + eps)).mean()


def vicreg_covariance(z: torch.Tensor) -> torch.Tensor:
    """(1/D) sum_{i != j} C_ij^2 for Z (N, D)."""
    c = covariance(z)
    off = c - torch.diag(torch.diagonal(c))
    return off.pow(2).sum() / z.shape[1]


def action_decoding_loss(a_pred: torch.Tensor, a_true: torch.Tensor) -> torch.Tensor:
    """L_da = (1/H) sum_h (d(z_{t+h} - z_{t+h-1}) - a_{t+h-1})^2, averaged over the batch."""
    return (a_pred - a_true).pow(2).mean()


def cos_eps(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """a.b / (max(|a|, eps) max(|b|, eps)) along the last axis."""
    return (a * b).sum(-1) / (a.norm(dim=-1).clamp(min=eps) * b.norm(dim=-1).clamp(min=eps))


def straightening_loss(z_seq: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(1/(B(M-2))) sum_b sum_t [1 - cos_eps(dz_t, dz_{t+1})] for z_seq (B, M, D)."""
    dz = z_seq[:, 1:] - z_seq[:, :-1]
    return (1 - cos_eps(dz[:, :-1], dz[:, 1:], eps)).mean()


def effective_rank(z: torch.Tensor) -> float:
    """exp(entropy of the normalised singular values of the centred latents) (Roy & Vetterli
    2007): 1 for a collapsed set, D for isotropic latents."""
    zc = (z - z.mean(0, keepdim=True)).double()
    s = torch.linalg.svdvals(zc)
    p = s / s.sum().clamp(min=1e-30)
    p = p[p > 0]
    return float(torch.exp(-(p * p.log()).sum()))
