"""Linear observable probes q_hat(z) = w^T z + b, fitted in closed form by ridge regression.

The probe is the readout of an observable cost. It is fitted on frozen predictor-rollout
latents (see :mod:`pdejepa.plan.probe_data`), so it is calibrated on the latents the planner
actually scores, and it belongs to one checkpoint: its JSON names that checkpoint's id and
loading it against another one fails.

Two kinds: the paper's *shared* probe, one (w, b) for every rollout step, and the *per-step*
probe, one linear (w_h, b_h) for each rollout step h = 1..H. Rollout latents drift with h, and
one shared map reads them with an h-dependent bias (about +2.5 % at h = 1 and -1.6 % at h = 3
near k* for the cpu checkpoint); the per-step probe removes it (docs/planning.md).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import save_file

from pdejepa import files
from pdejepa.checkpoint import load_tensors

RIDGE_GRID = (0.0, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)


@dataclass(frozen=True)
class ProbeInfo:
    """What the JSON beside the weights records."""

    observable: str
    checkpoint_id: str
    ridge: float | list[float]  # the chosen lambda of mean (y - w^T z - b)^2 + lambda ||w||^2 (per step)
    r2_validation: float  # on the data that chose lambda
    r2_test: float | None = None  # on held-out trajectories, if measured
    per_step: bool = False  # one (w_h, b_h) per rollout step: weight (H, D), bias (H,)


def r2_score(pred: torch.Tensor, y: torch.Tensor) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot."""
    y = y.double()
    ss_res = (y - pred.double()).square().sum()
    ss_tot = (y - y.mean()).square().sum()
    return float(1.0 - ss_res / ss_tot)


def ridge_path(z: torch.Tensor, y: torch.Tensor, ridges) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(w, b) for each lambda, minimising mean (y - z w - b)^2 + lambda ||w||^2 (b unpenalised).

    One eigendecomposition of the centred Gram matrix serves the whole grid; lambda = 0 is
    the minimum-norm least-squares solution (eigenvalues below round-off are dropped).
    """
    z, y = z.double(), y.double()
    z_mean, y_mean = z.mean(dim=0), y.mean()
    zc, yc = z - z_mean, y - y_mean
    n = z.shape[0]
    evals, evecs = torch.linalg.eigh(zc.T @ zc / n)
    proj = evecs.T @ (zc.T @ yc / n)
    tol = evals.max().clamp_min(0) * z.shape[1] * torch.finfo(torch.float64).eps
    out = []
    for lam in ridges:
        denom = evals + lam
        inv = torch.where(denom > tol, 1.0 / denom.clamp_min(tol), torch.zeros_like(denom))
        w = evecs @ (inv * proj)
        out.append((w, y_mean - z_mean @ w))
    return out


def _fit_one(z_train, y_train, z_val, y_val, ridges):
    """(r2 on validation, lambda, w, b) of the best ridge weight on (z_val, y_val)."""
    scores = [(r2_score(z_val.double() @ w + b, y_val), lam, w, b)
              for lam, (w, b) in zip(ridges, ridge_path(z_train, y_train, ridges))]
    return max(scores, key=lambda s: s[0])


class LinearProbe(torch.nn.Module):
    """q_hat(z) = w^T z + b over the last axis of z; a readout for observable costs.

    A per-step probe (weight (H, D)) reads predictions (..., H, D), step h with (w_h, b_h).
    """

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, info: ProbeInfo) -> None:
        super().__init__()
        shape = (-1, weight.shape[-1]) if info.per_step else (-1,)
        self.register_buffer("weight", weight.detach().float().reshape(shape))
        self.register_buffer("bias", bias.detach().float().reshape(-1 if info.per_step else ()))
        if info.per_step and self.bias.shape != self.weight.shape[:1]:
            raise ValueError(f"a per-step probe needs one bias per step: weight {tuple(self.weight.shape)}, "
                             f"bias {tuple(self.bias.shape)}")
        self.info = info

    @property
    def steps(self) -> int | None:
        """The rollout steps H a per-step probe reads (None: any number)."""
        return self.weight.shape[0] if self.info.per_step else None

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        if not self.info.per_step:
            return z @ self.weight.to(z.dtype) + self.bias.to(z.dtype)
        if z.ndim < 2 or z.shape[-2] != self.steps:
            raise ValueError(f"this per-step probe reads (..., {self.steps}, D) rollout predictions, "
                             f"got {tuple(z.shape)}")
        return (z * self.weight.to(z.dtype)).sum(dim=-1) + self.bias.to(z.dtype)

    @classmethod
    def fit(cls, z_train: torch.Tensor, y_train: torch.Tensor, z_val: torch.Tensor, y_val: torch.Tensor,
            observable: str, checkpoint_id: str, ridges=RIDGE_GRID, per_step: bool = False) -> "LinearProbe":
        """Fit on (z_train, y_train) for every ridge weight; keep the best R^2 on (z_val, y_val).

        z (n, H, D) and y (n, H) rollout latents and truths ((n, D) and (n,) for a shared probe
        too). A shared probe pools all steps; a per-step one fits and chooses lambda per step.
        """
        if z_train.ndim not in (2, 3) or y_train.shape != z_train.shape[:-1]:
            raise ValueError(f"expected z (n, [H,] D) and y (n, [H]), got {tuple(z_train.shape)} and "
                             f"{tuple(y_train.shape)}")
        if not per_step:
            d = z_train.shape[-1]
            r2, lam, w, b = _fit_one(z_train.reshape(-1, d), y_train.reshape(-1), z_val.reshape(-1, d),
                                     y_val.reshape(-1), ridges)
            return cls(w, b, ProbeInfo(observable, checkpoint_id, float(lam), r2))
        if z_train.ndim != 3:
            raise ValueError(f"a per-step probe needs z (n, H, D), got {tuple(z_train.shape)}")
        fits = [_fit_one(z_train[:, h], y_train[:, h], z_val[:, h], y_val[:, h], ridges)
                for h in range(z_train.shape[1])]
        w, b = torch.stack([f[2] for f in fits]), torch.stack([f[3] for f in fits])
        r2 = r2_score((z_val.double() * w).sum(dim=-1) + b, y_val)
        return cls(w, b, ProbeInfo(observable, checkpoint_id, [float(f[1]) for f in fits], r2, per_step=True))

    def with_test_score(self, z_test: torch.Tensor, y_test: torch.Tensor) -> "LinearProbe":
        info = ProbeInfo(**{**asdict(self.info), "r2_test": r2_score(self(z_test.float()), y_test)})
        return LinearProbe(self.weight, self.bias, info)

    def save(self, directory: str | Path) -> Path:
        """Write ``probe-<observable>.safetensors``, then ``.json`` naming its SHA-256, each
        atomically: a crash between the two leaves a pair that :meth:`load` refuses, never a
        mismatched probe that it reads."""
        stem = probe_path(directory, self.info.observable)
        weights = stem.with_suffix(".safetensors")
        with files.atomic_write(weights) as tmp:
            save_file({"weight": self.weight.contiguous(), "bias": self.bias.reshape(-1).contiguous()}, str(tmp))
        files.write_json(stem.with_suffix(".json"), {**asdict(self.info), "weights_sha256": files.sha256_file(weights)})
        return stem

    @classmethod
    def load(cls, directory: str | Path, observable: str, checkpoint_id: str, latent_dim: int) -> "LinearProbe":
        """Load the probe of ``observable`` from ``directory``, refusing a probe fitted on
        another checkpoint than ``checkpoint_id``, weights that are not the ones its JSON names,
        and weights that do not read ``latent_dim``-dimensional latents."""
        stem = probe_path(directory, observable)
        meta, weights = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
        if not meta.is_file() or not weights.is_file():
            raise FileNotFoundError(f"no {observable!r} probe at {stem}.{{json,safetensors}}; "
                                    f"fit one with `pdejepa probe fit --checkpoint {directory}`")
        try:
            record = json.loads(meta.read_text())
            digest = record.pop("weights_sha256")
            info = ProbeInfo(**record)
        except (json.JSONDecodeError, UnicodeDecodeError, TypeError, KeyError, AttributeError) as e:
            raise ValueError(f"{meta} is not a pdejepa probe description ({type(e).__name__}: {e}); "
                             "refit the probe") from None
        if info.checkpoint_id != checkpoint_id:
            raise ValueError(f"probe {stem} was fitted on checkpoint {info.checkpoint_id!r}, not on "
                             f"{checkpoint_id!r}; refit it for this checkpoint")
        if files.sha256_file(weights) != digest:
            raise ValueError(f"{weights} is not the file {meta.name} describes (corrupt, or an interrupted save); "
                             "refit the probe")
        tensors = load_tensors(weights)
        w, b = tensors.get("weight"), tensors.get("bias")
        shape = (-1, latent_dim) if info.per_step else (latent_dim,)
        if w is None or b is None or w.shape[-1:] != (latent_dim,) or w.ndim != len(shape) or \
                b.numel() != (w.shape[0] if info.per_step else 1):
            raise ValueError(f"{weights} holds no {'per-step ' if info.per_step else ''}probe of "
                             f"{latent_dim}-dimensional latents (weight {None if w is None else tuple(w.shape)})")
        return cls(w, b, info)


def probe_path(directory: str | Path, observable: str) -> Path:
    return Path(directory) / f"probe-{observable}"
