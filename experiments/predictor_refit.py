"""Refit a world model's predictor on its frozen encoder, over a longer horizon (an experiment;
docs/transport_control.md, "A predictor refitted on the frozen encoder").

  python experiments/predictor_refit.py CKPT OUT [--horizon H] [--steps N] [--lr LR] [--batch B]
      [--data PATH] [--seed S] [--branches N --branch-sigma-min S0 --branch-sigma S1 --branch-fraction F
       --branch-open-loop P --branch-early E --readout-branches M] [--branch-group G --contrast W]
      [--masked-history Q --masked-missing LO HI] [--widen W]

Training encodes the K history frames masked and rolls the predictor over the training horizon;
the planner encodes its history unmasked and rolls over its own horizon. Here the encoder is
frozen, every corpus frame is encoded once, unmasked, and the predictor alone is trained on the
rollout loss over H latent steps (episode-start padding as in training), so that its training
windows are the planner's. With --branches N, a fraction F of each batch are branch windows: a
corpus history, then the corpus's latent actions (in a fraction P of them a_ref) plus held noise
~ U(S0, S1) in scale, their futures simulated by the exact plant (the transport PDE's). Nothing
else changes: encoder, action decoder and configs are copied; OUT is a checkpoint directory (weights in safetensors; meta.json the source's, plus the refit's
arguments, the source's SHA-256 and the validation errors under `predictor_refit`). With
--readout-branches M it also holds the per-step field readout over H, fitted on the corpus
rollouts `pdejepa probe fit` uses plus M fresh branch windows (else fit it with `probe fit`).
With --branch-early E a fraction E of the branch windows start at an episode's first plans: the
current state one of a trajectory's first K - 1 latent frames (the initial state included), the
history padded as the planner pads it, which no corpus window's current frame is.
With --branch-group G the branch windows come in groups of G sharing a history, base actions and
noise scale, as the candidates of one plan do; --contrast W adds W times the rollout loss on the
group-centred futures (what tells the candidates apart, which the plain loss weighs beside the
much larger part that the history predicts), and the validation's contrast error is printed.
With --masked-history Q, a fraction Q of the windows (corpus and branch) read their history
through a missing-node mask fixed per trajectory (a hidden fraction ~ U(LO, HI)), as a corrupted
sensor measures it, while their futures stay the clean latents the planner's cost reads.
With --widen W the predictor's hidden layers are first widened to W units each without changing
what it computes (the new units' incoming weights drawn as a fresh layer's, their outgoing weights
zero), so that the refit continues from the source's function with more capacity; OUT's model
config records the new widths. Prints the validation rollout error per latent step before and after.
"""
import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import torch

from pdejepa.checkpoint import load_checkpoint, save_checkpoint
from pdejepa.corruption import Corruption, Sensor
from pdejepa.data.actions import latent_step_actions
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.plan.probe_data import readout_split, readout_targets
from pdejepa.model.predictor import ResidualPredictor
from pdejepa.model.world_model import WorldModel, resolve_checkpoint
from pdejepa.plan.probe import LinearProbe
from pdejepa.plan.probe_data import dataset_rollout_latents
from pdejepa.problem import get_problem
from pdejepa.train.losses import rollout_loss
from pdejepa.train.objective import episode_start_pads, pad_like_episode_start


def widen_predictor(model, width, gen):
    """Widens ``model``'s predictor (in place) to ``width`` units in each hidden layer, its function
    unchanged: a new unit's incoming weights and bias are drawn as nn.Linear draws a fresh layer's
    (uniform within 1/sqrt(fan_in)), its outgoing weights are zero, so the next layer reads the old
    units as before and the new ones start contributing as training moves their outgoing weights."""
    old = [m for m in model.predictor.net if isinstance(m, torch.nn.Linear)]
    if any(width < m.out_features for m in old[:-1]):
        raise ValueError(f"--widen {width} is narrower than the predictor's hidden layers "
                         f"{[m.out_features for m in old[:-1]]}")
    model.config = dataclasses.replace(model.config, predictor_hidden=(width,) * (len(old) - 1))
    wide = ResidualPredictor(model.config)
    new = [m for m in wide.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for o, n in zip(old, new):
            bound = 1 / math.sqrt(n.in_features)
            n.weight.uniform_(-bound, bound, generator=gen)
            n.bias.uniform_(-bound, bound, generator=gen)
            n.weight[:, o.in_features:] = 0  # outgoing weights of the new units below
            n.weight[:o.out_features, :o.in_features] = o.weight
            n.bias[:o.out_features] = o.bias
    model.predictor = wide


def node_masks(n, grid, missing, seed):
    """n masks of ``grid`` (1 = observed), fixed over a trajectory: trajectory i hides a fraction
    ~ U(*missing) of its points, drawn by the evaluation's own missing-node :class:`Sensor`, level
    and mask from ``np.random.default_rng([seed, i])``."""
    masks = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        mask = Sensor.from_streams(Corruption(missing=rng.uniform(*missing)), [rng], (*grid, 1)).mask
        masks.append(np.ones(grid) if mask is None else mask[0])  # None: a level that hides nothing
    return torch.tensor(np.stack(masks), dtype=torch.float32)


@torch.no_grad()
def encode_corpus(model, data, idx, batch=2048, missing=None, seed=0):
    """Latents of every frame of trajectories idx: (n, T+1, D) float32; unmasked, or with
    ``missing`` = (lo, hi) each trajectory measured through one fixed :func:`node_masks` mask
    (hidden nodes zeroed and flagged, as the sensor reports them)."""
    fields = torch.from_numpy(np.ascontiguousarray(data.fields(idx), np.float32))
    masks = None
    if missing is not None:
        per_traj = node_masks(len(idx), fields.shape[2:-1], missing, seed)
        masks = per_traj[:, None].expand(*fields.shape[:-1]).reshape(-1, *fields.shape[2:-1])
    flat = fields.reshape(-1, *fields.shape[2:])
    if masks is not None:
        flat = flat * masks[..., None]
    z = torch.cat([model.encode(flat[i:i + batch], None if masks is None else masks[i:i + batch])
                   for i in range(0, len(flat), batch)])
    return z.reshape(*fields.shape[:2], -1)


class Windows:
    """Windows of K + H latents ``stride`` frames apart and their latent-step actions;
    ``z_masked``, the same frames encoded through missing-node masks, for masked histories."""

    def __init__(self, z, actions, k, h, stride, z_masked=None):
        self.z, self.k, self.h, self.stride, self.z_masked = z, k, h, stride, z_masked
        self.actions = torch.from_numpy(np.asarray(actions, np.float64))
        self.n_starts = z.shape[1] - stride * (k + h - 1)
        if self.n_starts < 1:
            raise ValueError(f"no window of {k + h} latents at stride {stride} fits {z.shape[1]} frames")

    def get(self, traj, start, masked=None):
        """``masked`` (n,) bool: rows whose K history latents are the masked encodings (the
        future's stay clean: the planner reads clean predictions)."""
        frames = start[:, None] + self.stride * torch.arange(self.k + self.h)
        z = self.z[traj[:, None], frames]
        if masked is not None:
            hist = self.z_masked[traj[:, None], frames[:, :self.k]]
            z[:, :self.k] = torch.where(masked[:, None, None], hist, z[:, :self.k])
        steps = start[:, None] + torch.arange(self.stride * (self.k + self.h - 1))
        a = latent_step_actions(self.actions[traj[:, None], steps].numpy(), self.stride)
        return z, torch.from_numpy(a.astype(np.float32))

    def sample(self, b, gen, masked_fraction=0.0):
        traj = torch.randint(self.z.shape[0], (b,), generator=gen)
        start = torch.randint(self.n_starts, (b,), generator=gen)
        masked = torch.rand(b, generator=gen) < masked_fraction if masked_fraction > 0 else None
        return self.get(traj, start, masked)

    def all(self):
        traj, start = torch.meshgrid(torch.arange(self.z.shape[0]), torch.arange(self.n_starts), indexing="ij")
        return self.get(traj.flatten(), start.flatten())


@torch.no_grad()
def branch_windows(model, data, windows, idx, n, sigma_min, sigma_max, gen, *, open_loop=0.0, masked_fraction=0.0,
                   group=1, early=0.0):
    """n windows whose K history latents and actions are the corpus's and whose H future actions
    are the corpus's latent actions plus held noise of a per-window scale ~ U(sigma_min, sigma_max),
    the futures simulated by the exact plant: actions that do not follow the state, as the
    planner's candidates do not. In a fraction ``open_loop`` of them the noise is added to the
    problem's a_ref instead (the planner's first plan, far from a feedback corpus's actions where
    the state is large); in a fraction ``masked_fraction`` the history latents are the masked
    encodings. With ``group`` G > 1 they come in n / G consecutive groups that share everything
    (history, base actions, noise scale, mask) but the noise: the candidates of one plan. In a
    fraction ``early`` the current state is one of the trajectory's first K - 1 latent frames (its
    initial state included) and the history is padded as the planner pads it at an episode's start
    (``WorldModel.pad_history``): the first plans, which start from states a corpus window's
    current frame never is.
    -> (z (n, K+H, D), a (n, K+H-1), the future states (n, H, nx, 1))."""
    from pdejepa.problems.transport1d import solver as tp

    k, h, s = windows.k, windows.h, windows.stride
    if n % group:
        raise ValueError(f"{n} branch windows do not split into groups of {group}")
    g = n // group

    def shared(x):  # one draw per group, repeated for its members
        return x.repeat_interleave(group, 0)

    traj = shared(torch.randint(windows.z.shape[0], (g,), generator=gen))
    start = shared(torch.randint(windows.n_starts - 1, (g,), generator=gen))  # the future ends before the last step
    masked = shared(torch.rand(g, generator=gen) < masked_fraction) if masked_fraction > 0 else None
    shift = torch.zeros(n, dtype=torch.long)  # history latents before the episode's start
    if early > 0:  # (no draw otherwise, as for open_loop)
        seen = shared(torch.randint(k - 1, (g,), generator=gen))  # latents seen before the current one
        shift = torch.where(shared(torch.rand(g, generator=gen)) < early, k - 1 - seen, 0)
        start = torch.where(shift > 0, 0, start)
    z, a = windows.get(traj, start, masked)
    if early > 0:  # shift the window right by `shift` latent steps, then pad those as training does
        src = (torch.arange(k + h - 1)[None] - shift[:, None]).clamp(min=0)
        z_hist = torch.gather(z[:, :k], 1, src[:, :k, None].expand(-1, -1, z.shape[2]))
        z_hist, a = pad_like_episode_start(z_hist, torch.gather(a, 1, src), shift, model.config.pad_action)
        z = torch.cat([z_hist, z[:, k:]], 1)
    scale = sigma_min + (sigma_max - sigma_min) * shared(torch.rand(g, 1, generator=gen))
    box = get_problem(model.config.problem)
    base = a[:, k - 1:]
    if open_loop > 0:  # (no draw otherwise: refits without it stay bit for bit what they were)
        base = torch.where(shared(torch.rand(g, 1, generator=gen)) < open_loop, box.a_ref, base)
    a[:, k - 1:] = (base + scale * torch.randn(n, h, generator=gen)).clamp(box.action_low, box.action_high)
    now = (start + s * (k - 1 - shift)).numpy()
    u = np.asarray(data.window_frames(idx[traj.numpy()], now, 1, 1), np.float64)[:, 0, :, 0]  # the current states
    sim, frames = tp.solver(), []
    for j in range(h):
        for _ in range(s):
            u = sim.step(u, a[:, k - 1 + j].double().numpy(), 0)  # full steps (the Gym's last step is shorter)
        frames.append(u)
    fut = torch.tensor(np.stack(frames, 1)[..., None], dtype=torch.float32)
    flat = fut.reshape(-1, *fut.shape[2:])
    z_fut = torch.cat([model.encode(flat[i:i + 2048]) for i in range(0, len(flat), 2048)]).reshape(n, h, -1)
    return torch.cat([z[:, :k], z_fut], 1), a, fut


@torch.no_grad()
def fit_field_readout(model, data, windows, idx, n, sigma_min, sigma_max, gen, horizon, **branching):
    """The per-step field readout of the refitted ``model``, fitted as ``pdejepa probe fit`` fits
    it (the corpus rollouts of :func:`readout_split`) plus the predictions of n fresh branch
    windows (80 % fitted, 20 % choosing the ridge with the corpus's), so that it also reads the
    latents of candidates that do not follow the state, as the planner's do not.
    -> (the readout scored on the corpus's validation trajectories, its R^2 on the chosen branches)."""
    target = readout_targets("field", get_problem(model.config.problem))
    fit, choose, test = (dataset_rollout_latents(model, data, ix, target, horizon)
                         for ix in readout_split(data))
    z, a, future = branch_windows(model, data, windows, idx, n, sigma_min, sigma_max, gen, **branching)
    k = windows.k
    pred = torch.cat([model.rollout(z[i:i + 2048, :k], a[i:i + 2048, :k - 1], a[i:i + 2048, k - 1:])
                      for i in range(0, n, 2048)])
    m = round(0.8 * n)
    probe = LinearProbe.fit(torch.cat([fit[0], pred[:m]]), torch.cat([fit[1].float(), future[:m]]),
                            torch.cat([choose[0], pred[m:]]), torch.cat([choose[1].float(), future[m:]]),
                            "field", model.checkpoint_id, per_step=True)
    return probe.with_test_score(*test), probe.score(pred[m:], future[m:])


def rollout_error(model, z, a, k):
    """Mean squared latent error per rollout step (H,)."""
    pred = model.rollout(z[:, :k], a[:, :k - 1], a[:, k - 1:])
    return (pred - z[:, k:]).pow(2).sum(-1).mean(0)


def group_centred(x, group):
    """x (n, ...) in consecutive groups of ``group``, less each group's mean: what candidates of one
    plan differ by."""
    x = x.reshape(-1, group, *x.shape[1:])
    return (x - x.mean(1, keepdim=True)).flatten(0, 1)


def contrast_error(model, z, a, k, group):
    """Squared error of the group-centred rollout per step, relative to the centred truth's
    squared norm (H,): 1 means the predictor reads none of what tells one plan's candidates apart."""
    pred = model.rollout(z[:, :k], a[:, :k - 1], a[:, k - 1:])
    truth = group_centred(z[:, k:], group)
    return (group_centred(pred, group) - truth).pow(2).sum(-1).mean(0) / truth.pow(2).sum(-1).mean(0)


@torch.no_grad()
def report_branches(model, first_plans, groups, k, group, when):
    """Print the validation rollout error of first-plan branch windows per step and, for groups,
    the contrast error."""
    print(f"val error of first-plan branches per step, {when}:", rounded(rollout_error(model, *first_plans, k)))
    if group > 1:
        print(f"val contrast error per step, {when}:", rounded(contrast_error(model, *groups, k, group)))


def rounded(x):
    return [round(float(v), 3) for v in x]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("out")
    p.add_argument("--horizon", type=int, default=10)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--pad-prob", type=float, default=0.1)
    p.add_argument("--data", default="data/transport1d-paper.h5")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--branches", type=int, default=0, help="windows with perturbed, simulated futures")
    p.add_argument("--branch-sigma", type=float, default=4.0, help="largest noise scale")
    p.add_argument("--branch-sigma-min", type=float, default=0.5)
    p.add_argument("--branch-fraction", type=float, default=0.5, help="of each batch")
    p.add_argument("--branch-open-loop", type=float, default=0.0,
                   help="fraction of branch windows whose noise is added to a_ref, not to the corpus's actions")
    p.add_argument("--branch-early", type=float, default=0.0,
                   help="fraction of branch windows that start at an episode's first plans, the history padded")
    p.add_argument("--branch-group", type=int, default=1,
                   help="branch windows come in groups of this many sharing a start and differing in noise only")
    p.add_argument("--contrast", type=float, default=0.0,
                   help="weight of the loss on the group-centred rollouts (what the planner compares); needs --branch-group > 1")
    p.add_argument("--masked-history", type=float, default=0.0,
                   help="fraction of windows whose history is encoded through a missing-node mask")
    p.add_argument("--masked-missing", type=float, nargs=2, default=(0.05, 0.35), metavar=("LO", "HI"),
                   help="the hidden fraction of a masked trajectory's nodes ~ U(LO, HI)")
    p.add_argument("--readout-branches", type=int, default=0,
                   help="also fit OUT's per-step field readout, on corpus rollouts and this many fresh branch windows")
    p.add_argument("--widen", type=int, default=0, help="widen the predictor's hidden layers to this many units first")
    args = p.parse_args()
    lo, hi = args.masked_missing
    if not (0 <= args.masked_history <= 1 and 0 <= lo <= hi < 1):
        p.error(f"need 0 <= --masked-history <= 1 and 0 <= LO <= HI < 1, got {args.masked_history} and {lo} {hi}")
    group, m_branch = args.branch_group, round(args.batch * args.branch_fraction)
    if group > 1 and not (args.branches and args.branches % group == 0 and m_branch % group == 0):
        p.error(f"--branch-group {group} needs --branches and the batch's {m_branch} branch windows in whole groups")
    if not 0 <= args.branch_early <= 1 or (args.branch_early and not args.branches):
        p.error(f"--branch-early needs --branches and a fraction in [0, 1], got {args.branch_early}")
    if args.contrast and group < 2:
        p.error("--contrast needs --branch-group > 1")
    torch.manual_seed(args.seed)
    src = resolve_checkpoint(args.checkpoint)
    model = WorldModel.load(src)
    if args.widen:
        widen_predictor(model, args.widen, torch.Generator().manual_seed(args.seed + 4))
    cfg, k = model.config, model.config.history
    data = TrajectoryDataset(args.data)
    t0 = time.time()
    tr, va = data.indices("train"), data.indices("val")
    sets = {name: Windows(encode_corpus(model, data, idx), data.actions[idx], k, args.horizon, cfg.stride)
            for name, idx in (("train", tr), ("val", va))}
    print(f"encoded {len(tr)} + {len(va)} trajectories in {time.time() - t0:.0f} s", flush=True)
    if args.masked_history:
        sets["train"].z_masked = encode_corpus(model, data, tr, missing=args.masked_missing, seed=args.seed + 3)
        print(f"encoded the training trajectories through missing-node masks ({time.time() - t0:.0f} s)", flush=True)
    if args.branches:
        branching = dict(open_loop=args.branch_open_loop, early=args.branch_early)
        bz, ba, _ = branch_windows(model, data, sets["train"], tr, args.branches, args.branch_sigma_min, args.branch_sigma,
                                torch.Generator().manual_seed(args.seed + 1), masked_fraction=args.masked_history,
                                group=group, **branching)
        print(f"{args.branches} branch windows simulated and encoded ({time.time() - t0:.0f} s)", flush=True)
        # held-out branch windows of the validation trajectories: first plans (the history padded
        # from the initial state) and, with --branch-group, groups for the contrast error
        vf = branch_windows(model, data, sets["val"], va, 512, args.branch_sigma_min, args.branch_sigma,
                            torch.Generator().manual_seed(args.seed + 6), open_loop=args.branch_open_loop, early=1.0)[:2]
        vb = branch_windows(model, data, sets["val"], va, 256 * group, args.branch_sigma_min, args.branch_sigma,
                            torch.Generator().manual_seed(args.seed + 5), group=group, **branching)[:2] \
            if group > 1 else None
        report_branches(model, vf, vb, k, group, "before")
    zv, av = sets["val"].all()
    persist = (zv[:, k:] - zv[:, k - 1:k]).pow(2).sum(-1).mean(0)
    print("val error of holding z_t, per step:", rounded(persist))
    with torch.no_grad():
        print("val rollout error per step, before:", rounded(rollout_error(model, zv, av, k)))
    for prm in (*model.encoder.parameters(), *model.action_decoder.parameters()):
        prm.requires_grad_(False)
    opt = torch.optim.AdamW(model.predictor.parameters(), lr=args.lr, weight_decay=0.0)
    gen = torch.Generator().manual_seed(args.seed)
    m = m_branch
    model.train()
    for step in range(args.steps):
        lr = args.lr * 0.5 * (1 + math.cos(math.pi * step / args.steps))
        for g in opt.param_groups:
            g["lr"] = lr
        z, a = sets["train"].sample(args.batch, gen, args.masked_history)
        if args.branches:
            if group > 1:  # whole groups
                pick = (group * torch.randint(args.branches // group, (m // group, 1), generator=gen)
                        + torch.arange(group)).flatten()
            else:
                pick = torch.randint(args.branches, (m,), generator=gen)
            z, a = torch.cat([z[m:], bz[pick]]), torch.cat([a[m:], ba[pick]])
        u = torch.rand(args.batch, 2, generator=gen)
        if group > 1:  # a group's members are padded alike, so that they differ in their actions only
            u[-m:] = u[-m::group].repeat_interleave(group, 0)
        n_pad = episode_start_pads(u, k, args.pad_prob)
        z_ctx, a = pad_like_episode_start(z[:, :k], a, n_pad, cfg.pad_action)
        pred = model.rollout(z_ctx, a[:, :k - 1], a[:, k - 1:])
        loss = rollout_loss(pred, z[:, k:])
        if args.contrast:
            loss = loss + args.contrast * rollout_loss(group_centred(pred[-m:], group), group_centred(z[-m:, k:], group))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 500 == 0 or step == args.steps - 1:
            print(f"step {step} loss {loss.item():.4f} lr {lr:.2e} ({time.time() - t0:.0f} s)", flush=True)
    model.eval()
    with torch.no_grad():
        err = rollout_error(model, zv, av, k)
    print("val rollout error per step, after:", rounded(err))
    if args.branches:
        report_branches(model, vf, vb, k, group, "after")
    _, meta = load_checkpoint(src)
    meta = {k_: v for k_, v in meta.items() if k_ not in ("train_state_sha256", "optim_param_groups")}
    meta["model_config"] = model.config.to_dict()
    meta["predictor_refit"] = {**vars(args), "source_sha256": meta["model_sha256"],
                               "val_rollout_error": err.tolist()}
    save_checkpoint(Path(args.out), model.state_dict(), meta)
    print(f"wrote {args.out}")
    if args.readout_branches:
        refitted = WorldModel.load(args.out)  # its checkpoint id names the readout's weights
        readout, r2_branches = fit_field_readout(
            refitted, data, sets["train"], tr, args.readout_branches, args.branch_sigma_min, args.branch_sigma,
            torch.Generator().manual_seed(args.seed + 2), args.horizon, open_loop=args.branch_open_loop,
            early=args.branch_early)
        readout.save(args.out)
        print(f"field readout: R^2 {readout.info.r2_validation:.4f} (choosing set), {readout.info.r2_test:.4f} "
              f"(corpus validation trajectories), {r2_branches:.4f} (chosen branch windows)")


if __name__ == "__main__":
    main()
