"""Linear observable probes q_hat(z) = w^T z + b, fitted in closed form by ridge regression.

The probe is the readout of an observable cost. It is fitted on frozen predictor-rollout
latents (see :mod:`pdejepa.plan.probe_data`), so it is calibrated on the latents the planner
actually scores, and it belongs to one checkpoint: its JSON names that checkpoint's id and
loading it against another one fails.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

RIDGE_GRID = (0.0, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)


@dataclass(frozen=True)
class ProbeInfo:
    """What the JSON beside the weights records."""

    observable: str
    checkpoint_id: str
    ridge: float  # the chosen lambda of  mean (y - w^T z - b)^2 + lambda ||w||^2
    r2_validation: float  # on the data that chose lambda
    r2_test: float | None = None  # on held-out trajectories, if measured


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


class LinearProbe(torch.nn.Module):
    """q_hat(z) = w^T z + b over the last axis of z; a readout for observable costs."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, info: ProbeInfo) -> None:
        super().__init__()
        self.register_buffer("weight", weight.detach().float().reshape(-1))
        self.register_buffer("bias", bias.detach().float().reshape(()))
        self.info = info

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return z @ self.weight.to(z.dtype) + self.bias.to(z.dtype)

    @classmethod
    def fit(cls, z_train: torch.Tensor, y_train: torch.Tensor, z_val: torch.Tensor, y_val: torch.Tensor,
            observable: str, checkpoint_id: str, ridges=RIDGE_GRID) -> "LinearProbe":
        """Fit on (z_train, y_train) for every ridge weight; keep the best R^2 on (z_val, y_val)."""
        if z_train.ndim != 2 or y_train.shape != z_train.shape[:1]:
            raise ValueError(f"expected z (n, D) and y (n,), got {tuple(z_train.shape)} and {tuple(y_train.shape)}")
        scores = [(r2_score(z_val.double() @ w + b, y_val), lam, w, b)
                  for lam, (w, b) in zip(ridges, ridge_path(z_train, y_train, ridges))]
        r2, lam, w, b = max(scores, key=lambda s: s[0])
        return cls(w, b, ProbeInfo(observable, checkpoint_id, float(lam), r2))

    def with_test_score(self, z_test: torch.Tensor, y_test: torch.Tensor) -> "LinearProbe":
        info = ProbeInfo(**{**asdict(self.info), "r2_test": r2_score(self(z_test.float()), y_test)})
        return LinearProbe(self.weight, self.bias, info)

    def save(self, directory: str | Path) -> Path:
        """Write ``probe-<observable>.safetensors`` and ``.json`` into ``directory``."""
        stem = probe_path(directory, self.info.observable)
        save_file({"weight": self.weight.contiguous(), "bias": self.bias.reshape(1).contiguous()},
                  str(stem.with_suffix(".safetensors")))
        stem.with_suffix(".json").write_text(json.dumps(asdict(self.info), indent=2))
        return stem

    @classmethod
    def load(cls, directory: str | Path, observable: str, checkpoint_id: str) -> "LinearProbe":
        """Load the probe of ``observable`` from ``directory``, refusing a probe fitted on
        another checkpoint than ``checkpoint_id``."""
        stem = probe_path(directory, observable)
        meta, weights = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
        if not meta.is_file() or not weights.is_file():
            raise FileNotFoundError(f"no {observable!r} probe at {stem}.{{json,safetensors}}; "
                                    f"fit one with `pdejepa probe fit --checkpoint {directory}`")
        info = ProbeInfo(**json.loads(meta.read_text()))
        if info.checkpoint_id != checkpoint_id:
            raise ValueError(f"probe {stem} was fitted on checkpoint {info.checkpoint_id!r}, not on "
                             f"{checkpoint_id!r}; refit it for this checkpoint")
        tensors = load_file(str(weights))
        return cls(tensors["weight"], tensors["bias"], info)


def probe_path(directory: str | Path, observable: str) -> Path:
    return Path(directory) / f"probe-{observable}"
