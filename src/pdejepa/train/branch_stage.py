"""The branch stage: the predictor trained again, encoder and action decoder frozen, on the
windows the planner rolls out.

The main stages learn from corpus windows, whose actions follow the state (the corpus's
controllers chose them) and whose histories are padded at an episode's start only at random.
The planner rolls its candidates over its own horizon from the current history, with actions
that do not follow the state, and at its first plans from a history padded from the initial
state. This stage trains on those windows: corpus windows over the stage's horizon, and
branches, a corpus history then the corpus's latent actions (or the problem's a_ref: a first
plan's open loop) plus held noise, whose futures the problem's plant simulates and the frozen
encoder encodes. Training meets the plant here as data generation does; the model never sees
it (tensors in, latents out).

A batch depends on nothing but its step (the generator is re-seeded from the seed and the
step), and the encoded corpus is a function of the frozen encoder: a resumed stage is
bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from pdejepa.data.actions import latent_step_actions
from pdejepa.model.world_model import WorldModel
from pdejepa.problem import get_problem
from pdejepa.train.config import TrainConfig
from pdejepa.train.losses import rollout_loss
from pdejepa.train.objective import episode_start_pads, pad_like_episode_start

ENCODE_BATCH = 2048


@torch.no_grad()
def encode(model: WorldModel, frames: torch.Tensor) -> torch.Tensor:
    """Latents (..., D) of raw states (..., *state_shape), in batches."""
    flat = frames.reshape(-1, *frames.shape[-len(model.config.state_shape):])
    z = torch.cat([model.encode(flat[i:i + ENCODE_BATCH]) for i in range(0, len(flat), ENCODE_BATCH)])
    return z.reshape(*frames.shape[:-len(model.config.state_shape)], -1)


def check_fits(cfg: TrainConfig, decisions: int, hold: int) -> None:
    """Refuse a stage whose windows cannot be cut from trajectories of ``decisions`` decision
    frames (training checks it before its first step, not when the stage starts hours later)."""
    m = cfg.model
    if m.stride % hold:
        raise ValueError(f"the branch stage needs the latent stride ({m.stride}) to be a multiple of the "
                         f"problem's hold ({hold})")
    length = m.history + cfg.branch.horizon
    if decisions - m.stride // hold * (length - 1) < 1:
        raise ValueError(f"branch.horizon {cfg.branch.horizon}: no window of {length} latents fits the corpus's "
                         f"{decisions} decision frames (choose branch.horizon <= "
                         f"{(decisions - 1) // (m.stride // hold) + 1 - m.history})")


class DecisionFrames:
    """One split of the corpus at the planner's decision frames (every ``hold``-th native frame,
    where the corpus and the planner change their action), with the frozen encoder's latents."""

    def __init__(self, model: WorldModel, dataset, split: str, hold: int) -> None:
        cfg = model.config
        self.idx = dataset.indices(split)
        self.hold, self.every = hold, cfg.stride // hold  # decision frames per latent step
        frames = np.ascontiguousarray(dataset.fields(self.idx)[:, ::hold], np.float32)
        self.states = torch.from_numpy(frames)  # (n, F, *state_shape)
        self.z = encode(model, self.states)  # (n, F, D)
        self.actions = torch.from_numpy(np.asarray(dataset.actions[self.idx], np.float64))  # (n, T)

    def n_starts(self, length: int) -> int:
        """Window starts (in decision frames) with room for ``length`` latents."""
        return self.z.shape[1] - self.every * (length - 1)

    def window(self, traj: torch.Tensor, start: torch.Tensor, length: int):
        """Latents (n, length, D) at the latent stride from decision frame ``start`` and the
        length - 1 latent-step actions between them (n, length - 1) float32."""
        frames = start[:, None] + self.every * torch.arange(length)
        native = start[:, None] * self.hold + torch.arange(self.hold * self.every * (length - 1))
        a = latent_step_actions(self.actions[traj[:, None], native], self.hold * self.every)
        return self.z[traj[:, None], frames], a.float()


class BranchWindows:
    """The stage's windows: K history latents, the actions, and the H future latents to predict."""

    def __init__(self, model: WorldModel, cfg: TrainConfig, frames: DecisionFrames, plant) -> None:
        self.model, self.cfg, self.frames, self.plant = model, cfg, frames, plant
        self.k, self.h = model.config.history, cfg.branch.horizon
        self.problem = get_problem(model.config.problem)
        check_fits(cfg, frames.z.shape[1], frames.hold)

    def corpus(self, n: int, gen: torch.Generator):
        """n corpus windows, some histories padded as at an episode's start (training's pad_prob)."""
        traj = torch.randint(self.frames.z.shape[0], (n,), generator=gen)
        start = torch.randint(self.frames.n_starts(self.k + self.h), (n,), generator=gen)
        z, a = self.frames.window(traj, start, self.k + self.h)
        n_pad = episode_start_pads(torch.rand(n, 2, generator=gen), self.k, self.cfg.pad_prob)
        z_ctx, a = pad_like_episode_start(z[:, :self.k], a, n_pad, self.model.config.pad_action)
        return z_ctx, a, z[:, self.k:]

    @torch.no_grad()
    def branches(self, n: int, gen: torch.Generator, early: float | None = None):
        """n branch windows: a corpus history (in a share ``early`` one of a trajectory's first
        K - 1 latents, the history padded from the initial state as the planner pads it), then
        held noisy actions, the future simulated by the plant -> (z_ctx, a, z_future, future states)."""
        b, k, h, fr = self.cfg.branch, self.k, self.h, self.frames
        early = b.early if early is None else early
        traj = torch.randint(fr.z.shape[0], (n,), generator=gen)
        start = torch.randint(fr.n_starts(k + h), (n,), generator=gen)
        # the current latent is the seen-th of the episode (seen < K - 1: a padded history)
        seen = torch.randint(k - 1, (n,), generator=gen) if k > 1 else torch.zeros(n, dtype=torch.long)
        n_pad = torch.where(torch.rand(n, generator=gen) < early, k - 1 - seen, 0)
        start = torch.where(n_pad > 0, 0, start)
        z, a = fr.window(traj, start, k + h)
        src = (torch.arange(k + h - 1)[None] - n_pad[:, None]).clamp(min=0)  # shifted right by n_pad
        z_hist = torch.gather(z[:, :k], 1, src[:, :k, None].expand(-1, -1, z.shape[2]))
        z_ctx, a = pad_like_episode_start(z_hist, torch.gather(a, 1, src), n_pad, self.model.config.pad_action)
        half = self.model.config.action_half_range
        scale = half * (b.sigma_min + (b.sigma_max - b.sigma_min) * torch.rand(n, 1, generator=gen))
        base = torch.where(torch.rand(n, 1, generator=gen) < b.open_loop, self.problem.a_ref, a[:, k - 1:])
        a[:, k - 1:] = (base + scale * torch.randn(n, h, generator=gen)).clamp(self.problem.action_low,
                                                                              self.problem.action_high)
        now = start + fr.every * (k - 1 - n_pad)
        state = self.plant.start(None, fr.states[traj, now].double().numpy())
        future = []
        for j in range(h):
            for _ in range(fr.hold * fr.every):  # full native steps, each latent step's action held
                state = self.plant.step(state, a[:, k - 1 + j].double().numpy(), 0)
            future.append(self.plant.frames(state))
        future = torch.from_numpy(np.stack(future, 1).astype(np.float32))
        return z_ctx, a, encode(self.model, future), future

    def many(self, n: int, gen: torch.Generator, early: float | None = None):
        """:meth:`branches` in batches of at most ``ENCODE_BATCH``, concatenated."""
        parts = [self.branches(min(ENCODE_BATCH, n - i), gen, early) for i in range(0, n, ENCODE_BATCH)]
        return tuple(torch.cat(x) for x in zip(*parts))

    def pool(self, r: int):
        """Pool ``r`` of branch windows (``branch.pool`` of them, simulated and encoded once, drawn
        from for ``branch.pool_steps`` steps), from the seed and r alone."""
        if getattr(self, "_pool", (None,))[0] != r:
            gen = torch.Generator().manual_seed(((self.cfg.seed * 1_000_003 + r) * 1024 + 1021) % (2**63))
            self._pool = (r, self.many(self.cfg.branch.pool, gen)[:3])
        return self._pool[1]

    def draw(self, n: int, gen: torch.Generator, step: int):
        """The batch of update ``step``: corpus windows, then ``branch_fraction`` of n branch windows
        from the step's pool."""
        b = self.cfg.branch
        m = round(n * b.branch_fraction)
        pool = self.pool((step - self.cfg.main_steps) // b.pool_steps)
        pick = torch.randint(b.pool, (m,), generator=gen)
        parts = [self.corpus(n - m, gen), tuple(x[pick] for x in pool)]
        return tuple(torch.cat(x) for x in zip(*parts))


def stage_lr(step: int, cfg: TrainConfig) -> float:
    """The stage's learning rate before its update number ``step`` (counted over the whole run):
    cosine from ``branch.lr`` to 0."""
    i, n = step - cfg.main_steps, cfg.branch.steps
    return cfg.branch.lr * 0.5 * (1 + math.cos(math.pi * i / n))


def stage_loss(model: WorldModel, batch) -> torch.Tensor:
    z_ctx, a, z_future = batch
    k = model.config.history
    return rollout_loss(model.rollout(z_ctx, a[:, :k - 1], a[:, k - 1:]), z_future)


def freeze_all_but_predictor(model: WorldModel) -> list[torch.nn.Parameter]:
    """The stage trains the predictor alone: the rest keeps the main stages' weights."""
    for p in (*model.encoder.parameters(), *model.action_decoder.parameters()):
        p.requires_grad_(False)
    return list(model.predictor.parameters())


@torch.no_grad()
def validate(model: WorldModel, val) -> dict[str, float]:
    """Rollout errors on fixed validation windows: corpus, branches, and first plans' branches."""
    return {f"val/branch_{name}": float(stage_loss(model, batch)) for name, batch in val.items()}


def validation_windows(model: WorldModel, cfg: TrainConfig, dataset, plant) -> dict:
    """Fixed windows of the validation trajectories (their own seed)."""
    windows = BranchWindows(model, cfg, DecisionFrames(model, dataset, "val", get_problem(cfg.model.problem).hold),
                            plant)
    gen = torch.Generator().manual_seed(cfg.seed + 7907)
    n = cfg.val_windows
    return {"corpus": windows.corpus(n, gen), "branches": windows.many(n, gen)[:3],
            "first_plans": windows.many(n, gen, early=1.0)[:3]}


@torch.no_grad()
def fit_field_readout(model: WorldModel, cfg: TrainConfig, dataset, windows: BranchWindows):
    """The per-step field readout over the stage's horizon, fitted as ``probe fit`` fits it (the
    corpus rollouts of :func:`pdejepa.plan.probe_data.readout_split`) plus the predictions of
    ``branch.readout_branches`` fresh branch windows (80 % fitted, 20 % choosing the ridge), so
    that it also reads candidates that do not follow the state. ``model`` is the saved
    checkpoint's (its id names the readout's weights)."""
    from pdejepa.plan.probe import LinearProbe
    from pdejepa.plan.probe_data import dataset_rollout_latents, readout_split, readout_targets

    target = readout_targets("field", get_problem(cfg.model.problem))
    fit, choose, test = (dataset_rollout_latents(model, dataset, ix, target, cfg.branch.horizon)
                         for ix in readout_split(dataset))
    n, k = cfg.branch.readout_branches, model.config.history
    z_ctx, a, _, future = windows.many(n, torch.Generator().manual_seed(cfg.seed + 7901))
    pred = model.rollout(z_ctx, a[:, :k - 1], a[:, k - 1:])
    m = round(0.8 * n)
    probe = LinearProbe.fit(torch.cat([fit[0], pred[:m]]), torch.cat([fit[1].float(), future[:m]]),
                            torch.cat([choose[0], pred[m:]]), torch.cat([choose[1].float(), future[m:]]),
                            "field", model.checkpoint_id, per_step=True)
    return probe.with_test_score(*test)
