"""experiments/predictor_refit.py, run for a few steps on a tiny transport corpus: it changes the
predictor alone, and its branch windows are the corpus's histories with futures the plant's own."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pdejepa.checkpoint import load_checkpoint
from pdejepa.cli import main
from pdejepa.data.dataset import TrajectoryDataset, WindowSampler
from pdejepa.problems.transport1d import solver as tp
from pdejepa.model.world_model import WorldModel
from pdejepa.problem import get_problem

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "predictor_refit.py"


@pytest.fixture(scope="module")
def refit():
    spec = importlib.util.spec_from_file_location("predictor_refit", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def transport_run(tiny_transport_corpus, tmp_path_factory):
    """(corpus, checkpoint): the tiny transport corpus (conftest.py) and a tiny model trained 2
    steps on it."""
    root = tmp_path_factory.mktemp("refit")
    corpus = tiny_transport_corpus
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--data", str(corpus), "--out",
                 str(root / "run"), "--no-progress", "--threads", "1", "--set", "steps=2", "continuation_steps=0",
                 "warmup_steps=1", "log_every=1", "val_every=2"]) == 0
    return corpus, root / "run" / "best"


def test_the_refit_changes_the_predictor_alone_and_writes_a_loadable_checkpoint(refit, transport_run, tmp_path,
                                                                               monkeypatch):
    corpus, ckpt = transport_run
    out = tmp_path / "refit"
    monkeypatch.setattr(sys, "argv", ["predictor_refit.py", str(ckpt), str(out), "--data", str(corpus), "--steps",
                                      "3", "--horizon", "3", "--batch", "4", "--branches", "6"])
    refit.main()
    before, _ = load_checkpoint(ckpt)
    after, meta = load_checkpoint(out)
    assert before.keys() == after.keys()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("predictor.") for k in changed)
    assert meta["predictor_refit"]["source_sha256"] == load_checkpoint(ckpt)[1]["model_sha256"]
    assert WorldModel.load(out).config == WorldModel.load(ckpt).config


@pytest.fixture(scope="module")
def corpus_windows(refit, transport_run):
    """(model, corpus, train indices, the refit's windows over 3 latent steps) of the tiny run."""
    corpus, ckpt = transport_run
    model, data = WorldModel.load(ckpt), TrajectoryDataset(corpus)
    idx = data.indices("train")
    windows = refit.Windows(refit.encode_corpus(model, data, idx), data.actions[idx], model.config.history, 3,
                            model.config.stride)
    return model, data, idx, windows


def test_branch_windows_without_noise_are_the_corpus_history_and_the_plants_future(refit, corpus_windows):
    """With noise 0 a branch holds the corpus's latent-step actions (read here through the
    library's WindowSampler), and its future latents encode the plant stepped from the corpus
    state with each held for the stride's control steps."""
    model, data, idx, windows = corpus_windows
    k, h, s = windows.k, windows.h, windows.stride
    gen = torch.Generator().manual_seed(0)
    z, a, _ = refit.branch_windows(model, data, windows, idx, 5, 0.0, 0.0, gen)
    gen = torch.Generator().manual_seed(0)  # the same draws of trajectory and start
    traj = torch.randint(windows.z.shape[0], (5,), generator=gen).numpy()
    start = torch.randint(windows.n_starts - 1, (5,), generator=gen).numpy()
    fields, actions = WindowSampler(data, "train", history=k, horizon=h, stride=s).windows(idx[traj], start)
    np.testing.assert_allclose(a.numpy(), actions.numpy(), rtol=0, atol=1e-6)
    with torch.no_grad():
        torch.testing.assert_close(z[:, :k], model.encode(fields[:, :k]))
        sim, u, future = tp.solver(), fields[:, k - 1, :, 0].double().numpy(), []
        for j in range(h):
            for _ in range(s):
                u = sim.step(u, actions[:, k - 1 + j].double().numpy())
            future.append(u)
        expected = model.encode(torch.tensor(np.stack(future, 1)[..., None], dtype=torch.float32))
    torch.testing.assert_close(z[:, k:], expected, rtol=1e-4, atol=1e-4)


def test_open_loop_branches_hold_a_ref_after_the_corpus_history(refit, corpus_windows):
    """With --branch-open-loop 1 and no noise, every branch's future actions are the problem's
    a_ref while its history actions stay the corpus's (those of the same draws without it)."""
    model, data, idx, windows = corpus_windows
    k = windows.k
    _, a_corpus, _ = refit.branch_windows(model, data, windows, idx, 5, 0.0, 0.0, torch.Generator().manual_seed(0))
    _, a, _ = refit.branch_windows(model, data, windows, idx, 5, 0.0, 0.0, torch.Generator().manual_seed(0),
                                   open_loop=1.0)
    assert torch.equal(a[:, :k - 1], a_corpus[:, :k - 1])
    assert torch.all(a[:, k - 1:] == get_problem("transport1d").a_ref)
    assert not torch.all(a_corpus[:, k - 1:] == 0)  # the corpus's own actions are not a_ref


def test_the_refit_can_fit_its_field_readout_on_corpus_rollouts_and_branch_windows(refit, transport_run, tmp_path,
                                                                                  monkeypatch):
    """--readout-branches writes a per-step field readout over the refit's horizon that loads for
    the refitted weights (not the source's), scored on the corpus's validation rollouts."""
    from pdejepa.plan.probe_data import readout_targets
    from pdejepa.plan.probe import LinearProbe
    from pdejepa.plan.probe_data import dataset_rollout_latents

    corpus, ckpt = transport_run
    out = tmp_path / "refit"
    monkeypatch.setattr(sys, "argv", ["predictor_refit.py", str(ckpt), str(out), "--data", str(corpus), "--steps",
                                      "2", "--horizon", "3", "--batch", "4", "--branches", "6",
                                      "--branch-open-loop", "0.5", "--readout-branches", "10"])
    refit.main()
    model = WorldModel.load(out)
    readout = LinearProbe.load(out, "field", model.checkpoint_id, model.config.latent_dim)
    assert readout.steps == 3 and model.checkpoint_id != WorldModel.load(ckpt).checkpoint_id
    with pytest.raises(ValueError):
        LinearProbe.load(out, "field", WorldModel.load(ckpt).checkpoint_id, model.config.latent_dim)
    data = TrajectoryDataset(corpus)
    with torch.no_grad():
        z, y = dataset_rollout_latents(model, data, data.indices("val"), readout_targets("field", get_problem(
            "transport1d")), 3)
    # the recorded held-out R^2 is 1 - SS_res / SS_tot (each node its own mean) of the decoded
    # profiles on those rollouts, written out here
    y = y.double().reshape(len(y), 3, -1)
    pred = torch.einsum("nhd,hdm->nhm", z.double(), readout.weight.double()) + readout.bias.double().reshape(3, -1)
    flat = y.reshape(-1, y.shape[-1])
    r2 = 1 - (y - pred).square().sum() / (flat - flat.mean(0)).square().sum()
    assert readout.info.r2_test == pytest.approx(float(r2), abs=1e-5)


def test_masked_histories_encode_the_corpus_through_one_node_mask_per_trajectory(refit, corpus_windows):
    """--masked-history: a masked row's K history latents are the encoder's latents of its
    trajectory's frames with a fixed set of nodes hidden (zeroed and flagged in the mask, as the
    evaluation's missing-node sensor hides them); its future latents stay the clean ones."""
    model, data, idx, windows = corpus_windows
    k, h, s = windows.k, windows.h, windows.stride
    masks = refit.node_masks(len(idx), (data.fields(idx[:1]).shape[2],), (0.25, 0.25), 3)
    nx = masks.shape[1]
    assert torch.all(masks.sum(1) == nx - int(round(0.25 * nx)))  # Sensor's count of hidden nodes
    assert len({tuple(m.tolist()) for m in masks}) > 1  # each trajectory its own mask
    masked = refit.Windows(windows.z, data.actions[idx], k, h, s,
                           refit.encode_corpus(model, data, idx, missing=(0.25, 0.25), seed=3))
    traj, start = torch.tensor([0, 1, 2]), torch.tensor([0, 2, 1])
    flags = torch.tensor([True, False, True])
    z, _ = masked.get(traj, start, flags)
    clean, _ = windows.get(traj, start)
    fields, _ = WindowSampler(data, "train", history=k, horizon=h, stride=s).windows(idx[traj.numpy()], start.numpy())
    with torch.no_grad():
        m = masks[traj][:, None].expand(-1, k, -1)
        expected = model.encode(fields[:, :k] * m[..., None], m)
    torch.testing.assert_close(z[flags, :k], expected[flags], rtol=1e-5, atol=1e-5)
    assert torch.equal(z[~flags], clean[~flags]) and torch.equal(z[:, k:], clean[:, k:])
    assert not torch.allclose(z[flags, :k], clean[flags, :k])


@pytest.mark.parametrize("bad", [["--masked-history", "1.5"], ["--masked-missing", "0.4", "0.2"],
                                 ["--masked-missing", "0.1", "1.0"]])
def test_bad_masked_history_arguments_are_refused_before_any_work(refit, monkeypatch, capsys, bad):
    monkeypatch.setattr(sys, "argv", ["predictor_refit.py", "no-such-checkpoint", "out", *bad])
    with pytest.raises(SystemExit):
        refit.main()
    assert "--masked-history" in capsys.readouterr().err


def test_widening_keeps_the_predictors_function_and_the_refit_records_the_new_widths(refit, transport_run, tmp_path,
                                                                                    monkeypatch):
    """--widen: the widened predictor predicts what the source's does (new units' outgoing weights
    zero), only its hidden widths change, and the refit's checkpoint loads with them."""
    corpus, ckpt = transport_run
    source, model = WorldModel.load(ckpt), WorldModel.load(ckpt)
    width = 2 * max(source.config.predictor_hidden)
    refit.widen_predictor(model, width, torch.Generator().manual_seed(0))
    assert model.config.predictor_hidden == (width,) * len(source.config.predictor_hidden)
    new_units = [m.weight[width // 2:] for m in model.predictor.net if isinstance(m, torch.nn.Linear)][:-1]
    assert all(w.abs().sum() > 0 for w in new_units)  # the new units compute something ...
    gen = torch.Generator().manual_seed(1)
    k, d = source.config.history, source.config.latent_dim
    z, a = torch.randn(6, k, d, generator=gen), torch.randn(6, k - 1, generator=gen)
    future = torch.randn(6, 3, generator=gen)
    with torch.no_grad():  # ... that the next layer does not read yet
        torch.testing.assert_close(model.rollout(z, a, future), source.rollout(z, a, future), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="narrower"):
        refit.widen_predictor(WorldModel.load(ckpt), 1, gen)
    out = tmp_path / "wide"
    monkeypatch.setattr(sys, "argv", ["predictor_refit.py", str(ckpt), str(out), "--data", str(corpus), "--steps",
                                      "2", "--horizon", "3", "--batch", "4", "--widen", str(width)])
    refit.main()
    wide = WorldModel.load(out)
    assert wide.config == model.config and wide.config.predictor_hidden != source.config.predictor_hidden


def test_grouped_branches_share_a_start_and_differ_in_their_noise_only(refit, corpus_windows):
    """--branch-group G: each run of G consecutive branch windows has one history (latents and
    actions) and one base, their future actions differ, and each future is the plant's own from
    the shared state (so the group-centred futures are what the actions alone changed)."""
    model, data, idx, windows = corpus_windows
    k, g = windows.k, 3
    z, a, fut = refit.branch_windows(model, data, windows, idx, 6, 1.0, 1.0, torch.Generator().manual_seed(0),
                                     open_loop=0.5, group=g)
    zg, ag, fg = z.reshape(2, g, *z.shape[1:]), a.reshape(2, g, -1), fut.reshape(2, g, *fut.shape[1:])
    assert torch.equal(zg[:, :, :k], zg[:, :1, :k].expand_as(zg[:, :, :k]))
    assert torch.equal(ag[:, :, :k - 1], ag[:, :1, :k - 1].expand_as(ag[:, :, :k - 1]))
    assert all(len({tuple(r.tolist()) for r in ag[i, :, k - 1:]}) == g for i in range(2))
    # the plant is affine in its boundary input: a group's futures differ by the response to the
    # action difference alone, the same for both groups' differences fed the same difference
    sim = tp.solver()
    u0 = np.zeros((1, fut.shape[2]))
    for i in range(2):
        du, diff = u0.copy(), (ag[i, 1, k - 1:] - ag[i, 0, k - 1:]).double().numpy()
        for j in range(windows.h):
            for _ in range(windows.stride):
                du = sim.step(du, diff[j:j + 1], 0)
            np.testing.assert_allclose((fg[i, 1, j, :, 0] - fg[i, 0, j, :, 0]).numpy(), du[0], rtol=1e-4, atol=1e-3)
    with pytest.raises(ValueError, match="groups"):
        refit.branch_windows(model, data, windows, idx, 5, 1.0, 1.0, torch.Generator().manual_seed(0), group=g)


def test_group_centring_and_the_contrast_error_against_written_out_references(refit):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(6, 4, 5, generator=gen)
    c = refit.group_centred(x, 3)
    for i in range(2):
        block = x[3 * i:3 * i + 3]
        torch.testing.assert_close(c[3 * i:3 * i + 3], block - block.mean(0))

    class Shifted:  # a predictor that returns the truth plus one offset per window: no contrast error
        def __init__(self, future, offset):
            self.future, self.offset = future, offset

        def rollout(self, z, a, actions):
            return self.future + self.offset

    z, a = torch.randn(6, 2 + 4, 5, generator=gen), torch.randn(6, 5, generator=gen)
    same = torch.randn(2, 1, 1, 5, generator=gen).expand(2, 3, 1, 5).reshape(6, 1, 5)
    assert torch.all(refit.contrast_error(Shifted(z[:, 2:], same), z, a, 2, 3) < 1e-12)
    alike = Shifted(torch.zeros(6, 4, 5), same)  # one prediction for every member of a group
    torch.testing.assert_close(refit.contrast_error(alike, z, a, 2, 3), torch.ones(4))


def test_the_contrast_loss_runs_in_the_refit_and_bad_groupings_are_refused(refit, transport_run, tmp_path,
                                                                        monkeypatch, capsys):
    corpus, ckpt = transport_run
    out = tmp_path / "contrast"
    monkeypatch.setattr(sys, "argv", ["predictor_refit.py", str(ckpt), str(out), "--data", str(corpus), "--steps",
                                      "2", "--horizon", "3", "--batch", "8", "--branches", "8", "--branch-group", "2",
                                      "--contrast", "1"])
    refit.main()
    printed = capsys.readouterr().out
    assert "val contrast error per step, before" in printed and "val contrast error per step, after" in printed
    assert WorldModel.load(out).config == WorldModel.load(ckpt).config
    for bad in (["--contrast", "1"], ["--branches", "9", "--branch-group", "2"],
                ["--branches", "8", "--branch-group", "3"], ["--branch-early", "0.5"],
                ["--branches", "8", "--branch-early", "1.5"]):
        monkeypatch.setattr(sys, "argv", ["predictor_refit.py", "no-such-checkpoint", "out", *bad])
        with pytest.raises(SystemExit):
            refit.main()


def test_early_branches_start_from_the_first_frames_with_the_planners_padded_history(refit, corpus_windows):
    """--branch-early 1, no noise: a branch whose current frame is the trajectory's j-th latent
    frame (j < K - 1; the initial state at j = 0) has the history the planner builds from the
    j + 1 frames it has seen (``WorldModel.pad_history``), the corpus's latent actions from there
    on, and the plant's own future from that frame."""
    model, data, idx, windows = corpus_windows
    k, h, s = windows.k, windows.h, windows.stride
    n = 8
    z, a, _ = refit.branch_windows(model, data, windows, idx, n, 0.0, 0.0, torch.Generator().manual_seed(0), early=1.0)
    gen = torch.Generator().manual_seed(0)  # the same draws: trajectory, (unused) start, frames seen
    traj = torch.randint(windows.z.shape[0], (n,), generator=gen)
    torch.randint(windows.n_starts - 1, (n,), generator=gen)
    seen = torch.randint(k - 1, (n,), generator=gen)
    assert len(set(seen.tolist())) > 1
    fields, actions = WindowSampler(data, "train", history=k, horizon=h, stride=s).windows(idx[traj.numpy()],
                                                                                           np.zeros(n, int))
    sim = tp.solver()
    for i, j in enumerate(seen.tolist()):
        with torch.no_grad():
            z_seen = model.encode(fields[i:i + 1, :j + 1])
            z_hist, a_hist = model.pad_history(z_seen, actions[i:i + 1, :j])
            torch.testing.assert_close(z[i:i + 1, :k], z_hist)
            torch.testing.assert_close(a[i:i + 1, :k - 1], a_hist)
            np.testing.assert_allclose(a[i, k - 1:].numpy(), actions[i, j:j + h].numpy(), rtol=0, atol=1e-6)
            u, future = fields[i:i + 1, j, :, 0].double().numpy(), []
            for step in range(h):
                for _ in range(s):
                    u = sim.step(u, actions[i:i + 1, j + step].double().numpy())
                future.append(u)
            expected = model.encode(torch.tensor(np.stack(future, 1)[..., None], dtype=torch.float32))
        torch.testing.assert_close(z[i:i + 1, k:], expected, rtol=1e-4, atol=1e-4)
