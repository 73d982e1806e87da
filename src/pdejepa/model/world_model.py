"""The frozen world model the planner uses: encode fields, roll latents forward under actions.

It knows nothing of goals or of the simulator: tensors in, latents out.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable

import torch
from torch import nn

from pdejepa.checkpoint import MODEL_FILE, load_checkpoint
from pdejepa.model.config import ModelConfig
from pdejepa.model.encoder import ViTEncoder
from pdejepa.model.predictor import ActionDecoder, ResidualPredictor


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint directory from a checkpoint dir, its model.safetensors, or a training run
    directory: its ``best`` checkpoint (of the main stages' validation), else ``latest``, and
    ``latest`` once the run's branch stage has begun (it trains on past the main stages, whose
    ``best`` it leaves behind)."""
    path = Path(path)
    if path.is_file() and path.name == MODEL_FILE:
        return path.parent
    if (path / "latest").is_dir() and _in_branch_stage(path / "latest"):
        return path / "latest"
    for name in ("best", "latest"):
        if (path / name).is_dir():
            return path / name
    return path


def _in_branch_stage(ckpt: Path) -> bool:
    """Whether checkpoint ``ckpt`` of a training run was saved inside its branch stage."""
    try:
        meta = json.loads((ckpt / "meta.json").read_text())
        cfg = meta["train_config"]
        return meta["step"] > cfg["steps"] + cfg["continuation_steps"]
    except (OSError, ValueError, KeyError, TypeError):
        return False  # (an unreadable one is refused when it is loaded)


class WorldModel(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.config = cfg
        self.encoder = ViTEncoder(cfg)
        self.predictor = ResidualPredictor(cfg)
        self.action_decoder = ActionDecoder(cfg)
        self.checkpoint_id: str | None = None

    # ------------------------------------------------------------------ inputs
    def _scale_actions(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self.config.action_center) / self.config.action_half_range

    def encode(self, fields: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Raw states (..., *state_shape) (the cavity's: velocity fields (..., 21, 21, 2)); mask
        (..., *grid), 1 = observed -> (..., D)."""
        shape = self.config.state_shape
        if not isinstance(fields, torch.Tensor) or not (mask is None or isinstance(mask, torch.Tensor)):
            raise TypeError(f"encode reads torch tensors (torch.as_tensor(fields)), got {type(fields).__name__}"
                            + ("" if mask is None else f" and a {type(mask).__name__} mask"))
        if tuple(fields.shape[-len(shape):]) != shape or not fields.numel():
            raise ValueError(f"fields must be (..., *{shape}) with at least one state, got {tuple(fields.shape)}")
        if not fields.is_floating_point():
            raise ValueError(f"fields must be a floating-point tensor, got {fields.dtype}")
        if mask is not None and mask.shape != fields.shape[:-1]:
            raise ValueError(f"mask must have shape {tuple(fields.shape[:-1])}, got {tuple(mask.shape)}")
        if mask is not None and not ((mask == 0) | (mask == 1)).all():  # the encoder multiplies the fields by it
            raise ValueError("mask must hold 0 (hidden) and 1 (observed) only")
        weights = self.encoder.pos.dtype  # (float64 numpy input, say, is read in the weights' precision)
        return self.encoder(self.scale_fields(fields.to(weights)), mask)

    def scale_fields(self, fields: torch.Tensor) -> torch.Tensor:
        """The encoder's input: x = fields / field_scale, or sign(x) log(1 + |x|) (``symlog``),
        which keeps states that differ by decades apart at every decade."""
        x = fields / self.config.field_scale
        return torch.sign(x) * torch.log1p(x.abs()) if self.config.field_transform == "symlog" else x

    # ------------------------------------------------------------------ dynamics
    def step(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        """z_{t+1} = z_t + g(z_{t-K+1..t}, a_{t-K+1..t}); z_hist (B, K, D), a_hist (B, K) raw."""
        return z_hist[:, -1] + self.predictor(z_hist, self._scale_actions(a_hist))

    def rollout(self, z_history: torch.Tensor, a_history: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Autoregressive rollout. z_history (B, K, D) oldest first, ending at z_t; a_history
        (B, K-1) the actions between consecutive history latents; actions (B, H) the actions
        a_t..a_{t+H-1} -> predicted z_{t+1..t+H} (B, H, D)."""
        k, d = self.config.history, self.config.latent_dim
        if z_history.ndim != 3 or z_history.shape[1:] != (k, d):
            raise ValueError(f"z_history must be (B, {k}, {d}), got {tuple(z_history.shape)}")
        if (a_history.shape != (z_history.shape[0], k - 1) or actions.ndim != 2 or actions.shape[0] != z_history.shape[0]
                or actions.shape[1] < 1):
            raise ValueError(f"a_history must be (B, {k - 1}) and actions (B, H), H >= 1; got "
                             f"{tuple(a_history.shape)} and {tuple(actions.shape)}")
        weights = self.encoder.pos.dtype  # (float64 or bf16 input is read in the weights' precision)
        z_history, a_all = z_history.to(weights), torch.cat([a_history, actions], dim=1).to(weights)
        zs = list(z_history.unbind(1))
        out = []
        for h in range(actions.shape[1]):
            z_next = self.step(torch.stack(zs[-k:], dim=1), a_all[:, h:h + k])
            zs.append(z_next)
            out.append(z_next)
        return torch.stack(out, dim=1)

    def _planning_layers(self, z_history: torch.Tensor, a_history: torch.Tensor, dtype: torch.dtype | None):
        """What both planning rollouts prepare once per control step, their inputs checked: the
        compute precision, the first layer's weight and bias, the later layers' (weight, bias),
        and for each rollout step s < K the history latents s..K-1 through the first K-s latent
        slots of the first layer (B, hidden)."""
        k, d = self.config.history, self.config.latent_dim
        b = z_history.shape[0]
        if z_history.ndim != 3 or z_history.shape[1:] != (k, d) or a_history.shape != (b, k - 1):
            raise ValueError(f"z_history must be (B, {k}, {d}) and a_history (B, {k - 1}); got "
                             f"{tuple(z_history.shape)} and {tuple(a_history.shape)}")
        cd = dtype or z_history.dtype
        linears = [m for m in self.predictor.net if isinstance(m, nn.Linear)]
        w, bias = linears[0].weight.detach().to(cd), linears[0].bias.detach().to(cd)
        head = [(m.weight.detach().to(cd), m.bias.detach().to(cd)) for m in linears[1:]]
        zc = z_history.detach().to(cd)
        shared = [sum(zc[:, i] @ w[:, (i - s) * d:(i - s + 1) * d].T for i in range(s, k)) for s in range(k)]
        return cd, w, bias, head, shared

    @torch.no_grad()
    def candidate_rollout(self, z_history: torch.Tensor, a_history: torch.Tensor,
                          dtype: torch.dtype | None = None) -> Callable[[torch.Tensor], torch.Tensor]:
        """``rollout`` of candidate action sequences from one shared history per episode,
        prepared once per control step: returns f(actions (B, N, H)) -> (B, N, H, D), equal to
        ``rollout`` on the repeated history up to float rounding. Sampling planners need no
        gradients, so none are kept (``rollout`` is differentiable). f's result is a buffer
        that its next call with the same shape overwrites (MPPI scores it before sampling again).

        The planner's hot path (MPPI calls f R times per control step). The predictor's first
        layer is split by input slot: the shared history latents go through their slots here,
        once per episode and control step, instead of once per candidate and iteration (about
        30% fewer FLOPs at H=5, K=4); a step's window of predicted latents is a column view of
        one (B*N, H*D) buffer that the predictions are written into, so it enters its slots in
        one in-place GEMM with no copy (the weight is a view too). Every activation lives in a
        buffer allocated at f's first call and reused by the next ones: fresh large tensors cost
        page faults at every step, the largest share of a one-episode step besides the GEMMs.

        ``dtype`` (e.g. bfloat16) runs the predictor's layers in that precision, with weights
        cast here once per control step (autocast recasts them at every call: a third of a
        bf16 step's time); the predicted latents accumulate in z_history's precision, and each
        is cast once, into a mirror buffer that the later steps' windows read.
        """
        k, d = self.config.history, self.config.latent_dim
        b = z_history.shape[0]
        cd, w, bias, head, shared = self._planning_layers(z_history, a_history, dtype)
        head = [(wi.T, bi) for wi, bi in head]  # each but the last is followed by GELU
        shared = [x[:, None] for x in shared]
        buffers: dict[tuple[int, int], tuple] = {}

        def workspace(n: int, h: int) -> tuple:
            """The buffers of f's calls with N candidates over H steps."""
            if (n, h) not in buffers:
                pred = z_history.new_empty(b, n, h * d)  # row (episode, candidate): z_hat_{t+1} .. z_hat_{t+H}
                low = pred.view(b * n, h * d) if cd == pred.dtype else pred.new_empty(b * n, h * d, dtype=cd)
                x = pred.new_empty(b, n, w.shape[0], dtype=cd)
                hidden = [pred.new_empty(b * n, wt.shape[1], dtype=cd) for wt, _ in head]
                buffers[(n, h)] = pred, low, x, hidden
            return buffers[(n, h)]

        @torch.no_grad()
        def rollout(actions: torch.Tensor) -> torch.Tensor:
            if actions.ndim != 3 or actions.shape[0] != b:
                raise ValueError(f"actions must be ({b}, N, H), got {tuple(actions.shape)}")
            n, h = actions.shape[1:]
            pred, low, x, hidden = workspace(n, h)
            a_all = self._scale_actions(torch.cat([a_history[:, None].expand(b, n, k - 1), actions], dim=2)).to(cd)
            for step in range(h):
                # window of step s: history latents s..K-1 (shared), then m predicted ones, then K actions
                m = min(step, k)
                torch.matmul(a_all[:, :, step:step + k], w[:, k * d:].T, out=x)  # (B, N, hidden)
                x += bias
                if step < k:
                    x += shared[step]
                if m:
                    x.view(b * n, -1).addmm_(low[:, (step - m) * d:step * d], w[:, (k - m) * d:k * d].T)
                y = torch.ops.aten.gelu_(x.view(b * n, -1))
                for (wt, bt), out in zip(head, hidden):
                    y = torch.addmm(bt, y, wt, out=out)
                    if out is not hidden[-1]:
                        y = torch.ops.aten.gelu_(y)
                new = pred[:, :, step * d:(step + 1) * d]  # z_hat = previous + delta, in pred's precision
                new.copy_(y.view(b, n, d))
                new += z_history[:, -1:] if step == 0 else pred[:, :, (step - 1) * d:step * d]
                if low.data_ptr() != pred.data_ptr() and step < h - 1:
                    low[:, step * d:(step + 1) * d].copy_(new.view(b * n, d))
            return pred.view(b, n, h, d)

        return rollout

    @torch.no_grad()
    def plan_rollout(self, z_history: torch.Tensor, a_history: torch.Tensor,
                     dtype: torch.dtype | None = None) -> Callable[[torch.Tensor], torch.Tensor]:
        """``rollout`` of one plan per episode from a fixed history, as a differentiable function
        of the plan alone, prepared once per control step: returns f(actions (B, H)) -> (B, H, D),
        equal to ``rollout`` up to float rounding, with its gradient.

        Gradient refinement calls f a few times per control step on one plan per episode, where
        every layer is a matrix-vector product: autograd's reverse pass through ``rollout`` runs
        some sixty small operators per step, each with its bookkeeping, and reads the history's
        slots of the first layer forward and backward. f projects the history once (as
        :meth:`candidate_rollout` does), keeps each step's pre-activations, and runs the reverse
        pass by hand as one node of autograd's graph: the same formulas in fewer, larger operators.
        ``dtype`` runs the layers in that precision, as :meth:`candidate_rollout`'s.
        """
        k, d = self.config.history, self.config.latent_dim
        b = z_history.shape[0]
        cd, w, bias, head, shared = self._planning_layers(z_history, a_history, dtype)  # GELU before each head layer
        shared = [bias + x for x in shared]
        last = z_history[:, -1].detach()

        w_act, w_pred = w[:, k * d:], [w[:, (k - m) * d:k * d] for m in range(k + 1)]  # action, m predicted slots
        w_act_t, w_pred_t, head_t = w_act.T, [x.T for x in w_pred], [(wi.T, bi) for wi, bi in head]

        def forward(actions: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
            """The predicted latents (B, H*D) and each hidden layer's pre-activations (H, B, F)."""
            h = actions.shape[1]
            a = self._scale_actions(torch.cat([a_history, actions.detach()], dim=1)).to(cd)
            z = last.new_empty(b, h * d)
            low = z if cd == z.dtype else z.new_empty(b, h * d, dtype=cd)
            pre = [a.new_empty(h, b, wi.shape[1]) for wi, _ in head]
            for step in range(h):
                m = min(step, k)
                x = torch.addmm(shared[step] if step < k else bias, a[:, step:step + k], w_act_t, out=pre[0][step])
                if m:
                    x.addmm_(low[:, (step - m) * d:step * d], w_pred_t[m])
                for i, (wt, bi) in enumerate(head_t):
                    y = torch.nn.functional.gelu(x)
                    x = torch.addmm(bi, y, wt, out=pre[i + 1][step]) if i + 1 < len(pre) else torch.addmm(bi, y, wt)
                new = z[:, step * d:(step + 1) * d]
                torch.add(last if step == 0 else z[:, (step - 1) * d:step * d], x, out=new)
                if low is not z and step < h - 1:
                    low[:, step * d:(step + 1) * d] = new
            return z, pre

        def backward(grad: torch.Tensor, pre: list[torch.Tensor]) -> torch.Tensor:
            """d cost / d actions (B, H) from d cost / d latents (B, H, D)."""
            h = grad.shape[1]
            slopes = [_gelu_slope(x) for x in pre]  # all steps' at once: they need only the forward pass
            g_z = grad.reshape(b, h * d).to(cd, copy=True)  # gathers each latent's gradient, latest first
            g_a = g_z.new_zeros(b, k - 1 + h)
            for step in reversed(range(h)):
                g = g_z[:, step * d:(step + 1) * d]
                if step:
                    g_z[:, (step - 1) * d:step * d] += g  # z_step = z_{step-1} + delta
                for (wi, _), slope in zip(reversed(head), reversed(slopes)):
                    g = (g @ wi).mul_(slope[step])
                g_a[:, step:step + k].addmm_(g, w_act)
                m = min(step, k)
                if m:
                    g_z[:, (step - m) * d:step * d].addmm_(g, w_pred[m])
            return (g_a[:, k - 1:] / self.config.action_half_range).to(grad.dtype)

        def rollout(actions: torch.Tensor) -> torch.Tensor:
            if actions.ndim != 2 or actions.shape[0] != b:
                raise ValueError(f"actions must be ({b}, H), got {tuple(actions.shape)}")
            if torch.is_grad_enabled() and actions.requires_grad:
                return _PlanRollout.apply(actions, forward, backward)
            return forward(actions)[0].view(b, -1, d)

        return rollout

    @torch.no_grad()
    def plan_linearisation(self, z_history: torch.Tensor, a_history: torch.Tensor,
                           dtype: torch.dtype | None = None) -> Callable[..., tuple[torch.Tensor, torch.Tensor | None]]:
        """``rollout`` of one plan per episode and its Jacobian, prepared once per control step:
        returns f(actions (B, H), jacobian=True) -> (latents (B, H, D), d latents / d actions
        (B, H, D, H), None without ``jacobian``).

        Gauss-Newton refinement (:mod:`pdejepa.plan.newton`) needs every column of the Jacobian,
        one per action of the plan: f carries the H tangents beside the latents through the same
        layers (forward-mode differentiation by hand), each layer one GEMM of 1 + H rows per
        episode, so the weights, which a one-plan rollout spends its time reading, are read once
        for all of them. ``dtype`` runs the layers in that precision, as :meth:`plan_rollout`'s.
        """
        k, d = self.config.history, self.config.latent_dim
        b = z_history.shape[0]
        cd, w, bias, head, shared = self._planning_layers(z_history, a_history, dtype)
        shared = [bias + x for x in shared]
        last = z_history[:, -1].detach()
        w_act_t = w[:, k * d:].T
        w_pred_t = [w[:, (k - m) * d:k * d].T for m in range(k + 1)]
        head_t = [(wi.T, bi) for wi, bi in head]

        def linearised(actions: torch.Tensor, jacobian: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
            if actions.ndim != 2 or actions.shape[0] != b:
                raise ValueError(f"actions must be ({b}, H), got {tuple(actions.shape)}")
            h = actions.shape[1]
            r = 1 + h if jacobian else 1  # row 0: the latents; row 1 + j: their derivative by action j
            a = self._scale_actions(torch.cat([a_history, actions.detach()], dim=1)).to(cd)
            # d (scaled action window of step s) / d action j, through the first layer: (H, F) per step
            unit = a.new_zeros(h, k - 1 + h)
            unit[:, k - 1:] = torch.eye(h, dtype=cd) / self.config.action_half_range
            z = last.new_zeros(b, r, h * d)
            low = z if cd == z.dtype else z.new_zeros(b, r, h * d, dtype=cd)
            for step in range(h):
                m = min(step, k)
                n = min(r, step + 2)  # the latents, and their derivatives by actions 0..step (none by later ones)
                x = (low[:, :n, (step - m) * d:step * d] @ w_pred_t[m] if m
                     else a.new_zeros(b, n, w.shape[0]))
                x[:, 0] += (shared[step] if step < k else bias) + a[:, step:step + k] @ w_act_t
                if jacobian:
                    x[:, 1:] += unit[:n - 1, step:step + k] @ w_act_t
                for wt, bi in head_t:  # GELU, then the layer: the tangents scale by GELU's slope
                    u = torch.empty_like(x)
                    u[:, 0] = torch.nn.functional.gelu(x[:, 0])
                    if jacobian:
                        torch.mul(x[:, 1:], _gelu_slope(x[:, 0])[:, None], out=u[:, 1:])
                    x = u @ wt
                    x[:, 0] += bi
                prev = z[:, :n, (step - 1) * d:step * d] if step else None
                new = z[:, :n, step * d:(step + 1) * d]
                new.copy_(x)
                new[:, 0] += last if step == 0 else prev[:, 0]
                if step and jacobian:
                    new[:, 1:] += prev[:, 1:]
                if low is not z and step < h - 1:
                    low[:, :n, step * d:(step + 1) * d] = new
            latents = z[:, 0].view(b, h, d)
            return latents, (z[:, 1:].view(b, h, h, d).permute(0, 2, 3, 1) if jacobian else None)

        return linearised

    def pad_history(self, z_seen: torch.Tensor, a_seen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The last K latents and the K-1 actions between them. Shorter histories (an episode's
        start) are left-padded by repeating the earliest latent, with ``pad_action`` between."""
        k = self.config.history
        n = z_seen.shape[1]
        if a_seen.shape[1] != n - 1:
            raise ValueError(f"{n} latents need {n - 1} actions, got {a_seen.shape[1]}")
        if n < k:
            z_seen = torch.cat([z_seen[:, :1].expand(-1, k - n, -1), z_seen], dim=1)
            pad = torch.full((a_seen.shape[0], k - n), self.config.pad_action, dtype=a_seen.dtype, device=a_seen.device)
            a_seen = torch.cat([pad, a_seen], dim=1)
        return z_seen[:, -k:], a_seen[:, a_seen.shape[1] - (k - 1):]

    # ------------------------------------------------------------------ io
    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> "WorldModel":
        """Load a checkpoint (see :func:`resolve_checkpoint`); clear errors for foreign files."""
        ckpt = resolve_checkpoint(path)
        weights, meta = load_checkpoint(ckpt, config_type=ModelConfig)
        if "model_config" not in meta:
            raise ValueError(f"{ckpt}: meta.json has no model_config")
        with torch.random.fork_rng(devices=[]):  # its initial weights, replaced: the caller's RNG is left as it was
            model = cls(ModelConfig.from_dict(meta["model_config"]))
        model.load_weights(weights, source=str(ckpt))
        model.checkpoint_id = meta["model_sha256"]
        return model.to(map_location).eval()

    def load_weights(self, weights: dict[str, torch.Tensor], source: str = "checkpoint") -> None:
        own = self.state_dict()
        missing, unexpected = set(own) - set(weights), set(weights) - set(own)
        bad = [k for k in set(own) & set(weights) if own[k].shape != weights[k].shape]
        if missing or unexpected or bad:
            raise ValueError(
                f"{source} does not match this model config: missing {sorted(missing)[:3]}, "
                f"unexpected {sorted(unexpected)[:3]}, wrong shapes {sorted(bad)[:3]}")
        broken = sorted(k for k, v in weights.items() if v.is_floating_point() and not torch.isfinite(v).all())
        if broken:
            raise ValueError(f"{source}: weights {broken[:3]} hold non-finite values; the model is broken")
        self.load_state_dict(weights)


def _gelu_slope(x: torch.Tensor) -> torch.Tensor:
    """GELU's derivative at x: Phi(x) + x phi(x)."""
    return torch.erf(x * math.sqrt(0.5)).add_(1).mul_(0.5).add_(torch.exp(x * x * -0.5).mul_(x / math.sqrt(2 * math.pi)))


class _PlanRollout(torch.autograd.Function):
    """:meth:`WorldModel.plan_rollout`'s latents as one node of autograd's graph."""

    @staticmethod
    def forward(ctx, actions, forward, backward):
        z, ctx.pre = forward(actions)
        ctx.backward = backward
        return z.view(actions.shape[0], actions.shape[1], -1)

    @staticmethod
    def backward(ctx, grad):
        return ctx.backward(grad, ctx.pre), None, None
