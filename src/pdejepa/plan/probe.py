"""Linear readouts of the latent, q_hat(z) = W^T z + b, fitted in closed form by ridge regression.

A readout maps a latent to an observable: a scalar (KE, enstrophy, ...: a *probe*) or a whole
field (``field``: the 21 x 21 x 2 velocity field, read as 882 outputs at once). It is the
readout of an observable or field cost. It is fitted on frozen predictor-rollout
latents (see :mod:`pdejepa.plan.probe_data`), so it is calibrated on the latents the planner
actually scores, and it belongs to one checkpoint: its JSON names that checkpoint's id and
loading it against another one fails.

Two kinds: the paper's *shared* probe, one (w, b) for every rollout step, and the *per-step*
probe, one linear (w_h, b_h) for each rollout step h = 1..H. Rollout latents drift with h, and
one shared map reads them with an h-dependent bias (about +2.5 % at h = 1 and -1.6 % at h = 3
near k* for the cpu checkpoint); the per-step probe removes it (docs/planning.md).

A readout fitted on latents of corrupted measurements (``corruption``, see
:mod:`pdejepa.corruption`) is the *robust* variant of its observable, saved beside the clean one
(``probe-ke-robust``); the planner picks one by name (``--readout clean|robust``).

A per-step readout reads the H rollout steps it was fitted for. A checkpoint's ``probe-field``
serves its points' horizon; a readout fitted for another horizon is saved beside it as
``probe-field-h10`` and serves plans of that many steps (``--horizon 10``).
"""

from __future__ import annotations

import functools
import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from pdejepa import files
from pdejepa.checkpoint import load_tensors

RIDGE_GRID = (0.0, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
VARIANTS = ("clean", "robust")  # fitted on clean measurements' latents, or on corrupted ones too


@dataclass(frozen=True)
class ProbeInfo:
    """What the JSON beside the weights records."""

    observable: str
    checkpoint_id: str
    ridge: float | list[float]  # the chosen lambda of mean (y - w^T z - b)^2 + lambda ||w||^2 (per step)
    r2_validation: float | None  # on the data that chose lambda (None: undefined, written as JSON's null)
    r2_test: float | None = None  # on held-out trajectories, if measured
    per_step: bool = False  # one (w_h, b_h) per rollout step: weight (H, D[, M]), bias (H[, M])
    out_shape: list[int] = field(default_factory=list)  # [] a scalar; e.g. [21, 21, 2] a field
    corruption: str | None = None  # the corruption mix of its training latents (None: clean only)

    def __post_init__(self) -> None:
        """Refuse fields not of their types: the JSON is not hashed (its weights are), and an
        edited one would fail deep in a reshape, or read "no" as true."""
        def is_ridge(v) -> bool:
            return _real(v) and v >= 0

        checks = {
            "observable": (isinstance(self.observable, str), "a string"),
            "checkpoint_id": (isinstance(self.checkpoint_id, str), "a string"),
            "per_step": (isinstance(self.per_step, bool), "true or false"),
            "ridge": ((isinstance(self.ridge, list) and bool(self.ridge) and all(map(is_ridge, self.ridge)))
                      if self.per_step else is_ridge(self.ridge),
                      "a list of numbers >= 0, one per step" if self.per_step else "a number >= 0"),
            "r2_validation": (self.r2_validation is None or _real(self.r2_validation), "a number or null"),
            "r2_test": (self.r2_test is None or _real(self.r2_test), "a number or null"),
            "out_shape": (isinstance(self.out_shape, (list, tuple)) and all(
                isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in self.out_shape),
                "a list of positive integers ([] for a scalar)"),
            "corruption": (self.corruption is None or isinstance(self.corruption, str), "a string or null"),
        }
        for name, (ok, what) in checks.items():
            if not ok:
                raise ValueError(f"the probe's {name} must be {what}, got {getattr(self, name)!r}")

    @property
    def variant(self) -> str:
        return "clean" if self.corruption is None else "robust"


def _real(v) -> bool:
    """Whether ``v`` is a real number (a bool is not one here)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def r2_score(pred: torch.Tensor, y: torch.Tensor, outputs: int = 1) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot. With ``outputs`` > 1 the trailing
    ``outputs`` values of a sample are separate outputs (a field's pixels and channels): SS_tot
    is then about each output's own mean, pooled over outputs, so the spatial pattern of the
    mean field earns no credit."""
    y = y.double()
    ss_res = (y - pred.double()).square().sum()
    yc = y.reshape(-1, outputs) if outputs > 1 else y.reshape(-1)
    ss_tot = (yc - yc.mean(dim=0)).square().sum()
    return float(1.0 - ss_res / ss_tot)


def ridge_path(z: torch.Tensor, y: torch.Tensor, ridges) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(w, b) for each lambda, minimising mean (y - z w - b)^2 + lambda ||w||^2 (b unpenalised).

    y is (n,) or (n, M) (M outputs fitted at once: w (D, M), b (M,)). One eigendecomposition
    of the centred Gram matrix serves the whole grid and every output; lambda = 0 is the
    minimum-norm least-squares solution (eigenvalues below round-off are dropped).
    """
    z, y = z.double(), y.double()
    z_mean, y_mean = z.mean(dim=0), y.mean(dim=0)
    zc, yc = z - z_mean, y - y_mean
    n = z.shape[0]
    evals, evecs = torch.linalg.eigh(zc.T @ zc / n)
    proj = evecs.T @ (zc.T @ yc / n)
    tol = evals.max().clamp_min(0) * z.shape[1] * torch.finfo(torch.float64).eps
    out = []
    for lam in ridges:
        denom = evals + lam
        inv = torch.where(denom > tol, 1.0 / denom.clamp_min(tol), torch.zeros_like(denom))
        w = evecs @ (inv.reshape(-1, *[1] * (proj.ndim - 1)) * proj)
        out.append((w, y_mean - z_mean @ w))
    return out


def _fit_one(z_train, y_train, z_val, y_val, ridges):
    """(r2 on validation, lambda, w, b) of the best ridge weight on (z_val, y_val)."""
    outputs = y_val.shape[-1] if y_val.ndim > 1 else 1
    scores = [(r2_score(z_val.double() @ w + b, y_val, outputs), lam, w, b)
              for lam, (w, b) in zip(ridges, ridge_path(z_train, y_train, ridges))]
    return max(scores, key=lambda s: s[0])


def _shapes(info: ProbeInfo, latent_dim: int, steps: int = -1) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(weight shape, bias shape) of a readout: (H?, D, M?) and (H?, M?); -1 = any H."""
    m = math.prod(info.out_shape) if info.out_shape else None
    pre = (steps,) if info.per_step else ()
    return pre + (latent_dim,) + ((m,) if m else ()), pre + ((m,) if m else ())


class LinearProbe(torch.nn.Module):
    """q_hat(z) = W^T z + b over the last axis of z; the readout of observable and field costs.

    A per-step readout (weight (H, D[, M])) reads predictions (..., H, D), step h with its own
    (W_h, b_h). A field readout (``out_shape`` [ny, nx, 2]) returns (..., ny * nx * 2): the
    flattened field, which :attr:`out_shape` reshapes.
    """

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, info: ProbeInfo) -> None:
        super().__init__()
        steps = weight.shape[0] if info.per_step else -1
        w_shape, b_shape = _shapes(info, weight.shape[-2 if info.out_shape else -1], steps)
        self.register_buffer("weight", weight.detach().float().reshape(w_shape))
        self.register_buffer("bias", bias.detach().float().reshape(b_shape))
        self.info = info

    @property
    def steps(self) -> int | None:
        """The rollout steps H a per-step probe reads (None: any number)."""
        return self.weight.shape[0] if self.info.per_step else None

    @property
    def outputs(self) -> int:
        """Values per latent: 1 for a scalar probe, ny * nx * 2 for a field readout."""
        return math.prod(self.info.out_shape) if self.info.out_shape else 1

    def _check_steps(self, z: torch.Tensor) -> None:
        if z.ndim < 2 or z.shape[-2] != self.steps:
            raise ValueError(f"this per-step probe reads (..., {self.steps}, D) rollout predictions, "
                             f"got {tuple(z.shape)}")

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        w, b = self.weight.to(z.dtype), self.bias.to(z.dtype)
        if not self.info.per_step:
            return z @ w + b
        self._check_steps(z)
        if not self.info.out_shape:
            return (z * w).sum(dim=-1) + b
        # (..., H, D) x (H, D, M): one GEMM per rollout step
        flat = z.reshape(-1, *z.shape[-2:]).transpose(0, 1)  # (H, n, D)
        out = torch.baddbmm(b[:, None], flat, w)  # (H, n, M)
        return out.transpose(0, 1).reshape(*z.shape[:-1], -1)

    def square_error(self, z: torch.Tensor, y: torch.Tensor, about: tuple | None = None) -> torch.Tensor:
        """||readout(z) - y||^2 over the outputs without decoding every latent, for a per-step
        multi-output readout: z (..., N, H, D) (N candidates), goals y (H, M) or (M,) -> (..., N, H).

        With z_0 the candidates' mean latent, delta = z - z_0 and r = y - readout(z_0) (decoded
        once per episode), ||readout(z) - y||^2 = ||S_h^T delta||^2 - 2 delta . (W_h r) + ||r||^2,
        S_h S_h^T = W_h W_h^T: a D x D product per candidate instead of the D x M decoding
        (M = 882 for the cavity's field), and every term is of the size of the candidates'
        spread. Where M <= D (the 1D profiles) decoding is the cheaper, and is what it does.
        ``about``, an :meth:`expansion` for the same goals, takes its z_0 in place of the mean:
        latents scored many times near one reference (a plan's gradient steps) are then never
        decoded.
        """
        if not (self.info.per_step and self.info.out_shape) or z.ndim < 3:
            raise ValueError("square_error reads (..., N, H, D) latents with a per-step multi-output readout")
        if self.outputs <= z.shape[-1]:
            return self._decoded_square_error(z, y)
        ref, r, wr = self.expansion(z.mean(dim=-3, keepdim=True), y) if about is None else about
        delta = z - ref
        h, d = z.shape[-2:]
        quad = torch.bmm(delta.reshape(-1, h, d).transpose(0, 1), self._sqrt_gram.to(z.dtype))  # (H, n, D)
        quad = quad.square().sum(dim=-1).transpose(0, 1).reshape(z.shape[:-1])
        return quad - 2 * (delta * wr).sum(dim=-1) + r.square().sum(dim=-1)

    def expansion(self, ref: torch.Tensor, y: torch.Tensor) -> tuple | None:
        """What :meth:`square_error` needs to score latents about reference latents ``ref`` (..., 1, H, D):
        (ref, r = y - readout(ref), W_h r); None where it decodes instead (M <= D)."""
        if self.outputs <= ref.shape[-1]:
            return None
        r = y.to(ref.dtype) - self(ref)  # (..., 1, H, M)
        return ref, r, torch.einsum("...hm,hdm->...hd", r, self.weight.to(ref.dtype))  # (..., 1, H, D)

    def _decoded_square_error(self, z: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """square_error by decoding, where a latent has at least as many values as its decoding
        (M <= D: the 1D profiles): one (n, D) x (D, M) GEMM per rollout step on a view of z, so
        no (..., N, H, M) decoding is held at once."""
        self._check_steps(z)
        w, b, y = self.weight.to(z.dtype), self.bias.to(z.dtype), y.to(z.dtype)
        errors = []
        for h in range(self.steps):
            e = torch.matmul(z[..., h, :], w[h])  # (..., N, M)
            e += b[h] - (y if y.ndim == 1 else y[..., h, :])
            errors.append(e.square().sum(dim=-1))
        return torch.stack(errors, dim=-1)

    @functools.cached_property
    def _sqrt_gram(self) -> torch.Tensor:
        """S (H, D, D) with S_h S_h^T = W_h W_h^T (from its eigendecomposition, in float64).
        Built outside inference mode whatever the caller's: it is kept, and a planner that
        differentiates through the readout may use it after one that planned in inference mode."""
        with torch.inference_mode(False):
            w = self.weight.double()  # (H, D, M)
            evals, evecs = torch.linalg.eigh(w @ w.transpose(1, 2))
            return (evecs * evals.clamp_min(0).sqrt()[:, None, :]).float()

    @classmethod
    def fit(cls, z_train: torch.Tensor, y_train: torch.Tensor, z_val: torch.Tensor, y_val: torch.Tensor,
            observable: str, checkpoint_id: str, ridges=RIDGE_GRID, per_step: bool = False,
            corruption: str | None = None) -> "LinearProbe":
        """Fit on (z_train, y_train) for every ridge weight; keep the best R^2 on (z_val, y_val).

        z (n, H, D) and y (n, H, *out_shape) rollout latents and truths ((n, D) and (n, *out)
        for a shared probe too; out_shape () for a scalar). A shared probe pools all steps; a
        per-step one fits and chooses lambda per step.
        """
        steps_axes = z_train.ndim - 1
        if z_train.ndim not in (2, 3) or y_train.shape[:steps_axes] != z_train.shape[:-1]:
            raise ValueError(f"expected z (n, [H,] D) and y (n, [H,] ...), got {tuple(z_train.shape)} and "
                             f"{tuple(y_train.shape)}")
        if not len(z_train) or not len(z_val):
            raise ValueError(f"a probe fit needs training and validation samples, got {len(z_train)} and {len(z_val)}")
        if not all(torch.isfinite(t).all() for t in (z_train, y_train, z_val, y_val)):
            raise ValueError("the probe's training or validation latents or truths hold NaN or infinite values")
        if not len(ridges):
            raise ValueError("a probe fit needs at least one ridge weight")
        out_shape = list(y_train.shape[steps_axes:])
        m = math.prod(out_shape) if out_shape else None
        flat = (lambda y, lead: y.reshape(*lead, m)) if m else (lambda y, lead: y.reshape(*lead))
        d = z_train.shape[-1]
        if not per_step:
            r2, lam, w, b = _fit_one(z_train.reshape(-1, d), flat(y_train, (-1,)), z_val.reshape(-1, d),
                                     flat(y_val, (-1,)), ridges)
            return cls(w, b, ProbeInfo(observable, checkpoint_id, float(lam), r2, out_shape=out_shape,
                                       corruption=corruption))
        if z_train.ndim != 3:
            raise ValueError(f"a per-step probe needs z (n, H, D), got {tuple(z_train.shape)}")
        h_steps = z_train.shape[1]
        yt, yv = flat(y_train, y_train.shape[:2]), flat(y_val, y_val.shape[:2])
        fits = [_fit_one(z_train[:, h], yt[:, h], z_val[:, h], yv[:, h], ridges) for h in range(h_steps)]
        w, b = torch.stack([f[2] for f in fits]), torch.stack([f[3] for f in fits])
        if m:  # the validation R^2 of the float64 fit, before the weights are stored in float32
            r2 = r2_score(torch.einsum("nhd,hdm->nhm", z_val.double(), w) + b, yv, m)
        else:
            r2 = r2_score((z_val.double() * w).sum(dim=-1) + b, y_val)
        return cls(w, b, ProbeInfo(observable, checkpoint_id, [float(f[1]) for f in fits], r2, per_step=True,
                                   out_shape=out_shape, corruption=corruption))

    def score(self, z: torch.Tensor, y: torch.Tensor) -> float:
        """R^2 of this readout on latents z and truths y (a field's pooled per-value R^2)."""
        return r2_score(self(z.float()).reshape(y.shape), y, self.outputs)

    def with_test_score(self, z_test: torch.Tensor, y_test: torch.Tensor) -> "LinearProbe":
        info = ProbeInfo(**{**asdict(self.info), "r2_test": self.score(z_test, y_test)})
        return LinearProbe(self.weight, self.bias, info)

    def save(self, directory: str | Path, horizon: int | None = None) -> Path:
        """Write ``probe-<observable>[-robust][-h<horizon>].safetensors``, then ``.json`` naming
        its SHA-256, each atomically: a crash between the two leaves a pair that :meth:`load`
        refuses, never a mismatched probe that it reads."""
        stem = probe_path(directory, self.info.observable, self.info.variant, horizon)
        weights = stem.with_suffix(".safetensors")
        files.check_writable_file(stem.with_suffix(".json"))  # before the first of the pair is written
        with files.atomic_write(weights) as tmp:
            files.save_tensors({"weight": self.weight.contiguous(), "bias": self.bias.reshape(-1).contiguous()}, tmp)
            digest = files.sha256_file(tmp)  # these bytes' hash, whatever another writer renames in meanwhile
        files.write_json(stem.with_suffix(".json"), {**asdict(self.info), "weights_sha256": digest})
        return stem

    @classmethod
    def load(cls, directory: str | Path, observable: str, checkpoint_id: str, latent_dim: int,
             variant: str = "clean", horizon: int | None = None) -> "LinearProbe":
        """Load the ``variant`` readout of ``observable`` from ``directory`` (the one saved for
        ``horizon`` rollout steps, if given), refusing a readout fitted on another checkpoint
        than ``checkpoint_id``, weights that are not the ones its JSON names, and weights that
        do not read ``latent_dim``-dimensional latents (or ``horizon`` steps)."""
        stem = probe_path(directory, observable, variant, horizon)
        meta, weights = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
        if not meta.is_file() or not weights.is_file():
            how = " --corruption noise:0.05-0.15,missing:0.05-0.25" if variant == "robust" else ""
            how += "" if horizon is None else f" --horizon {horizon}"
            raise FileNotFoundError(f"no {variant} {observable!r} readout at {stem}.{{json,safetensors}}; "
                                    f"fit one with `pdejepa probe fit --checkpoint {directory} "
                                    f"--observable {observable}{how} --data F.h5`")
        try:
            record = json.loads(meta.read_text())
            digest = record.pop("weights_sha256")
            info = ProbeInfo(**record)
        except (ValueError, TypeError, KeyError, AttributeError) as e:  # (bad JSON and bad fields are ValueErrors)
            raise ValueError(f"{meta} is not a pdejepa probe description ({type(e).__name__}: {e}); "
                             "refit the probe") from None
        if info.checkpoint_id != checkpoint_id:
            raise ValueError(f"probe {stem} was fitted on checkpoint {info.checkpoint_id!r}, not on "
                             f"{checkpoint_id!r}; refit it for this checkpoint")
        if files.sha256_file(weights) != digest:
            raise ValueError(f"{weights} is not the file {meta.name} describes (corrupt, or an interrupted save); "
                             "refit the probe")
        if info.observable != observable or info.variant != variant:
            raise ValueError(f"{meta} describes the {info.variant} {info.observable!r} readout, not the "
                             f"{variant} {observable!r} one; refit the probe")
        tensors = load_tensors(weights)
        w, b = tensors.get("weight"), tensors.get("bias")
        steps = w.shape[0] if (w is not None and info.per_step and w.ndim) else -1
        w_shape, b_shape = _shapes(info, latent_dim, steps)
        if w is None or b is None or tuple(w.shape) != w_shape or b.numel() != math.prod(b_shape):
            raise ValueError(f"{weights} holds no {'per-step ' if info.per_step else ''}probe of "
                             f"{latent_dim}-dimensional latents (weight {None if w is None else tuple(w.shape)})")
        if not (torch.isfinite(w).all() and torch.isfinite(b).all()):
            raise ValueError(f"{weights} holds NaN or infinite weights; refit the probe")
        if info.per_step and len(info.ridge) != steps:  # stored_steps reads the horizon from the ridges
            raise ValueError(f"{meta} lists {len(info.ridge)} ridge weights for the {steps} rollout steps of "
                             f"{weights.name}; refit the probe")
        if horizon is not None and info.per_step and steps != horizon:
            raise ValueError(f"{weights} reads {steps} rollout steps, not the {horizon} its name says; refit the probe")
        return cls(w, b, info)


def probe_path(directory: str | Path, observable: str, variant: str = "clean", horizon: int | None = None) -> Path:
    """``probe-<observable>`` (clean) or ``probe-<observable>-robust`` in ``directory``, with
    ``-h<horizon>`` for a readout saved for that horizon beside the checkpoint's own."""
    if variant not in VARIANTS:
        raise ValueError(f"readout variant must be one of {VARIANTS}, got {variant!r}")
    name = f"probe-{observable}" + ("" if variant == "clean" else f"-{variant}")
    return Path(directory) / (name + ("" if horizon is None else f"-h{horizon}"))


def stored_steps(directory: str | Path, observable: str, variant: str = "clean") -> int | None:
    """The rollout steps the checkpoint's own per-step readout of ``observable`` reads, from its
    JSON; None for a shared readout, or none that can be read (the loader names why)."""
    try:
        record = json.loads(probe_path(directory, observable, variant).with_suffix(".json").read_text())
    except (OSError, ValueError):
        return None
    if isinstance(record, dict) and record.get("per_step") and isinstance(record.get("ridge"), list):
        return len(record["ridge"])
    return None


def saved_horizons(directory: str | Path, observable: str, variant: str = "clean") -> set[int]:
    """The horizons H of the readouts of ``observable`` saved beside the checkpoint's own
    (``probe-<observable>[-robust]-hH``)."""
    stem = probe_path(directory, observable, variant).name
    return {int(m.group(1)) for q in Path(directory).glob(f"{stem}-h*.json")
            if (m := re.fullmatch(rf"{re.escape(stem)}-h(\d+)\.json", q.name))}


def readout_files(directory: str | Path, horizon: int | None = None) -> list[Path]:
    """The JSON descriptions (each naming its weights' SHA-256) of every readout a plan of
    ``horizon`` steps can read: the checkpoint's own, and those saved for that horizon."""
    own = re.compile(r"probe-.+?(?:-h(\d+))?\.json")
    return [q for q in sorted(Path(directory).glob("probe-*.json"))
            if (m := own.fullmatch(q.name)) and m.group(1) in (None, str(horizon))]


def save_horizon(directory: str | Path, observable: str, variant: str, horizon: int, per_step: bool) -> int | None:
    """The horizon suffix a new fit is saved under: none (it replaces the checkpoint's readout)
    unless that readout is per step for another horizon, which the fit then leaves untouched."""
    steps = stored_steps(directory, observable, variant)
    return horizon if per_step and steps is not None and steps != horizon else None


def load_readout(ckpt: Path, name: str, model, variant: str = "clean", horizon: int | None = None) -> "LinearProbe":
    """The ``variant`` readout ``name`` of checkpoint ``ckpt`` that reads ``horizon`` rollout
    steps: the checkpoint's own if it reads them (or any number), else the one saved for that
    horizon beside it (``probe-<name>-h<horizon>``)."""
    steps = stored_steps(ckpt, name, variant)  # (a missing or broken readout: the loader names why)
    if horizon is None or steps in (None, horizon):
        return LinearProbe.load(ckpt, name, model.checkpoint_id, model.config.latent_dim, variant)
    if horizon in saved_horizons(ckpt, name, variant):
        return LinearProbe.load(ckpt, name, model.checkpoint_id, model.config.latent_dim, variant, horizon)
    how = " --corruption noise:0.05-0.15,missing:0.05-0.25" if variant == "robust" else ""
    raise ValueError(f"the {variant} {name!r} readout of {ckpt} reads {steps} rollout steps, not {horizon}; "
                     f"fit one for {horizon} with `pdejepa probe fit --checkpoint {ckpt} --observable {name} "
                     f"--horizon {horizon}{how} --data F.h5` (saved beside it)")


def load_readouts(ckpt: Path, model, point, variant: str = "clean", horizon: int | None = None):
    """The :class:`~pdejepa.plan.costs.Readouts` that operating point ``point``'s cost reads (the
    field readout, scalar probes) of checkpoint ``ckpt``, in ``variant`` (clean or robust), for
    plans of ``horizon`` steps (default the point's), with a JSON record of each fit."""
    from pdejepa.plan.costs import Readouts

    probes, record, field_probe = {}, {}, None
    for name in sorted(point.objective.needs("readout")):
        probe = load_readout(ckpt, name, model, variant, horizon or point.horizon)
        record[name] = {"variant": variant, "corruption": probe.info.corruption, "per_step": probe.info.per_step,
                        "r2_test": probe.info.r2_test, "ridge": probe.info.ridge}
        if name == "field":
            field_probe = probe
        else:
            probes[name] = probe
    shape = tuple(field_probe.info.out_shape) if field_probe is not None else model.config.state_shape
    if shape != tuple(model.config.state_shape):  # its costs reshape the readout's values to the state's axes
        raise ValueError(f"the field readout of {ckpt} reads fields of shape {shape}, not this model's states "
                         f"{tuple(model.config.state_shape)}; refit it")
    return Readouts(field_probe, shape, probes, record)
