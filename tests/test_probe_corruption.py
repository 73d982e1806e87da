"""Corruption-fitted probe data (the mix, its parser, the corrupted measurements, clean truths)
and the one latent-step action rule shared by the training windows and the probes."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pdejepa.corruption import Corruption, CorruptionMix, Sensor, parse_corruption_mix, recent_rms
from pdejepa.data.actions import latent_step_actions
from pdejepa.data.dataset import TrajectoryDataset, WindowSampler
from pdejepa.problems.ns2d.reward import kinetic_energy
from pdejepa.plan.probe_data import dataset_rollout_latents, measured_frames, rollout_latents


# ------------------------------------------------------------------ the spec
def test_parse_corruption_mix_and_its_canonical_spec():
    mix = parse_corruption_mix("noise:0.05-0.15,missing:0.05-0.25")
    assert mix == CorruptionMix(noise=(0.05, 0.15), missing=(0.05, 0.25))
    assert str(mix) == mix.spec == "noise:0.05-0.15,missing:0.05-0.25"
    assert parse_corruption_mix(" missing : 0.2 , noise:0.1 ") == CorruptionMix(noise=(0.1, 0.1), missing=(0.2, 0.2))
    assert parse_corruption_mix("missing:0.2,noise:0.1").spec == "noise:0.1,missing:0.2"  # canonical order
    assert parse_corruption_mix("missing:0.2-0.2").spec == "missing:0.2"
    for spec in ("noise:1e-05-0.5", "noise:0-9.5", "missing:0.0-0.999", "noise:.5"):
        mix = parse_corruption_mix(spec)
        assert parse_corruption_mix(mix.spec) == mix


@pytest.mark.parametrize("spec", [
    "", " ", "noise", "noise:", "noise:-0.1", "noise:0.2-0.1", "noise:inf", "noise:nan", "noise:1e400",
    "noise:10", "missing:1", "missing:1.0", "missing:0.5-1", "noise:0.1,noise:0.2", "blur:0.1",
    "noise:0.1-0.2-0.3", "noise:0.1;missing:0.2", "noise:0.1,", "noise:a-b", "noise=0.1"])
def test_bad_corruption_mix_specs_show_the_expected_form(spec):
    with pytest.raises(ValueError, match="noise:0.05-0.15,missing:0.05-0.25"):
        parse_corruption_mix(spec)


def test_direct_construction_is_validated():
    with pytest.raises(ValueError, match="at least one model"):
        CorruptionMix()
    with pytest.raises(ValueError, match="bad range"):
        CorruptionMix(missing=(0.3, 0.1))


def test_the_sampling_rule_clean_or_one_listed_model_then_a_uniform_level():
    mix = parse_corruption_mix("noise:0.05-0.15,missing:0.05-0.25")
    rng = np.random.default_rng(0)
    draws = [mix.draw(rng) for _ in range(3000)]
    clean = [c for c in draws if c.clean]
    noisy = [c.noise for c in draws if c.noise > 0]
    masked = [c.missing for c in draws if c.missing > 0]
    assert all(c.noise == 0 or c.missing == 0 for c in draws)  # one model per trajectory
    for n in (len(clean), len(noisy), len(masked)):
        assert abs(n / 3000 - 1 / 3) < 0.03
    assert 0.05 <= min(noisy) and max(noisy) <= 0.15 and np.mean(noisy) == pytest.approx(0.1, abs=0.005)
    assert 0.05 <= min(masked) and max(masked) <= 0.25 and np.mean(masked) == pytest.approx(0.15, abs=0.01)


# ------------------------------------------------------------------ the measurements
def test_a_missing_mix_hides_its_fraction_with_a_mask_fixed_per_trajectory():
    fields = torch.as_tensor(np.random.default_rng(1).normal(size=(6, 21, 21, 21, 2)))
    rngs = [np.random.default_rng([0, k]) for k in range(6)]
    frames, mask = measured_frames(fields, 2, parse_corruption_mix("missing:0.2-0.2"), rngs)
    clean = fields[:, ::2].float()
    assert frames.shape == clean.shape and mask.shape == clean.shape[:-1]
    hidden = (mask == 0).sum(dim=(2, 3)).numpy()  # (B, J)
    assert (hidden == hidden[:, :1]).all() and torch.equal(mask, mask[:, :1].expand_as(mask))  # fixed in time
    masked = hidden[:, 0] > 0
    assert 0 < masked.sum() < 6  # clean or missing, drawn per trajectory
    assert (hidden[masked] == round(0.2 * 441)).all() and (hidden[~masked] == 0).all()
    assert hidden[masked][0, 0] / 441 == pytest.approx(0.2, abs=1 / 441)
    m = mask[..., None].expand_as(frames) == 1
    assert torch.equal(frames[m], clean[m]) and (frames[~m] == 0).all()
    assert len({tuple(np.flatnonzero(mask[b, 0].numpy() == 0)) for b in np.flatnonzero(masked)}) == masked.sum()


def test_a_missing_mix_masks_a_1d_problems_nodes_too():
    """On the transport PDE's (B, T+1, 100, 1) trajectories the mask is (B, J, 100), and the
    trajectories the mix leaves clean get all ones (a regression: the all-observed mask was 2D)."""
    fields = torch.as_tensor(np.random.default_rng(3).normal(size=(6, 9, 100, 1)))
    rngs = [np.random.default_rng([0, k]) for k in range(6)]
    frames, mask = measured_frames(fields, 2, parse_corruption_mix("missing:0.25-0.25"), rngs)
    assert frames.shape == (6, 5, 100, 1) and mask.shape == (6, 5, 100)
    hidden = (mask[:, 0] == 0).sum(dim=1).numpy()
    assert 0 < (hidden > 0).sum() < 6 and set(hidden) == {0, 25}
    assert torch.equal(mask, mask[:, :1].expand_as(mask))


def test_noise_has_std_noise_times_the_rms_of_the_last_window_native_frames():
    rng = np.random.default_rng(2)
    t = np.arange(41)
    # amplitude growing in time and unequal channels: the recent window, not the whole history, sets the scale
    f = rng.normal(size=(41, 21, 21, 2)) * (1.0 + t)[:, None, None, None] * np.array([1.0, 3.0])
    times = range(0, 41, 2)
    mix = parse_corruption_mix("noise:0.1")
    ratios, n_noisy = [], 0
    for k in range(8):
        meas, mask = mix.measure(f, times, np.random.default_rng([0, k]))
        assert mask is None
        if np.array_equal(meas, f[::2]):
            continue  # drawn clean
        n_noisy += 1
        for j, tj in enumerate(times):
            rms = recent_rms(f[None, : tj + 1], 10)[0]
            assert rms == pytest.approx(np.sqrt(np.mean(f[max(0, tj - 9): tj + 1] ** 2, axis=(0, 1, 2))))
            ratios.append((meas[j] - f[tj]).std(axis=(0, 1)) / (0.1 * rms))
    assert 0 < n_noisy < 8
    ratios = np.array(ratios)
    assert ratios.mean() == pytest.approx(1.0, abs=0.02) and np.abs(ratios - 1).max() < 0.15


def test_the_sensor_measures_as_before_the_move():
    """Sensor.measure's noise is still std noise x recent_rms (the factored formula)."""
    hist = np.random.default_rng(0).normal(size=(2, 12, 21, 21, 2)) * np.array([1.0, 3.0])
    s = Sensor(Corruption(noise=0.1), [0, 1], (21, 21, 2))
    meas, _ = s.measure(hist)
    ref = [np.random.default_rng([0, k]).standard_normal((21, 21, 2)) for k in (0, 1)]
    rms = np.sqrt(np.mean(np.square(hist[:, -10:]), axis=(1, 2, 3)))
    assert np.array_equal(meas, hist[:, -1] + 0.1 * rms[:, None, None, :] * np.stack(ref))


# ------------------------------------------------------------------ probe data on a real checkpoint
@pytest.fixture(scope="module")
def model_and_data(tiny_corpus, tiny_checkpoint):
    from pdejepa.model import WorldModel

    model = WorldModel.load(tiny_checkpoint)
    model.float()
    with TrajectoryDataset(tiny_corpus) as data:
        yield model, data


MIX, SEED = "noise:0.05-0.15,missing:0.05-0.25", 8  # seed 8: two of the five trajectories drawn clean


def test_corrupted_probe_data_deterministic_batch_independent_with_clean_truths(model_and_data):
    model, data = model_and_data
    idx, mix = [0, 3, 5, 8, 11], parse_corruption_mix(MIX)
    z0, q0 = dataset_rollout_latents(model, data, idx, kinetic_energy, 5)
    z1, q1 = dataset_rollout_latents(model, data, idx, kinetic_energy, 5, batch=32, corruption=mix, seed=SEED)
    z2, q2 = dataset_rollout_latents(model, data, idx, kinetic_energy, 5, batch=32, corruption=mix, seed=SEED)
    z3, q3 = dataset_rollout_latents(model, data, idx, kinetic_energy, 5, batch=2, corruption=mix, seed=SEED)
    z4, _ = dataset_rollout_latents(model, data, idx, kinetic_energy, 5, batch=32, corruption=mix, seed=SEED + 1)
    assert torch.equal(z1, z2) and torch.equal(q1, q2)  # deterministic given the seed
    assert torch.equal(q1, q0)  # truths: the clean fields' observable
    assert not torch.allclose(z1, z0) and not torch.allclose(z1, z4)

    # batch-size independence: same draws per trajectory (rows are start-major within a batch)
    n, s = len(idx), z1.shape[0] // len(idx)

    def by_traj(x, sizes):  # (starts, trajectories, ...)
        return torch.cat([c.reshape(s, b, *x.shape[1:]) for c, b in zip(x.split([s * b for b in sizes]), sizes)], 1)

    assert torch.equal(by_traj(q3, [2, 2, 1]), by_traj(q0, [n]))
    np.testing.assert_allclose(by_traj(z3, [2, 2, 1]).numpy(), by_traj(z1, [n]).numpy(), rtol=1e-5, atol=1e-5)

    # per trajectory: the rows of those drawn clean equal the clean run's, the others differ
    same = (by_traj(z1, [n]) - by_traj(z0, [n])).abs().amax(dim=(0, 2, 3)) < 1e-6
    drawn_clean = [mix.draw(np.random.default_rng([SEED, i])).clean for i in idx]
    assert same.tolist() == drawn_clean and 0 < sum(drawn_clean) < n


def test_without_corruption_nothing_changes(model_and_data):
    """The clean path encodes the clean strided frames with no mask, as before."""
    model, data = model_and_data
    fields, actions = torch.as_tensor(data.fields([1, 2])), torch.as_tensor(data.actions[[1, 2]])
    z, q = rollout_latents(model, fields, actions, kinetic_energy, 5)
    frames = fields[:, ::2].float()
    with torch.inference_mode():
        enc = model.encode(frames)
        zh, ah = model.pad_history(enc[:, :1], actions[:, :0].float())
        first = model.rollout(zh, ah, actions[:, 0:10:2].float())
    assert torch.equal(z[:2], first)
    assert torch.equal(q[:2], kinetic_energy(frames.double()).float()[:, 1:6])


class SpyModel:
    """Records what rollout_latents encodes and which actions it rolls with; latent = mean KE."""

    def __init__(self, stride=2, history=2):
        self.config = SimpleNamespace(stride=stride, history=history, pad_action=2.0)
        self.encoded, self.actions = [], []

    def encode(self, fields, mask=None):
        self.encoded.append((fields.clone(), None if mask is None else mask.clone()))
        return kinetic_energy(fields)[..., None].float()

    def pad_history(self, z, a):
        k = self.config.history
        if z.shape[1] < k:
            z = torch.cat([z[:, :1].expand(-1, k - z.shape[1], -1), z], dim=1)
            a = torch.cat([torch.full((a.shape[0], k - 1 - a.shape[1]), 2.0), a], dim=1)
        return z[:, -k:], a[:, a.shape[1] - (k - 1):]

    def rollout(self, z_hist, a_hist, actions):
        self.actions.append(actions.clone())
        return z_hist[:, -1:].expand(-1, actions.shape[1], -1) + actions[..., None]


def test_the_encoder_gets_the_measurement_and_its_mask_the_targets_may_be_whole_fields():
    fields = torch.as_tensor(np.random.default_rng(3).normal(size=(4, 21, 21, 21, 2)))
    actions = torch.rand(4, 20) * 4
    spy = SpyModel()
    mix = parse_corruption_mix("missing:0.2-0.2")
    z, q = rollout_latents(spy, fields, actions, lambda f: f, 3, corruption=mix, seed=1, keys=[10, 11, 12, 13])
    (frames, mask), = spy.encoded
    ref = measured_frames(fields, 2, mix, [np.random.default_rng([1, k]) for k in (10, 11, 12, 13)])
    assert torch.equal(frames, ref[0]) and torch.equal(mask, ref[1]) and (mask == 0).any()
    assert q.shape == (4 * (11 - 3), 3, 21, 21, 2) and z.shape == (4 * (11 - 3), 3, 1)
    assert torch.equal(q[:4], fields[:, 2:8:2].float())  # start 0: clean frames 2, 4, 6 of each trajectory


# ------------------------------------------------------------------ one action rule
def test_latent_step_actions_is_the_window_mean_and_the_held_action_when_held():
    rng = np.random.default_rng(4)
    for stride in (1, 2, 3, 5):
        held = np.repeat(rng.uniform(0, 4, size=(3, 9)), stride, axis=1)[:, : 9 * stride - 1]  # trailing window cut
        out = latent_step_actions(held, stride)
        assert out.shape == (3, 8) and np.array_equal(out, held[:, :: stride][:, : out.shape[1]])
        held32 = torch.tensor(held, dtype=torch.float32)
        out32 = latent_step_actions(held32, stride)
        assert out32.dtype == torch.float32 and torch.equal(out32, held32[:, ::stride][:, : out.shape[1]])
    free = rng.uniform(0, 4, size=(2, 13))
    out = latent_step_actions(free, 4)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, free[:, :12].reshape(2, 3, 4).mean(-1), rtol=1e-15)
    assert not np.allclose(out, free[:, :12:4])
    np.testing.assert_allclose(latent_step_actions(torch.tensor(free), 4).numpy(), out, rtol=1e-15)
    with pytest.raises(ValueError):
        latent_step_actions(free, 0)


def test_training_windows_and_probe_data_pair_the_same_actions(tiny_corpus):
    with TrajectoryDataset(tiny_corpus) as data:
        traj = int(data.indices("train")[0])
        native = data.actions[traj]
        # the corpus holds each action for its stride: first == mean at that stride
        assert data.config.stride == 2 and np.array_equal(native[: 198: 2], native[1: 199: 2])
        for stride in (2, 4):  # at 4 the windows hold two decisions: mean != first
            horizon, history = 3, 2
            sampler = WindowSampler(data, "train", history, horizon, stride)
            _, win = sampler.windows([traj], [0])  # actions of latent steps 0 .. L-2
            spy = SpyModel(stride=stride, history=history)
            rollout_latents(spy, torch.as_tensor(data.fields([traj])), torch.as_tensor(data.actions[[traj]]),
                            kinetic_energy, horizon)
            probe = torch.cat([spy.actions[0], spy.actions[1][:, -1:]], dim=1)  # steps 0 .. horizon
            assert torch.equal(win[:, : horizon + 1], probe)
            rule = latent_step_actions(torch.as_tensor(native), stride)[None, : horizon + 1].float()
            assert torch.equal(probe, rule)
            if stride == 4:
                assert not torch.equal(probe, torch.as_tensor(native[None, :: stride][:, : horizon + 1]).float())
