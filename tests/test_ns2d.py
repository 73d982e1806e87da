"""The fast solver against an independent plain transcription of the Gym's loop, and the
benchmark's known values."""

import numpy as np
import pytest
import torch

from pdejepa import metrics
from ns2d_gym_loop import _pressure, reference_rollout
from pdejepa.problems.ns2d.initial_conditions import gym_initial_condition, gym_initial_conditions
from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig, pressure_map, rollout, solver
from pdejepa.problems.ns2d.targets import PULSES, named_target, pulse_signal, target_from_actions
from pdejepa.problems.ns2d import reward as ns2d_reward

T = DEFAULT_CONFIG.n_steps


def _cases():
    rs = np.random.RandomState(123)
    fields = [rs.uniform(-5, 5, (21, 21, 2)), rs.normal(0, 2, (21, 21, 2)),
              gym_initial_condition(3)[0], np.zeros((21, 21, 2))]
    bang = np.repeat(rs.randint(0, 2, T // 10 + 1) * 4.0, 10)[:T]
    actions = [rs.uniform(0, 4, T), bang, np.zeros(T), np.full(T, 4.0)]
    pressure = [np.zeros((21, 21)), rs.normal(0, 1, (21, 21)), np.full((21, 21), 2.0), np.zeros((21, 21))]
    return np.stack(fields), np.stack(actions), np.stack(pressure)


def test_rollout_matches_plain_gym_loop_over_199_steps():
    fields, actions, pressure = _cases()
    fast = rollout(fields, actions, pressure)
    assert fast.shape == (4, T + 1, 21, 21, 2) and fast.dtype == np.float64
    ref = reference_rollout(fields, actions, pressure)  # the four envs side by side in the plain loop
    for b in range(4):
        assert np.abs(fast[b] - ref[b]).max() <= 1e-9, b
        # side by side, each env is bit for bit the env alone (shown on its first steps)
        assert np.array_equal(reference_rollout(fields[b], actions[b, :2], pressure[b]), ref[b, :3]), b


def test_pressure_map_equals_2000_sweeps():
    rs = np.random.RandomState(0)
    u, v, p = rs.normal(size=(3, 21, 21))
    m, n = pressure_map()
    ref = _pressure(u, v, p, DEFAULT_CONFIG)
    dx = DEFAULT_CONFIG.dx
    rhs = DEFAULT_CONFIG.density / DEFAULT_CONFIG.dt * (
        (u[1:-1, 2:] - u[1:-1, :-2]) / (2 * dx) + (v[2:, 1:-1] - v[:-2, 1:-1]) / (2 * dx))
    fast = (m @ p.reshape(-1) + n @ rhs.reshape(-1)).reshape(21, 21)
    assert np.abs(fast - ref).max() <= 1e-10 * max(1.0, np.abs(ref).max())


def test_linear_target_known_values():
    t = named_target("linear")
    np.testing.assert_allclose(t.actions, 4 - 0.01 * (np.arange(T) + 1), atol=1e-12)
    np.testing.assert_allclose(t.fields[1, -1, 1:-1, 0], 3.99, atol=1e-12)
    np.testing.assert_allclose(t.fields[199, -1, 1:-1, 0], 2.01, atol=1e-12)
    assert t.fields[0, -1, 0, 0] == 0 and t.fields[0, -1, -1, 0] == 0
    replay = rollout(t.fields[0][None], t.actions[None])
    assert ns2d_reward.native_reward(replay, t.fields, t.actions[None])[0] == pytest.approx(-13.2335, abs=1e-4)


@pytest.mark.parametrize("n, const_reward, const_ci, const_late, replay_reward, replay_late", [
    (50, -11.080, 0.787, 0.05548, -18.203, 0.00360),
    (10, -11.497, None, None, -18.587, None),
])
def test_gym_seeded_episodes_known_values(n, const_reward, const_ci, const_late, replay_reward, replay_late):
    t = named_target("linear")
    f0, p0 = gym_initial_conditions(range(n))
    const = np.full((n, T), 2.5)
    out = rollout(f0, const, p0)
    mean, ci = metrics.mean_ci95(ns2d_reward.native_reward(out, t.fields, const))
    assert mean == pytest.approx(const_reward, abs=5e-4)
    if const_ci is not None:
        assert ci == pytest.approx(const_ci, abs=5e-4)
        assert metrics.late_field_rmse(out, t.fields).mean() == pytest.approx(const_late, abs=5e-6)
    replay = np.tile(t.actions, (n, 1))
    out = rollout(f0, replay, p0)
    assert ns2d_reward.native_reward(out, t.fields, replay).mean() == pytest.approx(replay_reward, abs=5e-4)
    if replay_late is not None:
        assert metrics.late_field_rmse(out, t.fields).mean() == pytest.approx(replay_late, abs=5e-6)


def test_gym_initial_condition_matches_global_seed_draw_without_touching_it():
    np.random.seed(999)
    before = np.random.get_state()[1].copy()
    f, p = gym_initial_condition(7)
    assert (np.random.get_state()[1] == before).all()
    np.random.seed(7)
    u0, v0, p0 = np.random.uniform(-5, 5), np.random.uniform(-5, 5), np.random.uniform(-5, 5)
    assert (f[..., 0] == u0).all() and (f[..., 1] == v0).all() and p == p0


def test_pulse_targets_follow_the_paper_formula():
    params = {"A": (2.4, [(1.10, .040, .012), (-1.00, .095, .015), (1.20, .155, .010)])}
    t = np.arange(1, 200) * 1e-3
    a0, pulses = params["A"]
    plain = a0 + sum(c * np.exp(-0.5 * ((t - m) / s) ** 2) for c, m, s in pulses)
    target = named_target("A")
    np.testing.assert_allclose(target.actions, plain, atol=1e-12)
    assert target.initial_lid == pytest.approx(pulse_signal(PULSES["A"], 0.0))
    for name in "ABC":
        acts = named_target(name).actions
        assert 0 <= acts.min() and acts.max() <= 4
    rmse = [np.sqrt(np.mean((named_target(a).actions - named_target(b).actions) ** 2))
            for a, b in [("A", "B"), ("A", "C"), ("B", "C")]]
    assert 0.8 < min(rmse) and max(rmse) < 1.0  # the paper: 0.844 to 0.993


def test_float32_option_and_torch_outputs():
    fields, actions, _ = _cases()
    f64 = rollout(fields[:2], actions[:2])
    f32 = rollout(fields[:2], actions[:2], dtype=torch.float32)
    assert f32.dtype == np.float64 and np.abs(f32 - f64).max() < 1e-3
    out = rollout(torch.as_tensor(fields[:2]), torch.as_tensor(actions[:2]))
    assert isinstance(out, torch.Tensor) and np.abs(out.numpy() - f64).max() == 0


def test_rollout_is_differentiable_through_actions_and_initial_fields():
    rs = np.random.RandomState(1)
    f0 = torch.tensor(rs.normal(0, 1, (1, 21, 21, 2)), requires_grad=True)
    acts = torch.tensor(rs.uniform(1, 3, (1, 6)), requires_grad=True)
    target = torch.as_tensor(rs.normal(0, 1, (1, 7, 21, 21, 2)))

    def loss(a, f):
        return ((rollout(f, a) - target) ** 2).mean()

    assert torch.autograd.gradcheck(loss, (acts, f0), eps=1e-6, atol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    fields, actions, _ = _cases()
    cpu = rollout(fields, actions)
    gpu = rollout(fields, actions, device="cuda")
    assert np.abs(gpu - cpu).max() <= 1e-9


def test_error_paths():
    good_f, good_a = np.zeros((2, 21, 21, 2)), np.full((2, 5), 2.0)
    with pytest.raises(ValueError, match="initial_fields"):
        rollout(np.zeros((2, 20, 21, 2)), good_a)
    with pytest.raises(ValueError, match="actions"):
        rollout(good_f, np.zeros((3, 5)))
    bad = good_a.copy()
    bad[0, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        rollout(good_f, bad)
    with pytest.raises(ValueError, match="stability"):
        NSConfig(dt=0.01)
    with pytest.raises(ValueError, match="shape"):
        target_from_actions(np.full(10, 2.0))
    with pytest.raises(ValueError, match="range"):
        target_from_actions(np.full(T, 5.0))


@pytest.mark.parametrize("fields, lid", [(0.0, 100.0), (1e3, 2.0)])
def test_a_rollout_that_blows_up_is_an_error_naming_its_step(fields, lid):
    """A lid of 100 or fields of 1e3 (far outside the Gym's range) diverge; the rollout says at
    which step, instead of returning inf/NaN frames. The step named is the first one at which
    a plain step-by-step check of the same simulation fails."""
    f0, acts = np.full((2, 21, 21, 2), fields), np.full((2, 199), lid)
    sim, first_bad = solver(), None
    state = sim.initial_state(f0)
    for k in range(199):
        state = sim.step(state, acts[:, k])
        if not (np.abs(state.fields) <= 1e6).all():
            first_bad = k + 1
            break
    assert first_bad is not None
    with pytest.raises(ValueError, match=f"blew up after native step {first_bad} "):
        rollout(f0, acts)
    with pytest.raises(ValueError, match=f"blew up after native step {first_bad} "):
        rollout(torch.tensor(f0), torch.tensor(acts))
