"""The closed-loop runner, the baselines and the corruptions against independent references."""

import numpy as np
import pytest
import torch

from pdejepa.corruption import Corruption, Sensor
from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
from pdejepa.problems.ns2d.solver import rollout, solver
from pdejepa.problems.ns2d.targets import Target, load_target
from pdejepa.eval.controllers import ConstantController, Controller, PrivilegedController, ReplayController
from pdejepa.controller import hold
from pdejepa.eval.optimal import optimise_schedule
from pdejepa.eval.runner import run_episodes
from pdejepa.eval.true_model import TrueModelMPPI
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.problems.ns2d import NS2D
from pdejepa.problems.ns2d import reward as ns2d_reward


LINEAR = load_target("linear")


def short(target: Target, n_steps: int) -> Target:
    return Target(f"{target.name}[:{n_steps}]", target.actions[:n_steps], target.fields[: n_steps + 1],
                  target.initial_lid)


def reward(ep, target):
    return ns2d_reward.native_reward(ep.fields, target.fields, ep.actions)


def test_constant_and_replay_reproduce_the_known_values():
    seeds = range(10)
    assert reward(run_episodes(ConstantController(2.5, NS2D), LINEAR, seeds), LINEAR).mean() == pytest.approx(-11.497, abs=5e-4)
    assert reward(run_episodes(ReplayController(NS2D), LINEAR, seeds), LINEAR).mean() == pytest.approx(-18.587, abs=5e-4)


def test_runner_holds_each_action_for_the_stride_and_matches_an_open_loop_rollout():
    class Ramp(Controller):
        name, problem, stride = "ramp", NS2D, 2

        def act(self, measurement, t, mask=None):
            return np.full(self.n_episodes, 1.0 + t / 100)

    ep = run_episodes(Ramp(), short(LINEAR, 9), [3, 4])
    expected_actions = 1.0 + np.repeat(np.arange(0, 9, 2), 2)[:9] / 100
    np.testing.assert_array_equal(ep.actions, np.tile(expected_actions, (2, 1)))
    f0, p0 = gym_initial_conditions([3, 4])
    np.testing.assert_allclose(ep.fields, rollout(f0, ep.actions, p0), atol=1e-12)
    assert ep.plan_seconds.shape == (2, 5)


@pytest.mark.parametrize("problem", ["ns2d", "transport1d"])
def test_the_runner_refuses_seeds_and_initial_frames_it_would_misread(problem):
    """A text of seeds ran its characters ("10": seeds 1 and 0), floats and bools were truncated;
    one initial frame for two seeds was broadcast to both (1D) or a deep matrix error (the
    cavity), a complex one cast to real: each is refused before an episode runs."""
    from pdejepa.problem import get_problem

    prob = get_problem(problem)
    ctrl, target = ConstantController(prob.a_ref, prob), prob.make_plant().target(prob.default_target)
    for seeds, error in (("10", TypeError), ([1.9], ValueError), ([True], ValueError), ([-1], ValueError),
                         ([2**32], ValueError)):
        with pytest.raises(error, match="episode seed"):
            run_episodes(ctrl, target, seeds)
    frame = np.zeros((1, *prob.state_shape))
    for bad in (frame, np.zeros((2, 3)), np.stack([frame[0], frame[0]]).astype(complex)):
        with pytest.raises(ValueError, match=r"initial frames must be real numbers of shape \(2, "):
            run_episodes(ctrl, target, [0, 1], initial=bad)
    with pytest.raises(ValueError, match="initial frames contain NaN"):
        run_episodes(ctrl, target, [0, 1], initial=np.full((2, *prob.state_shape), np.nan))
    assert run_episodes(ctrl, target, np.arange(2), initial=np.zeros((2, *prob.state_shape))).seeds == [0, 1]


def test_privileged_controllers_see_the_true_state_and_invalid_actions_fail():
    seen = []

    class Spy(PrivilegedController):
        problem, stride = NS2D, 2

        def observe_state(self, state, t):
            seen.append((t, state.fields.numpy().copy()))

        def act(self, measurement, t, mask=None):
            return np.full(self.n_episodes, 9.0 if t == 4 else 2.0)

    with pytest.raises(ValueError, match=r"must be finite and in \[0, 4\]"):
        run_episodes(Spy(), short(LINEAR, 9), [0])
    f0, p0 = gym_initial_conditions([0])
    ref = rollout(f0, np.full((1, 4), 2.0), p0)
    np.testing.assert_allclose(seen[2][1], ref[:, 4], atol=1e-12)
    assert [t for t, _ in seen] == [0, 2, 4]


def test_native_reward_is_the_gym_formula_on_numpy_and_torch():
    f = np.random.default_rng(0).normal(size=(2, 6, 21, 21, 2))
    a = np.random.default_rng(1).uniform(0, 4, (2, 5))
    tf = LINEAR.fields[:6]
    plain = np.array([[-np.linalg.norm(f[b, k + 1] - tf[k + 1]) ** 2 / 21 / 21 / 2 - 0.1 / 2 * (a[b, k] - 2.0) ** 2
                       for k in range(5)] for b in range(2)])  # the Gym's own expression
    np.testing.assert_allclose(ns2d_reward.step_rewards(f, tf, a), plain, rtol=1e-12)
    got = ns2d_reward.frame_reward(torch.tensor(f[:, 1:]), torch.tensor(tf[1:]), torch.tensor(a)).numpy()
    np.testing.assert_allclose(got, plain, rtol=1e-12)
    np.testing.assert_array_equal(hold(torch.tensor([[1.0, 2.0, 3.0]]), 2, 5).numpy(), [[1, 1, 2, 2, 3]])


def test_true_model_rollout_and_cost_are_the_simulator_and_the_native_reward():
    f0, p0 = gym_initial_conditions([5])
    state = solver().initial_state(torch.tensor(f0), torch.tensor(p0))
    cand = torch.tensor([[[2.5, 1.0, 3.0], [0.0, 4.0, 2.0]]], dtype=torch.float64)  # (B=1, N=2, H=3)
    plant = NS2D.make_plant()
    frames = plant.candidate_rollout(state, cand, 0, 2, torch.float64)
    assert frames.shape == (1, 2, 6, 21, 21, 2)
    cost = plant.native_cost(short(LINEAR, 4), 0, 2, 3)(frames, cand)  # the episode ends after 4 native steps
    for n in range(2):
        native = np.repeat(cand[0, n].numpy(), 2)[None]
        ref_fields = rollout(f0, native, p0)
        np.testing.assert_allclose(frames[0, n].numpy(), ref_fields[0, 1:], atol=1e-12)
        ref = -ns2d_reward.step_rewards(ref_fields, LINEAR.fields[:7], native)[0, :4].sum()
        assert cost[0, n].item() == pytest.approx(ref, rel=1e-12)


def test_true_model_mppi_beats_the_constant_baselines_on_a_short_episode():
    target, seeds = short(LINEAR, 20), [0, 1]
    mppi = reward(run_episodes(TrueModelMPPI(NS2D, MPPIConfig(n_samples=64)), target, seeds), target)
    for a in (2.0, 2.5, 3.5):
        assert (mppi > reward(run_episodes(ConstantController(a, NS2D), target, seeds), target)).all()


def test_optimal_control_matches_a_grid_search_on_a_short_episode():
    """Two held actions over three native steps: brute force over [0, 4]^2, refined locally."""
    target, seeds = short(LINEAR, 3), [0, 7]
    f0, p0 = gym_initial_conditions(seeds)
    plant = NS2D.make_plant()
    held, opt = optimise_schedule(plant, plant.start(seeds), target, NS2D.optimal, iterations=150)

    def grid_best(i, centre, half, n):
        g = np.linspace(max(0, centre[0] - half), min(4, centre[0] + half), n)
        h = np.linspace(max(0, centre[1] - half), min(4, centre[1] + half), n)
        a0, a1 = (x.reshape(-1) for x in np.meshgrid(g, h, indexing="ij"))
        acts = np.stack([a0, a0, a1], axis=1)
        r = ns2d_reward.native_reward(rollout(np.repeat(f0[i:i + 1], len(a0), 0), acts, np.repeat(p0[i:i + 1], len(a0), 0)),
                                  target.fields, acts)
        k = int(np.argmax(r))
        return np.array([a0[k], a1[k]]), r[k]

    for i in range(len(seeds)):
        best, _ = grid_best(i, (2.0, 2.0), 2.0, 21)
        best, r = grid_best(i, best, 0.25, 21)
        assert opt[i] >= r - 1e-6
        np.testing.assert_allclose(held[i], best, atol=0.03)


def test_sensor_mask_is_fixed_per_seed_and_hides_the_fraction():
    hist = np.random.default_rng(0).normal(size=(3, 12, 21, 21, 2))
    s = Sensor(Corruption(missing=0.25), [4, 5, 6], (21, 21, 2))
    meas, mask = s.measure(hist)
    assert np.all(mask.reshape(3, -1).sum(1) == 441 - round(0.25 * 441))
    assert np.all(meas[mask == 0] == 0) and np.array_equal(meas[mask == 1], hist[:, -1][mask == 1])
    _, mask2 = s.measure(hist[:, :5])
    assert np.array_equal(mask, mask2)
    other = Sensor(Corruption(missing=0.25), [9, 5], (21, 21, 2))
    assert np.array_equal(other.mask[1], mask[1]) and not np.array_equal(other.mask[0], mask[0])


def test_sensor_noise_has_the_requested_std_and_clean_is_untouched():
    hist = np.random.default_rng(0).normal(size=(2, 12, 21, 21, 2)) * np.array([1.0, 3.0])
    meas, mask = Sensor(Corruption(noise=0.1), [0, 1], (21, 21, 2)).measure(hist)
    assert mask is None
    rms = np.sqrt(np.mean(hist[:, -10:] ** 2, axis=(1, 2, 3)))
    std = (meas - hist[:, -1]).std(axis=(1, 2))
    np.testing.assert_allclose(std, 0.1 * rms, rtol=0.1)
    clean, none = Sensor(Corruption(), [0, 1], (21, 21, 2)).measure(hist)
    assert none is None and np.array_equal(clean, hist[:, -1])
    with pytest.raises(ValueError):
        Corruption(missing=1.0)
