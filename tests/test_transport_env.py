"""The gymnasium env ``pdejepa/Transport1D-v0`` against the exact simulator's references.

gymnasium's and stable-baselines3's ``check_env`` are run (both envs).
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pdejepa  # noqa: F401  (registers the env)
from pdejepa.problems.transport1d import solver as t1d
from pdejepa.problems.transport1d.gym_env import Transport1DEnv
import transport1d_gym_loop

CFG = t1d.DEFAULT_CONFIG


def run_episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    states, rewards, applied = [obs], [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
        states.append(obs)
        rewards.append(r)
        applied.append(info["applied_action"])
        if term or trunc:
            break
    return np.array(states), np.array(rewards), np.array(applied), term, trunc


@pytest.mark.parametrize("normalize", [True, False])
def test_check_env(normalize):
    env = gym.make("pdejepa/Transport1D-v0", normalize=normalize)
    check_env(env.unwrapped)
    bound = 1.0 if normalize else CFG.max_control_value
    assert env.action_space.low[0] == -bound and env.action_space.high[0] == bound
    assert env.observation_space.shape == (CFG.nx,) and env.observation_space.dtype == np.float32
    assert env.observation_space.high[0] == np.float32(CFG.max_state_value)


# stable-baselines3's advice, not failures: the raw transport env's box is [-20, 20] (its RL
# examples use the normalised one), the cavity's [0, 4] (the Gym's lid speed), and a (21, 21, 2)
# float field is shaped like an image.
NORMALISE = "We recommend you to use a symmetric and normalized Box action space"
SB3_ADVICE = {"pdejepa/Transport1D-v0": {(): set(), (("normalize", False),): {NORMALISE}},
              "pdejepa/NavierStokes2D-v0": {(): {"is an image but its `dtype` is (float64)", "is an image but the upper",
                                                 "minimal resolution for an image", NORMALISE}}}


@pytest.mark.parametrize("env_id, kwargs", [("pdejepa/Transport1D-v0", {}), ("pdejepa/Transport1D-v0", {"normalize": False}),
                                            ("pdejepa/NavierStokes2D-v0", {})])
def test_stable_baselines3_check_env(env_id, kwargs):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(env_id, **kwargs).unwrapped, warn=True)  # raises on a failure
    said = [str(w.message) for w in caught if "stable_baselines3" in str(w.filename)]
    expected = SB3_ADVICE[env_id][tuple(sorted(kwargs.items()))]
    assert all(any(e in m for e in expected) for m in said), said
    assert all(any(e in m for m in said) for e in expected), said


@pytest.mark.parametrize("normalize", [True, False])
def test_random_episode_matches_reference(normalize):
    rng = np.random.default_rng(3)
    bound = 1.0 if normalize else CFG.max_control_value
    actions = rng.uniform(-bound, bound, CFG.n_steps).astype(np.float32)
    env = gym.make("pdejepa/Transport1D-v0", normalize=normalize)
    states, rewards, applied, term, trunc = run_episode(env, 5, actions)
    ref = transport1d_gym_loop.gym_reference_episode(t1d.gym_initial_state(5), actions, normalize=normalize)
    assert term and not trunc and ref.terminated and not ref.truncated
    assert len(rewards) == len(ref.rewards) == CFG.n_steps
    np.testing.assert_array_equal(applied, ref.actions)
    t_idx = np.minimum(np.arange(CFG.n_steps + 1) * CFG.n_substeps, CFG.nt - 1)
    ref_states = ref.u[t_idx]
    scale = np.abs(ref_states).max()
    # the module's documented agreement with the Gym's float32 loop: 2.6e-6 relative (states)
    # and 2e-3 (rewards)
    assert np.abs(states - ref_states).max() <= 5e-6 * scale
    assert abs(rewards.sum() - ref.rewards.sum()) <= 2e-3
    # and with the batched rollout, exactly up to float64 rounding
    ep = t1d.rollout(t1d.gym_initial_state(5)[None], actions[None], normalize=normalize)
    np.testing.assert_allclose(rewards, ep.rewards[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(states, ep.states[0].astype(np.float32), rtol=1e-6, atol=0)


def test_seeded_reset_and_global_rng():
    env = Transport1DEnv()
    before = np.random.get_state()
    for s in (0, 1, 12345):
        obs, _ = env.reset(seed=s)
        np.testing.assert_array_equal(obs, t1d.gym_initial_state(s))
        assert obs.dtype == np.float32 and obs.shape == (CFG.nx,)
    after = np.random.get_state()
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2:] == after[2:]
    # reset() without a seed continues from the env's own generator, reproducibly
    env.reset(seed=7)
    a = [env.reset()[0][0] for _ in range(3)]
    env.reset(seed=7)
    b = [env.reset()[0][0] for _ in range(3)]
    assert a == b and len(set(a)) == 3


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = Transport1DEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad], dtype=np.float32))
    with pytest.raises(ValueError, match="one boundary value"):
        env.step(np.zeros(2, dtype=np.float32))


def test_out_of_range_action_is_clipped_and_flagged():
    # as the cavity's env does: clipped to the box and flagged, not an error
    env, ref = Transport1DEnv(), Transport1DEnv()
    env.reset(seed=0)
    ref.reset(seed=0)
    obs, r, *_, info = env.step(np.array([3.0], dtype=np.float32))
    obs_ref, r_ref, *_, info_ref = ref.step(np.array([1.0], dtype=np.float32))
    assert info["action_clipped"] and not info_ref["action_clipped"]
    assert info["applied_action"] == CFG.max_control_value
    np.testing.assert_array_equal(obs, obs_ref)
    assert r == r_ref


def test_step_before_reset_and_after_end():
    env = Transport1DEnv()
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1, dtype=np.float32))
    env.reset(seed=0)
    for _ in range(CFG.n_steps):
        *_, term, trunc, _ = env.step(np.zeros(1, dtype=np.float32))
    assert term
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1, dtype=np.float32))


def test_backstepping_through_env_matches_batched_rollout():
    env = gym.make("pdejepa/Transport1D-v0", normalize=False)
    gain = t1d.backstepping_gain(CFG)
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(np.array([obs.astype(np.float64) @ gain], dtype=np.float32))
        total += r
        done = term or trunc
    ep = t1d.rollout(t1d.gym_initial_states([0]), t1d.backstepping_policy(CFG))
    # the env's policy sees the float32 observation, the rollout's the float64 state
    assert abs(total - float(ep.returns[0])) <= 1e-3
    assert total > 200


@pytest.mark.parametrize("env_id", ["pdejepa/Transport1D-v0", "pdejepa/ReactionDiffusion1D-v0"])
def test_numpy_seeds_and_odd_option_keys(env_id):
    """A NumPy integer seed is the same seed as the int (gymnasium itself takes ints only); any
    option, whatever its key, is refused by name (these envs take none)."""
    env, ref = gym.make(env_id).unwrapped, gym.make(env_id).unwrapped
    expected, _ = ref.reset(seed=5)
    for seed in (np.uint32(5), np.int64(5)):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, expected)
        assert type(info["seed"]) is int and info["seed"] == 5
    with pytest.raises(ValueError, match=r"unknown reset options \[1, 'a'\]"):
        env.reset(options={1: 1, "a": 2})
