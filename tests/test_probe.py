"""Linear probes against plain least squares; persistence and the checkpoint guard; the
predictor-rollout pairing."""

import json
import math
import re
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from pdejepa.problems.ns2d.reward import kinetic_energy
from pdejepa.files import sha256_file
from pdejepa.plan.probe import LinearProbe, r2_score, ridge_path
from pdejepa.plan.probe_data import rollout_latents
from pdejepa.problems.ns2d import NS2D

rng = np.random.default_rng(0)


def make_data(n=400, d=6, noise=0.05):
    z = rng.normal(size=(n, d)) * rng.uniform(0.1, 3, d)
    w, b = rng.normal(size=d), 0.7
    return z, z @ w + b + noise * rng.normal(size=n)


def test_ridge_zero_is_least_squares_on_augmented_data():
    z, y = make_data()
    (w, b), = ridge_path(torch.tensor(z), torch.tensor(y), [0.0])
    ref, *_ = np.linalg.lstsq(np.c_[z, np.ones(len(z))], y, rcond=None)
    np.testing.assert_allclose(w.numpy(), ref[:-1], atol=1e-9)
    assert b.item() == pytest.approx(ref[-1], abs=1e-9)


def test_ridge_is_least_squares_with_penalty_rows_on_w_only():
    z, y = make_data()
    lam, n, d = 0.3, *z.shape
    # mean (y - z w - b)^2 + lam |w|^2  ==  |[y; 0] - [[z, 1]; [sqrt(n lam) I, 0]] [w; b]|^2 / n
    a = np.block([[z, np.ones((n, 1))], [np.sqrt(n * lam) * np.eye(d), np.zeros((d, 1))]])
    ref, *_ = np.linalg.lstsq(a, np.r_[y, np.zeros(d)], rcond=None)
    (w, b), = ridge_path(torch.tensor(z), torch.tensor(y), [lam])
    np.testing.assert_allclose(w.numpy(), ref[:-1], atol=1e-9)
    assert b.item() == pytest.approx(ref[-1], abs=1e-9)


def test_rank_deficient_latents_give_the_minimum_norm_solution():
    z, y = make_data(d=3)
    z = np.c_[z, z[:, :1]]  # a duplicated (collapsed) coordinate
    (w, b), = ridge_path(torch.tensor(z), torch.tensor(y), [0.0])
    ref = np.linalg.pinv(np.c_[z - z.mean(0)]) @ (y - y.mean())
    np.testing.assert_allclose(w.numpy(), ref, atol=1e-8)


def test_fit_picks_the_ridge_weight_by_validation_r2_and_reports_it():
    z, y = make_data(n=60, d=40, noise=0.5)  # few samples: some shrinkage helps
    zt, yt, zv, yv = (torch.tensor(a) for a in (z[:30], y[:30], z[30:], y[30:]))
    grid = (0.0, 1e-2, 1e-1, 1.0)
    probe = LinearProbe.fit(zt, yt, zv, yv, "ke", "ckpt-a", ridges=grid)
    scores = [r2_score(zv @ w + b, yv) for w, b in ridge_path(zt, yt, grid)]
    assert probe.info.ridge == grid[int(np.argmax(scores))]
    assert probe.info.r2_validation == pytest.approx(max(scores), abs=1e-5)
    pred = probe(zv.float()).double().numpy()
    r2 = 1 - np.sum((yv.numpy() - pred) ** 2) / np.sum((yv.numpy() - yv.numpy().mean()) ** 2)
    assert r2 == pytest.approx(probe.info.r2_validation, abs=1e-4)


def test_save_load_roundtrip_and_refusal_of_another_checkpoint(tmp_path):
    z, y = make_data()
    zt, yt = torch.tensor(z), torch.tensor(y)
    probe = LinearProbe.fit(zt, yt, zt, yt, "ke", "sha-of-a").with_test_score(zt, yt)
    probe.save(tmp_path)
    meta = json.loads((tmp_path / "probe-ke.json").read_text())
    assert meta["checkpoint_id"] == "sha-of-a" and meta["observable"] == "ke" and meta["r2_test"] > 0.99
    back = LinearProbe.load(tmp_path, "ke", "sha-of-a", zt.shape[-1])
    assert torch.equal(back(zt.float()), probe(zt.float()))
    with pytest.raises(ValueError, match="fitted on checkpoint 'sha-of-a'"):
        LinearProbe.load(tmp_path, "ke", "sha-of-b", zt.shape[-1])
    with pytest.raises(FileNotFoundError, match="probe fit"):
        LinearProbe.load(tmp_path, "enstrophy", "sha-of-a", zt.shape[-1])


def test_bad_probe_files_are_clear_errors(tmp_path):
    """A probe pair that does not belong together, or that is not a probe, is refused by name."""
    z, y = make_data()
    zt, yt = torch.tensor(z), torch.tensor(y)
    d = zt.shape[-1]
    stem = LinearProbe.fit(zt, yt, zt, yt, "ke", "sha").save(tmp_path)
    meta, weights = stem.with_suffix(".json"), stem.with_suffix(".safetensors")
    good_meta, good_weights = meta.read_text(), weights.read_bytes()
    with pytest.raises(ValueError, match="latent"):  # read against a model of another latent size
        LinearProbe.load(tmp_path, "ke", "sha", d + 1)
    meta.write_text(json.dumps({**json.loads(good_meta), "colour": "blue"}))
    with pytest.raises(ValueError, match="not a pdejepa probe description"):
        LinearProbe.load(tmp_path, "ke", "sha", d)
    meta.write_text("{not json")
    with pytest.raises(ValueError, match="not a pdejepa probe description"):
        LinearProbe.load(tmp_path, "ke", "sha", d)
    meta.write_text(good_meta)
    weights.write_bytes(good_weights[: len(good_weights) // 2])  # truncated (or half-saved) weights
    with pytest.raises(ValueError, match="not the file probe-ke.json describes"):
        LinearProbe.load(tmp_path, "ke", "sha", d)
    # a consistent pair whose weights are not a probe: corrupt safetensors, and the wrong shape
    for blob in (b"garbage bytes", None):
        if blob is None:
            save_file({"weight": torch.zeros(2, d + 3), "bias": torch.zeros(1)}, str(weights))
        else:
            weights.write_bytes(blob)
        meta.write_text(json.dumps({**json.loads(good_meta), "weights_sha256": sha256_file(weights)}))
        with pytest.raises(ValueError, match="corrupt or not a safetensors|holds no probe"):
            LinearProbe.load(tmp_path, "ke", "sha", d)
    # NaN weights, saved under their own hash (a fit on a NaN truth wrote them): refused as they load
    save_file({"weight": torch.full((d,), float("nan")), "bias": torch.zeros(1)}, str(weights))
    meta.write_text(json.dumps({**json.loads(good_meta), "weights_sha256": sha256_file(weights)}))
    with pytest.raises(ValueError, match="holds NaN or infinite weights"):
        LinearProbe.load(tmp_path, "ke", "sha", d)


def test_a_fit_refuses_non_finite_data_no_samples_and_no_ridge():
    """A NaN truth gave NaN weights that save wrote; no samples and no ridge weight were deep
    linear-algebra errors."""
    z, y = make_data()
    zt, yt = torch.tensor(z), torch.tensor(y)
    bad = yt.clone()
    bad[3] = float("nan")
    with pytest.raises(ValueError, match="hold NaN or infinite values"):
        LinearProbe.fit(zt, bad, zt, yt, "ke", "sha")
    with pytest.raises(ValueError, match="needs training and validation samples, got 0"):
        LinearProbe.fit(zt[:0], yt[:0], zt, yt, "ke", "sha")
    with pytest.raises(ValueError, match="at least one ridge weight"):
        LinearProbe.fit(zt, yt, zt, yt, "ke", "sha", ridges=())


@pytest.mark.parametrize("field, value, msg", [
    ("out_shape", "ab", "out_shape must be a list of positive integers"), ("out_shape", [0], "out_shape"),
    ("out_shape", [True], "out_shape"), ("per_step", "no", "per_step must be true or false"),
    ("ridge", 0.1, "ridge must be a list of numbers >= 0, one per step"), ("ridge", [0.0, -1.0, 0.0, 0.0], "ridge"),
    ("ridge", [0.0], "lists 1 ridge weights for the 4 rollout steps"), ("r2_test", "x", "r2_test must be a number"),
    ("corruption", 5, "corruption must be a string or null"), ("observable", ["ke"], "observable must be a string"),
])
def test_an_edited_probe_description_is_refused_by_name(tmp_path, field, value, msg):
    """Only the weights are hashed: a description field of the wrong type is a one-line error
    naming the file and the field, not a TypeError in a reshape or "no" read as true."""
    z = torch.tensor(rng.normal(size=(50, 4, 3)))
    stem = LinearProbe.fit(z, z.sum(-1), z, z.sum(-1), "ke", "sha", per_step=True).save(tmp_path)
    meta = stem.with_suffix(".json")
    assert LinearProbe.load(tmp_path, "ke", "sha", 3).steps == 4
    meta.write_text(json.dumps({**json.loads(meta.read_text()), field: value}))
    with pytest.raises(ValueError, match=f"{re.escape(str(meta))}.*{msg}"):
        LinearProbe.load(tmp_path, "ke", "sha", 3)


def test_per_step_probe_is_least_squares_per_step_and_pools_r2():
    n, h, d = 300, 3, 5
    z = rng.normal(size=(n, h, d))
    w, b = rng.normal(size=(h, d)), np.array([0.1, -0.4, 2.0])  # each step its own map
    y = np.einsum("nhd,hd->nh", z, w) + b + 0.01 * rng.normal(size=(n, h))
    zt, yt = torch.tensor(z), torch.tensor(y)
    probe = LinearProbe.fit(zt[:200], yt[:200], zt[200:], yt[200:], "ke", "sha", ridges=(0.0,), per_step=True)
    assert probe.info.per_step and probe.steps == h and probe.info.ridge == [0.0] * h
    for k in range(h):  # step k is plain least squares on step k's rows alone
        ref, *_ = np.linalg.lstsq(np.c_[z[:200, k], np.ones(200)], y[:200, k], rcond=None)
        np.testing.assert_allclose(probe.weight[k].numpy(), ref[:-1], atol=1e-5)
        assert probe.bias[k].item() == pytest.approx(ref[-1], abs=1e-5)
    pred = np.einsum("nhd,hd->nh", z[200:], probe.weight.double().numpy()) + probe.bias.double().numpy()
    pooled = 1 - np.sum((y[200:] - pred) ** 2) / np.sum((y[200:] - y[200:].mean()) ** 2)
    assert probe.info.r2_validation == pytest.approx(pooled, abs=1e-6) and pooled > 0.999
    shared = LinearProbe.fit(zt[:200], yt[:200], zt[200:], yt[200:], "ke", "sha", ridges=(0.0,))
    assert shared.info.r2_validation < 0.9  # one map cannot read three different ones
    assert shared(zt.float()).shape == (n, h)  # a shared probe reads any number of steps
    with pytest.raises(ValueError, match=r"reads \(\.\.\., 3, D\)"):
        probe(torch.zeros(4, 5, d))


def test_per_step_probe_roundtrip(tmp_path):
    z = torch.tensor(rng.normal(size=(50, 4, 3)))
    y = z.sum(-1) * torch.arange(1, 5)
    probe = LinearProbe.fit(z, y, z, y, "ke", "sha", per_step=True).with_test_score(z, y)
    probe.save(tmp_path)
    back = LinearProbe.load(tmp_path, "ke", "sha", 3)
    assert back.info == probe.info and back.steps == 4
    assert torch.equal(back(z.float()), probe(z.float()))


class RampModel:
    """Toy world model on fields whose KE grows by 1 per native frame: the latent is the KE and
    each latent step adds ``stride``, so a correctly indexed rollout predicts the true KE."""

    config = SimpleNamespace(stride=2, history=4, pad_action=2.0)

    def encode(self, fields, mask=None):
        return kinetic_energy(fields)[..., None]

    def pad_history(self, z, a):
        k = self.config.history
        if z.shape[1] < k:
            z = torch.cat([z[:, :1].expand(-1, k - z.shape[1], -1), z], dim=1)
            a = torch.cat([torch.full((a.shape[0], k - 1 - a.shape[1]), 2.0), a], dim=1)
        return z[:, -k:], a[:, -(k - 1):]

    def rollout(self, z_hist, a_hist, actions):
        steps = torch.arange(1, actions.shape[1] + 1, dtype=z_hist.dtype)
        return z_hist[:, -1:, :] + self.config.stride * steps[None, :, None]


def test_rollout_latents_pair_each_prediction_with_the_true_observable_at_its_time():
    t = np.arange(21, dtype=np.float64)
    speed = np.sqrt(2 * t)  # uniform field: KE = speed^2 / 2 = t
    fields = np.broadcast_to(speed[None, :, None, None, None], (3, 21, 21, 21, 2)) / np.sqrt(2)
    z, q = rollout_latents(RampModel(), torch.tensor(fields), torch.full((3, 20), 2.0), kinetic_energy, horizon=3)
    assert z.shape == (3 * (11 - 3), 3, 1) and q.shape == (3 * (11 - 3), 3)
    np.testing.assert_allclose(z[..., 0].numpy(), q.numpy(), atol=1e-4)
    assert q.max().item() == pytest.approx(20.0)  # the last start reaches the last latent frame


def test_rollout_latents_with_a_real_world_model():
    from pdejepa.model import MODEL_PRESETS, WorldModel

    model = WorldModel(MODEL_PRESETS["tiny"]).eval()
    fields = torch.randn(2, 21, 21, 21, 2)
    z, q = rollout_latents(model, fields, torch.rand(2, 20) * 4, kinetic_energy, horizon=5)
    assert z.shape == (2 * (11 - 5), 5, model.config.latent_dim) and q.shape == z.shape[:2]
    assert torch.isfinite(z).all()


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


def test_a_readout_saved_for_another_horizon_serves_plans_of_that_horizon(tmp_path):
    from pdejepa.plan.probe import load_readout, save_horizon

    def fit(h, per_step=True):
        z, y = torch.tensor(rng.normal(size=(40, h, 4))), torch.tensor(rng.normal(size=(40, h, 3, 3, 2)))
        return LinearProbe.fit(z, y, z, y, "field", "sha", per_step=per_step)

    model = SimpleNamespace(checkpoint_id="sha", config=SimpleNamespace(latent_dim=4))
    five, three = fit(5), fit(3)
    assert save_horizon(tmp_path, "field", "clean", 5, True) is None  # none there yet: it is the checkpoint's own
    five.save(tmp_path)
    assert save_horizon(tmp_path, "field", "clean", 5, True) is None  # a refit replaces it
    assert save_horizon(tmp_path, "field", "clean", 3, True) == 3
    assert save_horizon(tmp_path, "field", "clean", 3, False) is None  # a shared readout reads any horizon
    assert three.save(tmp_path, 3).name == "probe-field-h3"
    z3, z5 = torch.randn(2, 3, 4), torch.randn(2, 5, 4)
    for horizon in (None, 5):
        assert torch.equal(load_readout(tmp_path, "field", model, horizon=horizon)(z5), five(z5))
    assert torch.equal(load_readout(tmp_path, "field", model, horizon=3)(z3), three(z3))
    with pytest.raises(ValueError, match=r"reads 5 rollout steps, not 4; fit one for 4 .*--horizon 4"):
        load_readout(tmp_path, "field", model, horizon=4)
    with pytest.raises(FileNotFoundError, match="no robust 'field' readout"):
        load_readout(tmp_path, "field", model, "robust", horizon=3)
    # a file whose name says another horizon than its weights read is refused
    for ext in ("json", "safetensors"):
        shutil.copy(tmp_path / f"probe-field-h3.{ext}", tmp_path / f"probe-field-h4.{ext}")
    with pytest.raises(ValueError, match="reads 3 rollout steps, not the 4 its name says"):
        load_readout(tmp_path, "field", model, horizon=4)
    (tmp_path / "probe-field-h4.safetensors").unlink()  # half a pair: refused, with the fit that makes it
    with pytest.raises(FileNotFoundError, match=r"probe-field-h4\.\{json,safetensors\}.*--horizon 4"):
        load_readout(tmp_path, "field", model, horizon=4)
    shared = fit(5, per_step=False)
    shared.save(tmp_path)
    assert torch.equal(load_readout(tmp_path, "field", model, horizon=4)(z3), shared(z3))


def test_a_field_error_first_scored_in_inference_mode_can_then_be_differentiated():
    """The quadratic form's Gram root is built once and kept: a planner that differentiates
    through the readout (gradient steps) after one that planned in inference mode (two
    controllers on one readout, as benchmarks/plan_latency.py --compare runs them) gets its
    gradient, equal to autograd through the plainly decoded error."""
    h, d, shape = 3, 4, (3, 3, 2)  # 18 values > 4 latent dims: the quadratic form
    z = torch.tensor(rng.normal(size=(40, h, d)))
    y = torch.tensor(rng.normal(size=(40, h, *shape)))
    probe = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True)
    goal = torch.tensor(rng.normal(size=(h, math.prod(shape)))).float()
    cand = torch.tensor(rng.normal(size=(1, 2, h, d))).float()
    with torch.inference_mode():
        probe.square_error(cand, goal)
    x = cand.clone().requires_grad_(True)
    probe.square_error(x, goal).sum().backward()
    xd = cand.double().requires_grad_(True)
    (probe(xd).double() - goal.double()).square().sum().backward()
    torch.testing.assert_close(x.grad.double(), xd.grad, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("shape", [(4, 4, 2), (6, 1)], ids=["quadratic-form", "decoded"])
def test_the_field_error_without_decoding_equals_the_decoded_one(shape):
    """square_error against ||readout(z) - y||^2 computed plainly in float64: by its quadratic
    form where the field has more values than the latent (32 > 8), else by decoding step by step
    (6 <= 8, no Gram matrix built); the field term uses it unless the fields were decoded anyway."""
    from pdejepa.plan.costs import Goal, Objective, Readouts

    h, d, m = 5, 8, math.prod(shape)
    z = torch.tensor(rng.normal(size=(60, h, d)))
    y = torch.tensor(rng.normal(size=(60, h, *shape)))
    probe = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True)
    cand = torch.tensor(rng.normal(size=(2, 7, h, d))).float()
    goal = torch.tensor(rng.normal(size=(h, m))).float()
    plain = (probe(cand.double()).double() - goal.double()).square().sum(dim=-1)
    torch.testing.assert_close(probe.square_error(cand, goal).double(), plain, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(probe.square_error(cand, goal[0]).double(),
                               (probe(cand.double()).double() - goal[0].double()).square().sum(dim=-1), rtol=1e-5, atol=1e-5)
    per_episode = torch.tensor(rng.normal(size=(2, 1, h, m))).float()  # a goal of each episode
    torch.testing.assert_close(probe.square_error(cand, per_episode).double(),
                               (probe(cand.double()).double() - per_episode.double()).square().sum(dim=-1),
                               rtol=1e-5, atol=1e-5)
    assert ("_sqrt_gram" in vars(probe)) == (m > d)
    readouts = Readouts(field=probe, field_shape=shape)
    acts = torch.full((2, 7, h), 2.0)
    fast = Objective("field").bind(Goal(fields=goal), readouts, 2, NS2D)(cand, acts)
    torch.testing.assert_close(fast.double(), plain.sum(-1) / math.prod(shape[:-1]), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="per-step multi-output"):
        scalar = y.reshape(60, h, -1)[..., 0]
        LinearProbe.fit(z, scalar, z, scalar, "ke", "sha", per_step=True).square_error(cand, goal)


@pytest.mark.parametrize("shape", [(4, 4, 2), (6, 1)], ids=["quadratic-form", "decoded"])
def test_a_cost_about_reference_latents_equals_the_decoded_one_and_decodes_no_field(shape, monkeypatch):
    """BoundCost.about(z0): the field readout's quadratic form expanded about z0 once, its values
    and gradients at latents near z0 those of ||readout(z) - y||^2 decoded plainly in float64, and
    no field decoded after the expansion. Where the field is the smaller (6 <= 8 values) or a
    term reads the decoded field, the cost is itself."""
    from pdejepa.plan.costs import Goal, Objective, Readouts

    h, d, m = 5, 8, math.prod(shape)
    z = torch.tensor(rng.normal(size=(60, h, d)))
    y = torch.tensor(rng.normal(size=(60, h, *shape)))
    probe = LinearProbe.fit(z, y, z, y, "field", "sha", per_step=True)
    readouts = Readouts(field=probe, field_shape=shape)
    goal = torch.tensor(rng.normal(size=(h, m))).float()
    cost = Objective("field:3 + action:0.5").bind(Goal(fields=goal), readouts, 2, NS2D)
    z0 = torch.tensor(rng.normal(size=(2, 1, h, d))).float()
    near = z0 + 0.01 * torch.tensor(rng.normal(size=z0.shape)).float()
    acts = torch.full((2, 1, h), 2.5)
    local = cost.about(z0)
    if m <= d:
        assert local is cost
        return
    calls = []
    monkeypatch.setattr(probe, "forward", lambda x, real=probe.forward: calls.append(1) or real(x))
    x = near.clone().requires_grad_(True)
    value = local(x, acts)
    value.sum().backward()
    assert not calls  # the expansion decoded once, before
    xd = near.double().requires_grad_(True)
    plain = 3 * (probe(xd).double() - goal.double()).square().sum(-1).sum(-1) / math.prod(shape[:-1]) \
        + 0.5 * (acts.double() - 2.0).square().sum(-1)
    plain.sum().backward()
    torch.testing.assert_close(value.double(), plain.detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(x.grad.double(), xd.grad, rtol=1e-4, atol=1e-5)
    assert torch.equal(local(z0, acts), cost(z0, acts))  # at z0 the same number to the bit
    decoding = Objective("field:3 + field-ke:1").bind(Goal(fields=goal, values={"ke": torch.tensor(0.1)}),
                                                     readouts, 2, NS2D)
    assert decoding.about(z0) is decoding
