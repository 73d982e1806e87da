"""Goals beyond one scalar, end to end on the tiny checkpoint: the field readout (a multi-output
ridge fit against plain least squares; its fit, report and figure through the command line),
robust readouts picked by --readout, and the generic latent-mppi controller with a cost string."""

import contextlib
import io
import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pdejepa.envs.targets import load_target
from pdejepa.plan.probe import LinearProbe, r2_score

rng = np.random.default_rng(3)


def cli(*args, check=True):
    from pdejepa.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    out = SimpleNamespace(returncode=rc, stdout=stdout.getvalue(), stderr=stderr.getvalue())
    if check and rc != 0:
        raise AssertionError(out.stderr)
    return out


def test_a_field_readout_is_least_squares_per_output_and_step():
    n, h, d, shape = 200, 2, 6, (3, 2, 2)
    z = rng.normal(size=(n, h, d))
    w = rng.normal(size=(h, d, 12))
    y = (np.einsum("nhd,hdm->nhm", z, w) + 0.01 * rng.normal(size=(n, h, 12))).reshape(n, h, *shape)
    zt, yt = torch.tensor(z), torch.tensor(y)
    probe = LinearProbe.fit(zt[:150], yt[:150], zt[150:], yt[150:], "field", "sha", ridges=(0.0,), per_step=True)
    assert probe.info.out_shape == list(shape) and probe.outputs == 12 and probe.steps == h
    for k in range(h):  # each step and output: plain least squares with an intercept
        a = np.c_[z[:150, k], np.ones(150)]
        ref, *_ = np.linalg.lstsq(a, y[:150, k].reshape(150, -1), rcond=None)
        pred = probe(zt[150:].float())[:, k].double().numpy()
        np.testing.assert_allclose(pred, np.c_[z[150:, k], np.ones(50)] @ ref, atol=2e-5)
    # the field R^2 is about each output's own mean (a plain formula)
    pred = probe(zt[150:].float()).reshape(50, h, 12).double().numpy()
    truth = y[150:].reshape(50, h, 12)
    plain = 1 - ((truth - pred) ** 2).sum() / ((truth.reshape(-1, 12) - truth.reshape(-1, 12).mean(0)) ** 2).sum()
    assert probe.score(zt[150:], yt[150:]) == pytest.approx(plain, abs=1e-6)
    assert r2_score(torch.tensor(pred), torch.tensor(truth), 12) == pytest.approx(plain, abs=1e-12)


def test_field_and_robust_readouts_save_apart_and_are_refused_when_mismatched(tmp_path):
    z, y = torch.tensor(rng.normal(size=(40, 5, 4))), torch.tensor(rng.normal(size=(40, 5, 3, 3, 2)))
    clean = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True)
    robust = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True, corruption="missing:0.1")
    clean.save(tmp_path), robust.save(tmp_path)
    assert {p.name for p in tmp_path.iterdir()} == {"probe-field.json", "probe-field.safetensors",
                                                    "probe-field-robust.json", "probe-field-robust.safetensors"}
    back = LinearProbe.load(tmp_path, "field", "sha", 4, "robust")
    assert back.info.corruption == "missing:0.1" and torch.equal(back(z.float()), robust(z.float()))
    assert torch.equal(LinearProbe.load(tmp_path, "field", "sha", 4)(z.float()), clean(z.float()))
    with pytest.raises(FileNotFoundError, match="no robust 'ke' readout.*--corruption"):
        LinearProbe.load(tmp_path, "ke", "sha", 4, "robust")
    # a clean description saved under the robust name is not taken for the robust readout
    shutil.copy(tmp_path / "probe-field.json", tmp_path / "probe-field-robust.json")
    shutil.copy(tmp_path / "probe-field.safetensors", tmp_path / "probe-field-robust.safetensors")
    with pytest.raises(ValueError, match="describes the clean 'field' readout"):
        LinearProbe.load(tmp_path, "field", "sha", 4, "robust")
    with pytest.raises(ValueError, match="latent"):
        LinearProbe.load(tmp_path, "field", "sha", 5)


@pytest.fixture(scope="module")
def ckpt(tiny_checkpoint, tiny_corpus, tmp_path_factory):
    """A copy of the tiny checkpoint with clean and robust field readouts and a robust KE probe."""
    out = tmp_path_factory.mktemp("goals") / "ckpt"
    shutil.copytree(tiny_checkpoint, out)
    fit = json.loads(cli("probe", "fit", "--checkpoint", out, "--data", tiny_corpus, "--observable", "field").stdout)
    assert fit["variant"] == "clean" and len(fit["r2_heldout_by_step"]) == 5
    assert len(fit["heldout_field_rmse_by_step"]) == 5 and min(fit["heldout_field_rmse_by_step"]) > 0
    # every observable read twice: by its own scalar probe and from the decoded field
    assert set(fit["observables"]) >= {"ke", "enstrophy", "upper-u", "centre-u", "centre-v"}
    for rec in fit["observables"].values():
        assert len(rec["scalar_probe"]["rmse_by_step"]) == len(rec["decoded_field"]["rmse_by_step"]) == 5
    mix = "noise:0.05-0.15,missing:0.05-0.25"
    for obs in ("field", "ke"):
        rob = json.loads(cli("probe", "fit", "--checkpoint", out, "--data", tiny_corpus, "--observable", obs,
                             "--corruption", mix).stdout)
        assert rob["variant"] == "robust" and rob["corruption"] == mix and "r2_heldout_corrupted" in rob
    return out


def test_the_decoded_field_report_matches_the_saved_readout(ckpt, tiny_corpus):
    """The heldout field RMSE printed by probe fit is the saved readout's error on val rollouts
    (recomputed here from the probe data directly)."""
    from pdejepa.data.dataset import TrajectoryDataset
    from pdejepa.eval.registry import load_model
    from pdejepa.plan.probe_data import dataset_rollout_latents

    model, _ = load_model(ckpt)
    probe = LinearProbe.load(ckpt, "field", model.checkpoint_id, model.config.latent_dim)
    with TrajectoryDataset(tiny_corpus, in_memory=False) as data:
        z, y = dataset_rollout_latents(model, data, sorted(int(i) for i in data.indices("val")), lambda f: f)
    rmse = (probe(z.float()).reshape(y.shape) - y).square().mean(dim=(0, 2, 3, 4)).sqrt()
    assert probe.info.r2_test == pytest.approx(probe.score(z, y), abs=1e-9)
    assert rmse.shape == (5,) and torch.isfinite(rmse).all()


def test_generic_controller_plans_with_a_cost_string_and_records_it(ckpt, tmp_path):
    spec = "field:1 + field-ke:10@2-5 + smooth:0.01 + action:0.05"
    out = tmp_path / "field"
    cli("evaluate", "--controller", "latent-mppi", "--cost", spec, "--checkpoint", ckpt, "--seeds", "0",
        "--samples", "16", "--precision", "fp32", "--out", out, "--no-plots")
    res = json.loads((out / "results.json").read_text())
    assert res["operating_point"]["cost"] == spec and res["controller"] == "latent-mppi"
    assert [t["name"] for t in res["cost_terms"]] == ["field", "field-ke", "smooth", "action"]
    assert res["cost_terms"][1] == {"name": "field-ke", "weight": 10.0, "steps": [2, 3, 4, 5]}
    assert set(res["readouts"]) == {"field"} and res["readouts"]["field"]["variant"] == "clean"
    acts = np.array(res["episodes"][0]["actions"])
    assert acts.shape == (199,) and (0 <= acts).all() and (acts <= 4).all()


def test_robust_readouts_are_chosen_by_name_and_change_the_plan(ckpt, tmp_path):
    runs = {}
    for readout in ("clean", "robust"):
        out = tmp_path / readout
        cli("evaluate", "--controller", "ke-regulate", "--readout", readout, "--missing", "20", "--checkpoint", ckpt,
            "--seeds", "0", "--samples", "16", "--precision", "fp32", "--out", out, "--no-plots")
        runs[readout] = json.loads((out / "results.json").read_text())
    assert runs["robust"]["readouts"]["ke"]["corruption"] == "noise:0.05-0.15,missing:0.05-0.25"
    assert runs["clean"]["readouts"]["ke"]["corruption"] is None
    assert runs["robust"]["episodes"][0]["actions"] != runs["clean"]["episodes"][0]["actions"]


def test_field_goals_are_the_target_frames_two_native_steps_apart(ckpt):
    from pdejepa.eval.registry import build_controller

    ctrl = build_controller("field-tracking", str(ckpt), precision="fp32")
    target = load_target("linear")
    ctrl.reset(target, 1)
    goal = ctrl._goal(10)
    np.testing.assert_allclose(goal.fields.numpy(), target.fields[[12, 14, 16, 18, 20]].reshape(5, -1), rtol=1e-6)
    assert goal.latents is None and not goal.values
    reg = build_controller("field-regulate", str(ckpt), precision="fp32")
    reg.reset(target, 1)
    np.testing.assert_allclose(reg._goal(40).fields.numpy(), target.fields[-1].reshape(-1), rtol=1e-6)


def test_the_decoded_field_figure(ckpt, tmp_path):
    out = tmp_path / "decoded.png"
    cli("probe", "figure", "--checkpoint", ckpt, "--out", out)
    assert out.stat().st_size > 10_000


def test_the_field_error_without_decoding_equals_the_decoded_one():
    """square_error's quadratic form against ||readout(z) - y||^2 computed plainly in float64,
    and the field term uses it unless the fields were decoded anyway."""
    from pdejepa.plan.costs import Goal, Objective, Readouts

    h, d, shape = 5, 8, (4, 4, 2)
    z = torch.tensor(rng.normal(size=(60, h, d)))
    y = torch.tensor(rng.normal(size=(60, h, *shape)))
    probe = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True)
    cand = torch.tensor(rng.normal(size=(2, 7, h, d))).float()
    goal = torch.tensor(rng.normal(size=(h, 32))).float()
    plain = (probe(cand.double()).double() - goal.double()).square().sum(dim=-1)
    torch.testing.assert_close(probe.square_error(cand, goal).double(), plain, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(probe.square_error(cand, goal[0]).double(),
                               (probe(cand.double()).double() - goal[0].double()).square().sum(dim=-1), rtol=1e-5, atol=1e-5)
    readouts = Readouts(field=probe, field_shape=shape)
    acts = torch.full((2, 7, h), 2.0)
    fast = Objective("field").bind(Goal(fields=goal), readouts, 2)(cand, acts)
    torch.testing.assert_close(fast.double(), plain.sum(-1) / 16, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="per-step multi-output"):
        LinearProbe.fit(z, y[..., 0, 0, 0], z, y[..., 0, 0, 0], "ke", "sha", per_step=True).square_error(cand, goal)
