"""Planner and readout variants tried on the transport PDE (docs/transport_control.md, "Costs" and
"The default point and its ceiling"), each a `pdejepa evaluate` of `stabilise-field` with one piece swapped:

  python experiments/transport_variants.py mlp-readout CKPT {raw,symlog} HIDDEN EVALUATE_ARGS...
      an MLP field readout (latent + step one-hot -> u, or -> sign(u) log(1 + |u|)) fitted on the
      rollout latents of 1,000 training trajectories, instead of the per-step linear one;
  python experiments/transport_variants.py symlog-readout CKPT EVALUATE_ARGS...
      a per-step linear readout of sign(u) log(1 + |u|): the field cost on the encoder's scale;
  python experiments/transport_variants.py every-step CKPT EVALUATE_ARGS...
      the stride-2 model replanned every control step (history latents `stride` steps apart);
  python experiments/transport_variants.py ensemble CKPT1,CKPT2,... EVALUATE_ARGS...
      the mean of the models' field costs (each model with its own field readout);
  python experiments/transport_variants.py encoder-readout CKPT
      a ridge readout of the current state from its own latent (no rollout), fitted on half the
      frames of 600 corpus trajectories: R^2 and median relative error by ||u||, on the other half;
  python experiments/transport_variants.py exact-stride S EVALUATE_ARGS...
      true-model MPPI planned as the stride-S model plans: each candidate value held S control steps,
      replanned every S steps, the cost reading the state after each held value (--horizon counts
      planner steps), i.e. the JEPA controller's ceiling with a perfect model;
  python experiments/transport_variants.py ranking CKPT H
      how well the model ranks a planner's candidates: the stride-S true-model MPPI at H acts on the
      tuning seeds 100..109, and at each of its plans the model (its field readout fitted per step for
      H) and the exact plant score the same 256 candidates (its nominal plan + sigma noise); printed:
      the mean Spearman correlation of the two costs, and how often the MPPI update the model's
      weights make lowers the true cost below the nominal's, against the true weights' update (no
      control loop of the model's own); and the rho of the model's readout applied to the encoded exact
      futures (no ceiling: the readouts are fitted on predicted latents, not on encoded ones);
  python experiments/transport_variants.py pushes CKPT H SEED,SEED,...
      at each episode's first step, the model's and the exact plant's cost of one held first push
      a0 = 0, 2, 5, 10, 15, 20 then a_ref (which push each thinks best), and the profile RMS by
      latent step under a0 = 0 and 15, true against decoded from the prediction;
  python experiments/transport_variants.py growth CKPT RESULTS_DIR SEED
      along one episode of RESULTS_DIR, scaled by alpha (the plant is linear, so alpha u under
      alpha U is exact): the decoded norm under zero action and the response to a +5 alpha step,
      predicted against true.

EVALUATE_ARGS are `pdejepa evaluate`'s, e.g. --seeds 100-109 --out out/variants/mlp. These reach
into the controller (they are experiments, not features); the numbers they gave are in the docs.
"""
import math
import sys

import numpy as np
import torch

import pdejepa.eval.registry as registry
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.plan.probe_data import readout_targets
from pdejepa.plan.costs import Readouts
from pdejepa.plan.mppi import solve
from pdejepa.plan.probe import LinearProbe, r2_score
from pdejepa.plan.probe_data import dataset_rollout_latents
from pdejepa.plan.operating_point import operating_points
from pdejepa.problem import get_problem

DATA = "data/transport1d-paper.h5"
FIELD_SHAPE = (100, 1)


def symlog(y):
    return torch.sign(y) * torch.log1p(y.abs())


def symexp(y):
    return torch.sign(y) * torch.expm1(y.abs())


def readout_sets(model, horizon=5, n_train=1000):
    """(fit, validation, held-out) rollout latents and fields (n, H, 100) of the corpus."""
    data = TrajectoryDataset(DATA, in_memory=False)
    train = sorted(int(i) for i in data.indices("train"))[:n_train]
    val = sorted(int(i) for i in data.indices("val"))
    target = readout_targets("field", get_problem("transport1d"))
    sets = [dataset_rollout_latents(model, data, idx, target, horizon) for idx in (train[:800], train[800:], val)]
    return [(z, y.reshape(*y.shape[:2], -1)) for z, y in sets]


class MLPReadout(torch.nn.Module):
    """latents (..., H, D) -> fields (..., H, 100): an MLP of the normalised latent and the step."""

    def __init__(self, mu, sd, steps, hidden, bound, symlog_target):
        super().__init__()
        self.register_buffer("mu", mu)
        self.register_buffer("sd", sd)
        d = mu.shape[-1]
        self.net = torch.nn.Sequential(torch.nn.Linear(d + steps, hidden), torch.nn.GELU(),
                                       torch.nn.Linear(hidden, hidden), torch.nn.GELU(), torch.nn.Linear(hidden, 100))
        self.steps, self.bound, self.symlog_target = steps, bound, symlog_target

    def raw(self, z):
        h = z.shape[-2]
        onehot = torch.eye(self.steps, dtype=z.dtype, device=z.device)[:h].expand(*z.shape[:-1], self.steps)
        return self.net(torch.cat([(z - self.mu) / self.sd, onehot], -1))

    def forward(self, z):
        y = self.raw(z)
        return symexp(y.clamp(-self.bound, self.bound)) if self.symlog_target else y


def fit_mlp(model, target, hidden, iters=6000):
    torch.manual_seed(0)
    (zt, yt), _, (zv, yv) = readout_sets(model)
    y_fit = symlog(yt) if target == "symlog" else yt
    flat = zt.reshape(-1, zt.shape[-1])
    net = MLPReadout(flat.mean(0), flat.std(0) + 1e-6, zt.shape[1], hidden, float(y_fit.abs().max()) + 0.5,
                     target == "symlog")
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, iters)
    for _ in range(iters):
        b = torch.randint(0, zt.shape[0], (512,))
        loss = (net.raw(zt[b]) - y_fit[b]).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    net.requires_grad_(False).eval()
    with torch.no_grad():
        pred = net(zv)
    print("MLP readout R^2 (held-out, per step):", [round(r2_score(pred[:, h], yv[:, h], 100), 3) for h in range(5)])
    return net


def fit_symlog_linear(model):
    (z1, y1), (z2, y2), (zv, yv) = readout_sets(model)
    probe = LinearProbe.fit(z1, symlog(y1), z2, symlog(y2), "field", model.checkpoint_id, per_step=True)
    pred = probe(zv.float()).reshape(yv.shape)
    print("symlog-field readout R^2 (held-out, symlog units, per step):",
          [round(r2_score(pred[:, h], symlog(yv[:, h]), 100), 3) for h in range(5)])
    return probe


def with_field_readout(readout, note):
    registry.load_readouts = lambda ckpt, model, point, variant="clean": Readouts(readout, FIELD_SHAPE, {}, {"field": note})


class EveryStep(LatentMPPIController):
    """Replans every control step: the runner holds 1 step, the model's history latents are
    ``stride`` control steps apart and its history actions the means of their windows."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.model_stride, self.stride = self.stride, 1  # self.stride is the runner's hold

    def reset(self, target, n_episodes):
        super().reset(target, n_episodes)
        self.z_all, self.a_all = [], []

    def _cost(self, t):  # the goal frames and the cost's step weight are the model's stride apart
        self.stride = self.model_stride
        try:
            return super()._cost(t)
        finally:
            self.stride = 1

    @torch.inference_mode()
    def act(self, measurement, t, mask=None):
        z = self.model.encode(torch.as_tensor(measurement, dtype=torch.float32))
        if self.last_action is not None:
            self.a_all.append(self.last_action)
        self.z_all.append(z)
        k, s = self.model.config.history, self.model_stride
        ids = list(range(t, -1, -s))[:k][::-1]  # control steps of the history latents, oldest first
        actions = torch.stack(self.a_all, 1) if self.a_all else torch.zeros(len(z), 0)
        a_seen = torch.stack([actions[:, i:i + s].mean(1) for i in ids[:-1]], 1) if len(ids) > 1 else actions[:, :0]
        z_hist, a_hist = self.model.pad_history(torch.stack([self.z_all[i] for i in ids], 1), a_seen)
        result = solve(self.model.candidate_rollout(z_hist, a_hist), self._cost(t), self.plan, self.mppi, self.generator)
        self.plan = result.warm_start if t % s == s - 1 else result.plan  # shift once per latent step
        self.last_action = result.action
        return result.action.double().cpu().numpy()


def use_ensemble(checkpoints):
    """Plan on the concatenated latents of several models; the field readout returns each model's
    decoded field / sqrt(M), so that the (zero-goal) field cost is the mean of theirs."""
    loaded = [registry.load_model(c) for c in checkpoints]
    m, d = len(loaded), loaded[0][0].config.latent_dim
    parts = [slice(i * d, (i + 1) * d) for i in range(m)]

    class Ensemble(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.members = torch.nn.ModuleList([model for model, _ in loaded])
            self.config = self.members[0].config

        def encode(self, fields, mask=None):
            return torch.cat([model.encode(fields, mask) for model in self.members], -1)

        def pad_history(self, z, a):
            return self.members[0].pad_history(z, a)

        def candidate_rollout(self, z_hist, a_hist, dtype=None):
            fs = [model.candidate_rollout(z_hist[..., p], a_hist, dtype) for model, p in zip(self.members, parts)]
            return lambda actions: torch.cat([f(actions) for f in fs], -1)

    probes = [LinearProbe.load(ck, "field", model.checkpoint_id, d) for model, ck in loaded]

    def field(z):
        return torch.cat([probe(z[..., p]) for probe, p in zip(probes, parts)], -1) / math.sqrt(m)

    class Tiled(LatentMPPIController):
        def reset(self, target, n_episodes):
            super().reset(target, n_episodes)
            self.goals["field"] = self.goals["field"].repeat(1, m) / math.sqrt(m)

    ensemble = Ensemble().eval()
    registry.load_model = lambda checkpoint: (ensemble, loaded[0][1])
    registry.LatentMPPIController = Tiled
    with_field_readout(field, {"ensemble": checkpoints})


def encoder_readout(checkpoint):
    import h5py

    model, _ = registry.load_model(checkpoint)
    with h5py.File(DATA) as f:
        idx = np.sort(np.random.default_rng(0).choice(f["fields"].shape[0], 600, replace=False))
        frames = f["fields"][idx][:, ::model.config.stride].reshape(-1, *FIELD_SHAPE)
    with torch.no_grad():
        z = model.encode(torch.tensor(frames)).double().numpy()
    y = frames[..., 0].astype(np.float64)
    n, za = len(z) // 2, np.c_[z, np.ones(len(z))]
    w = np.linalg.solve(za[:n].T @ za[:n] + 1e-4 * np.eye(za.shape[1]), za[:n].T @ y[:n])
    pred, truth = za[n:] @ w, y[n:]
    r2 = 1 - ((pred - truth) ** 2).sum() / ((truth - truth.mean(0)) ** 2).sum()
    norms = np.linalg.norm(truth, axis=1)
    rel = np.linalg.norm(pred - truth, axis=1) / norms
    bins = ((0, 10), (10, 30), (30, 100), (100, np.inf))
    print(f"R^2 {r2:.4f}; median relative error {np.median(rel):.3f}; by ||u|| in {bins}:",
          [round(float(np.median(rel[(norms >= a) & (norms < b)])), 3) for a, b in bins])


def growth(checkpoint, results, seed):
    import json

    from pdejepa.problems.transport1d import solver as tp

    model, ckpt = registry.load_model(checkpoint)
    field = LinearProbe.load(ckpt, "field", model.checkpoint_id, model.config.latent_dim)
    episode = next(e for e in json.load(open(f"{results}/results.json"))["episodes"] if e["seed"] == seed)
    actions = np.array(episode["actions"], float).ravel()
    sim = tp.solver()
    states = [tp.gym_initial_states([seed]).astype(float)[0]]
    for j, a in enumerate(actions):
        states.append(sim.step(states[-1], np.float64(a), j))
    states, k, s, h = np.array(states), model.config.history, model.config.stride, 5

    def predicted(t, alpha, future):
        idx = [max(0, t - s * i) for i in range(k - 1, -1, -1)]
        z = model.encode(torch.tensor(alpha * states[idx][:, :, None], dtype=torch.float32))[None]
        a_seen = torch.tensor([alpha * actions[i:i + s].mean() for i in idx[:-1]], dtype=torch.float32)[None]
        with torch.no_grad():
            return field(model.rollout(z, a_seen, torch.tensor(future, dtype=torch.float32)[None])[:, None])[0, 0].numpy()

    def true(t, alpha, future):
        u, out = alpha * states[t], []
        for j in range(h):
            for i in range(s):
                u = sim.step(u, np.float64(future[j]), t + s * j + i)
            out.append(u)
        return np.array(out)

    for t in (10, 20):
        for alpha in (1.0, 0.5, 0.2):
            zero, step = np.zeros(h), np.full(h, 5.0 * alpha)
            pz, tz = predicted(t, alpha, zero), true(t, alpha, zero)
            pd, td = predicted(t, alpha, step) - pz, true(t, alpha, step) - tz
            print(f"t {t} alpha {alpha} ||u|| {alpha * np.linalg.norm(states[t]):.0f}: zero action ||u_h|| predicted "
                  f"{np.linalg.norm(pz, axis=1).round(0)} true {np.linalg.norm(tz, axis=1).round(0)}; +5 alpha step "
                  f"response predicted {np.linalg.norm(pd, axis=1).round(1)} true {np.linalg.norm(td, axis=1).round(1)}")


def exact_stride(stride):
    """Make `true-mppi` plan as a stride-``stride`` model does (TrueModelMPPI's ``stride``)."""
    import functools

    registry.TrueModelMPPI = functools.partial(registry.TrueModelMPPI, stride=stride)


def spearman(a, b):
    """Spearman correlation of each row of costs a (B, N) with the same row of b -> (B,)."""
    ra, rb = (torch.argsort(torch.argsort(c, 1), 1).double() for c in (a, b))
    return torch.stack([torch.corrcoef(torch.stack(pair))[0, 1] for pair in zip(ra, rb)])


def ranking(checkpoint, horizon, seeds=tuple(range(100, 110)), n=256):
    from pdejepa.eval.true_model import TrueModelMPPI
    from pdejepa.eval.runner import run_episodes
    from pdejepa.plan.mppi import MPPIConfig, weights
    from pdejepa.plan.operating_point import adjust_point

    problem = get_problem("transport1d")
    point = adjust_point(operating_points("transport1d")["stabilise-field"], horizon=horizon)
    jepa = registry.build_controller("stabilise-field", checkpoint, point=point, problem=problem)
    stride = jepa.stride
    rows = []

    class Judge(TrueModelMPPI):
        def reset(self, target, n_episodes):
            super().reset(target, n_episodes)
            jepa.reset(target, n_episodes)
            self.noise = torch.Generator().manual_seed(1)

        def act(self, measurement, t, mask=None):
            jepa._act(measurement, t, None, (len(measurement), torch.get_num_threads()))  # its history
            z_hist, a_hist = jepa.model.pad_history(jepa.z_seen, jepa.a_seen)
            eps = torch.randn((len(measurement), n, horizon), generator=self.noise, dtype=torch.float64)
            cand = (self.plan[:, None] + self.mppi.sigma * eps).clamp(self.mppi.a_min, self.mppi.a_max)
            exact = self.objective.bind(self._goal(t), self.readouts, self.stride, self.problem)
            states = self._rollout(self.state, t)(cand)
            true = exact(states, cand)
            with torch.inference_mode():
                model = jepa._cost(t)(jepa.model.candidate_rollout(z_hist, a_hist)(cand.float()), cand.float()).double()
                encoded = jepa._cost(t)(jepa.model.encode(states.float()), cand.float()).double()
            updates = [(weights(c, self.mppi.temperature)[..., None] * cand).sum(1) for c in (model, true)]
            scored = [exact(self._rollout(self.state, t)(u[:, None]), u[:, None])[:, 0] for u in (*updates, self.plan)]
            rows.append((t, spearman(model, true), *scored, spearman(encoded, true)))
            action = super().act(measurement, t, mask)
            jepa.last_action = torch.as_tensor(action, dtype=torch.float32)
            return action

    judge = Judge(problem, MPPIConfig(n_samples=n), point=point, stride=stride)
    run_episodes(judge, problem.make_plant().target("zero"), list(seeds))
    rho = torch.stack([r[1] for r in rows])
    by_model, by_true, nominal = (torch.stack([r[k] for r in rows]) for k in (2, 3, 4))
    print(f"{checkpoint} H {horizon}: Spearman rho mean {rho.mean():.3f} (first half of the episode "
          f"{rho[:len(rho) // 2].mean():.3f}, second {rho[len(rho) // 2:].mean():.3f}); the model's update "
          f"improves the true cost over the nominal in {(by_model < nominal).double().mean():.2f} of plans "
          f"(the true weights' update: {(by_true < nominal).double().mean():.2f}); the readout of the "
          f"encoded exact futures: rho "
          f"{torch.stack([r[5] for r in rows]).mean():.3f}")


def pushes(checkpoint, horizon, seeds, values=(0.0, 2.0, 5.0, 10.0, 15.0, 20.0)):
    """At each seed's first step: the model's and the exact plant's cost of a held first push a0,
    then a_ref, for a0 in ``values``; and the profile RMS by latent step, true against decoded
    from the prediction and read from the encoded true states, for the first and the fifth push."""
    from pdejepa.eval.true_model import TrueModelMPPI
    from pdejepa.eval.runner import run_episodes
    from pdejepa.plan.mppi import MPPIConfig
    from pdejepa.plan.operating_point import adjust_point

    problem = get_problem("transport1d")
    point = adjust_point(operating_points("transport1d")["stabilise-field"], horizon=horizon)
    jepa = registry.build_controller("stabilise-field", checkpoint, point=point, problem=problem)
    push = torch.tensor(values, dtype=torch.float64)

    class Judge(TrueModelMPPI):
        def reset(self, target, n_episodes):
            super().reset(target, n_episodes)
            jepa.reset(target, n_episodes)

        def act(self, measurement, t, mask=None):
            jepa._act(measurement, t, None, (len(measurement), torch.get_num_threads()))  # its history
            z_hist, a_hist = jepa.model.pad_history(jepa.z_seen, jepa.a_seen)
            cand = torch.full((len(measurement), len(push), horizon), problem.a_ref, dtype=torch.float64)
            cand[:, :, 0] = push
            states = self._rollout(self.state, t)(cand)
            true = self.objective.bind(self._goal(t), self.readouts, self.stride, problem)(states, cand)
            with torch.inference_mode():
                latents = jepa.model.candidate_rollout(z_hist, a_hist)(cand.float())
                model, decoded = jepa._cost(t)(latents, cand.float()).double(), jepa.readouts.field(latents)
                encoded = jepa.model.encode(states.reshape(-1, *states.shape[3:]).float()).reshape(latents.shape)
                read_true = jepa.readouts.field(encoded)  # the readout of the encoded truth: no predictor error
            rms = [x.reshape(*x.shape[:3], -1).square().mean(-1).sqrt() for x in (states, decoded, read_true)]
            for i, seed in enumerate(seeds):
                print(f"seed {seed} (c = {measurement[i].mean():.2f}), first push {values}: cost true "
                      f"{[round(v) for v in true[i].tolist()]}, model {[round(v) for v in model[i].tolist()]}")
                for j in (0, 4):
                    print(f"  push {values[j]:g}: profile RMS by latent step, true "
                          f"{[round(v, 1) for v in rms[0][i, j].tolist()]}, decoded "
                          f"{[round(v, 1) for v in rms[1][i, j].tolist()]}, read from the encoded truth "
                          f"{[round(v, 1) for v in rms[2][i, j].tolist()]}")
            raise StopIteration  # the first step is all it reads

    try:
        run_episodes(Judge(problem, MPPIConfig(n_samples=len(push)), point=point, stride=jepa.stride),
                     problem.make_plant().target("zero"), list(seeds))
    except StopIteration:
        pass


def evaluate(checkpoint, args):
    from pdejepa.cli import main

    return main(["evaluate", "--problem", "transport1d", "--force", "--no-plots", "--controller", "stabilise-field",
                 "--checkpoint", checkpoint, *args])


if __name__ == "__main__":
    torch.set_num_threads(2)
    mode, ck, rest = sys.argv[1], sys.argv[2], sys.argv[3:]
    if mode == "growth":
        growth(ck, rest[0], int(rest[1]))
        sys.exit(0)
    if mode == "exact-stride":
        exact_stride(int(ck))
        from pdejepa.cli import main

        sys.exit(main(["evaluate", "--problem", "transport1d", "--force", "--no-plots", "--controller", "true-mppi",
                       "--point", "stabilise-field", *rest]))
    if mode == "ranking":
        ranking(ck, int(rest[0]))
        sys.exit(0)
    if mode == "pushes":
        pushes(ck, int(rest[0]), [int(x) for x in rest[1].split(",")])
        sys.exit(0)
    if mode == "encoder-readout":
        encoder_readout(ck)
        sys.exit(0)
    if mode == "mlp-readout":
        with_field_readout(fit_mlp(registry.load_model(ck)[0], rest[0], int(rest[1])), {"mlp": rest[0]})
        rest = rest[2:]
    elif mode == "symlog-readout":
        with_field_readout(fit_symlog_linear(registry.load_model(ck)[0]), {"symlog": True})
    elif mode == "every-step":
        registry.LatentMPPIController = EveryStep
    elif mode == "ensemble":
        use_ensemble(ck.split(","))
        ck = ck.split(",")[0]
    else:
        sys.exit(__doc__)
    sys.exit(evaluate(ck, rest))
