"""The branch stage of training (pdejepa.train.branch_stage): its windows against a plain
re-implementation (the corpus read by the library's WindowSampler, the plant's future by the
transport solver stepped by hand), and the stage in `pdejepa train`: the predictor alone changes,
a run stopped and resumed inside it ends bit for bit as an uninterrupted one, its readout included."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from pdejepa.cli import main
from pdejepa.data.dataset import TrajectoryDataset, WindowSampler
from pdejepa.model.world_model import WorldModel
from pdejepa.problem import get_problem
from pdejepa.problems.transport1d import solver as tp
from pdejepa.train import branch_stage as bs
from pdejepa.train.config import BranchStageConfig, train_preset

H = 3  # the stage's horizon in these tests
STAGE = ["branch.steps=6", f"branch.horizon={H}", "branch.batch_size=8", "branch.open_loop=0.5", "branch.early=0.25",
         "branch.pool=16", "branch.pool_steps=4", "branch.readout_branches=40"]


def train(corpus, out, *extra):
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--data", str(corpus), "--out", str(out),
                 "--no-progress", "--threads", "1", *extra, "--set", *STAGE]) == 0


@pytest.fixture(scope="module")
def stage_run(tiny_transport_corpus, tmp_path_factory):
    """The tiny preset with a 6-step branch stage, run uninterrupted."""
    out = tmp_path_factory.mktemp("branch-stage") / "run"
    train(tiny_transport_corpus, out)
    return out


@pytest.fixture(scope="module")
def windows(stage_run, tiny_transport_corpus):
    """(model, corpus, a BranchWindows maker for a stage config's noise and shares)."""
    model, data = WorldModel.load(stage_run / "latest"), TrajectoryDataset(tiny_transport_corpus)
    frames = bs.DecisionFrames(model, data, "train", get_problem("transport1d").hold)
    base = train_preset("tiny", "transport1d")

    def make(**branch):
        cfg = dataclasses.replace(base, branch=BranchStageConfig(horizon=H, **branch))
        return bs.BranchWindows(model, cfg, frames, get_problem("transport1d").make_plant())
    return model, data, make


def corpus_windows(data, traj, starts, model):
    k, s = model.config.history, model.config.stride
    return WindowSampler(data, "train", history=k, horizon=H, stride=s).windows(data.indices("train")[traj], starts)


def plant_future(model, u, actions):
    """The transport solver stepped by hand from states u (n, nx), each action (n, H) held for
    the stride's control steps -> the encoded future (n, H, D)."""
    sim, future = tp.solver(), []
    for j in range(actions.shape[1]):
        for _ in range(model.config.stride):
            u = sim.step(u, actions[:, j].double().numpy())
        future.append(u)
    with torch.no_grad():
        return model.encode(torch.tensor(np.stack(future, 1)[..., None], dtype=torch.float32))


def test_noiseless_branches_are_the_corpus_history_and_the_plants_future(windows):
    model, data, make = windows
    k = model.config.history
    w = make(sigma_min=0.0, sigma_max=0.0)
    z_ctx, a, z_future, _ = w.branches(5, torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(0)  # the same draws of trajectory and start
    traj = torch.randint(w.frames.z.shape[0], (5,), generator=gen).numpy()
    start = torch.randint(w.frames.n_starts(k + H), (5,), generator=gen).numpy()
    fields, actions = corpus_windows(data, traj, start, model)
    np.testing.assert_allclose(a.numpy(), actions.numpy(), rtol=0, atol=1e-6)
    with torch.no_grad():
        torch.testing.assert_close(z_ctx, model.encode(fields[:, :k]))
    expected = plant_future(model, fields[:, k - 1, :, 0].double().numpy(), actions[:, k - 1:])
    torch.testing.assert_close(z_future, expected, rtol=1e-4, atol=1e-4)


def test_open_loop_branches_hold_a_ref_after_the_corpus_history_and_noise_stays_in_the_box(windows):
    model, _, make = windows
    k = model.config.history
    _, a_corpus, _, _ = make(sigma_min=0.0, sigma_max=0.0).branches(6, torch.Generator().manual_seed(0))
    _, a, _, _ = make(sigma_min=0.0, sigma_max=0.0, open_loop=1.0).branches(6, torch.Generator().manual_seed(0))
    assert torch.equal(a[:, :k - 1], a_corpus[:, :k - 1])
    assert torch.all(a[:, k - 1:] == get_problem("transport1d").a_ref)
    assert not torch.all(a_corpus[:, k - 1:] == 0)  # the corpus's own actions are not a_ref
    _, a_wide, _, _ = make(sigma_min=5.0, sigma_max=5.0).branches(64, torch.Generator().manual_seed(1))
    p = get_problem("transport1d")
    assert a_wide.min() == p.action_low and a_wide.max() == p.action_high  # clipped to the box


def test_first_plan_branches_have_the_planners_padded_history(windows):
    """early 1, no noise: a branch whose current frame is the trajectory's j-th latent frame
    (j < K - 1) has the history ``WorldModel.pad_history`` builds from the j + 1 frames seen,
    the corpus's actions from there on and the plant's future from that frame."""
    model, data, make = windows
    k, n = model.config.history, 8
    w = make(sigma_min=0.0, sigma_max=0.0, early=1.0)
    z_ctx, a, z_future, _ = w.branches(n, torch.Generator().manual_seed(0))
    gen = torch.Generator().manual_seed(0)
    traj = torch.randint(w.frames.z.shape[0], (n,), generator=gen).numpy()
    torch.randint(w.frames.n_starts(k + H), (n,), generator=gen)
    seen = torch.randint(k - 1, (n,), generator=gen)
    assert len(set(seen.tolist())) > 1
    fields, actions = corpus_windows(data, traj, np.zeros(n, int), model)
    for i, j in enumerate(seen.tolist()):
        with torch.no_grad():
            z_hist, a_hist = model.pad_history(model.encode(fields[i:i + 1, :j + 1]), actions[i:i + 1, :j])
        torch.testing.assert_close(z_ctx[i:i + 1], z_hist)
        torch.testing.assert_close(a[i:i + 1, :k - 1], a_hist)
        np.testing.assert_allclose(a[i, k - 1:].numpy(), actions[i, j:j + H].numpy(), rtol=0, atol=1e-6)
        expected = plant_future(model, fields[i:i + 1, j, :, 0].double().numpy(), actions[i:i + 1, j:j + H])
        torch.testing.assert_close(z_future[i:i + 1], expected, rtol=1e-4, atol=1e-4)


def test_the_stage_trains_the_predictor_alone_and_writes_its_field_readout(stage_run):
    main_end = load_file(stage_run / "step_0000016" / "model.safetensors")  # the tiny preset's 16 main steps
    final = load_file(stage_run / "latest" / "model.safetensors")
    changed = {name for name in final if not torch.equal(final[name], main_end[name])}
    assert changed and all(name.startswith("predictor.") for name in changed)
    records = [json.loads(line) for line in (stage_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "val/branch_first_plans" in r] == [22]
    probe = json.loads((stage_run / "latest" / "probe-field.json").read_text())
    assert probe["checkpoint_id"] == WorldModel.load(stage_run / "latest").checkpoint_id
    assert probe["per_step"] and len(probe["ridge"]) == H  # one readout per latent step of the stage


def test_a_run_stopped_inside_the_stage_resumes_bit_for_bit(stage_run, tiny_transport_corpus, tmp_path):
    out = tmp_path / "run"
    train(tiny_transport_corpus, out, "--max-steps", "19")  # 3 steps into the stage, in its first pool
    train(tiny_transport_corpus, out, "--max-steps", "2")  # into the second pool
    train(tiny_transport_corpus, out)
    for name in ("model.safetensors", "probe-field.safetensors"):
        assert (out / "latest" / name).read_bytes() == (stage_run / "latest" / name).read_bytes()

    def records(run):
        return [{k: v for k, v in json.loads(line).items() if k != "seconds_per_step"}
                for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert records(out) == records(stage_run)


def test_a_stage_added_to_a_finished_run_ends_as_a_run_that_had_it_from_the_start(stage_run, tiny_transport_corpus,
                                                                                  tmp_path):
    """Until the branch stage starts its settings may change on resume (the main stages do not
    read them); once it has started, they may not."""
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--data", str(tiny_transport_corpus), "--out",
                 str(out), "--no-progress", "--threads", "1"]) == 0  # no stage
    train(tiny_transport_corpus, out)
    assert (out / "latest" / "model.safetensors").read_bytes() == (stage_run / "latest" / "model.safetensors").read_bytes()
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--data", str(tiny_transport_corpus), "--out",
                 str(out), "--no-progress", "--set", *STAGE, "branch.steps=7"]) == 2


@pytest.mark.parametrize("change, message", [("branch.sigma_min=0.5", "sigma_max"),
                                             ("branch.pool=0", "pool must be >= 1"),
                                             ("branch.early=2", "early must be <= 1")])
def test_bad_stage_settings_are_refused_with_the_field_named(change, message, capsys):
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--print-config", "--set",
                 "branch.sigma_max=0.1", change]) == 2
    assert message in capsys.readouterr().err



def test_a_stage_horizon_the_corpus_cannot_fit_is_refused_before_the_first_step(tiny_transport_corpus, windows,
                                                                                tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--problem", "transport1d", "--data", str(tiny_transport_corpus), "--out",
                 str(out), "--no-progress", "--threads", "1", "--set", *STAGE, "branch.horizon=500"]) == 2
    err = capsys.readouterr().err
    assert "branch.horizon 500" in err
    assert not (out / "latest").exists() and not (out / "metrics.jsonl").exists()  # no main-stage step ran
    bound = int(err.split("choose branch.horizon <= ")[1].split(")")[0])
    model, data, _ = windows  # the bound named is the longest horizon whose windows the corpus holds
    frames = bs.DecisionFrames(model, data, "train", get_problem("transport1d").hold)
    cfg = train_preset("tiny", "transport1d")
    z_ctx, a, z_future = bs.BranchWindows(model, dataclasses.replace(cfg, branch=BranchStageConfig(horizon=bound)),
                                          frames, None).corpus(64, torch.Generator().manual_seed(0))
    assert z_future.shape[1] == bound and torch.isfinite(z_future).all()
    with pytest.raises(ValueError, match=f"branch.horizon {bound + 1}"):
        bs.BranchWindows(model, dataclasses.replace(cfg, branch=BranchStageConfig(horizon=bound + 1)), frames, None)
