import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pdejepa.problems.ns2d import NS2D

ENV_ID = NS2D.rl.env_id
from pdejepa.problems.ns2d.gym_env import NavierStokes2DEnv
from pdejepa.problems.ns2d.initial_conditions import gym_initial_condition
from pdejepa.problems.ns2d.solver import rollout
from pdejepa.problems.ns2d.targets import named_target
from pdejepa.problems.ns2d import reward as ns2d_reward


def test_env_checker_and_registration():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.unwrapped.action_space.low[0] == 0 and env.unwrapped.action_space.high[0] == 4
    from pdejepa.eval.rl import make_env

    zero = make_env("ns2d", "zero")  # the RL baselines' env from the quiescent cavity, wrappers and all
    check_env(zero, skip_render_check=True)  # (its start wrapper was a local class the checker could not rebuild)
    obs, _ = zero.reset(seed=3)
    assert not obs.any()


def test_episode_reward_equals_batched_rollout_metric():
    env = NavierStokes2DEnv(target="B")
    obs, _ = env.reset(seed=4)
    f0, p0 = gym_initial_condition(4)
    np.testing.assert_array_equal(obs, f0)
    rs = np.random.RandomState(0)
    acts = rs.uniform(0, 4, 199)
    total, steps, done = 0.0, 0, False
    frames = [obs]
    while not done:
        obs, r, done, trunc, info = env.step(np.array([acts[steps]], dtype=np.float32))
        total += r
        frames.append(obs)
        steps += 1
        assert not trunc and not info["action_clipped"]
    assert steps == 199
    applied = acts.astype(np.float32).astype(np.float64)
    ref = rollout(f0[None], applied[None], np.full((1, 21, 21), p0))
    np.testing.assert_allclose(np.stack(frames), ref[0], atol=1e-12)
    expected = ns2d_reward.native_reward(ref, named_target("B").fields, applied[None])[0]
    assert total == pytest.approx(expected, abs=1e-9)


def test_clipping_nan_and_lifecycle():
    env = NavierStokes2DEnv()
    with pytest.raises(RuntimeError):
        env.step(np.array([2.0]))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([7.0]))
    assert info["action_clipped"] and info["applied_action"] == 4.0
    _, _, _, _, info = env.step(np.array([-1.0]))
    assert info["action_clipped"] and info["applied_action"] == 0.0
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([bad]))
    with pytest.raises(ValueError, match="one lid speed"):
        env.step(np.array([1.0, 2.0]))
    env.reset(seed=0)
    for _ in range(199):
        env.step(np.array([2.0]))
    with pytest.raises(RuntimeError, match="ended"):
        env.step(np.array([2.0]))


def test_reset_options():
    env = NavierStokes2DEnv()
    t = named_target("linear")
    obs, _ = env.reset(options={"initial_fields": t.fields[0], "target": t.actions})
    total = sum(env.step(np.array([a]))[1] for a in t.actions)
    assert total == pytest.approx(-13.2335, abs=1e-4)  # tracking error 0, action penalty only
    with pytest.raises(ValueError, match="initial_fields"):
        env.reset(options={"initial_fields": np.zeros((3, 3, 2))})
    bad = np.zeros((21, 21, 2))
    bad[3, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.reset(options={"initial_fields": bad})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"initail_fields": bad})
    with pytest.raises(ValueError, match="target"):
        env.reset(options={"target": "D"})


def test_a_blown_up_state_is_an_error_naming_the_step():
    """Initial fields of 60 make the explicit scheme blow up: an error at the step it happens,
    never a NaN observation or a reward of -inf; the episode cannot be continued."""
    env = NavierStokes2DEnv()
    env.reset(options={"initial_fields": np.full((21, 21, 2), 60.0)})
    steps = 0
    with pytest.raises(ValueError, match=r"blew up after native step (\d+)") as err:
        while True:
            obs, r, *_ = env.step(np.array([2.0]))
            assert np.isfinite(obs).all() and np.isfinite(r)
            steps += 1
    assert f"step {steps + 1} " in str(err.value)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.array([2.0]))
    # the batched rollout names the same step
    with pytest.raises(ValueError, match=f"after native step {steps + 1} "):
        rollout(np.full((1, 21, 21, 2), 60.0), np.full((1, 199), 2.0))


def test_a_failed_reset_changes_nothing():
    env = NavierStokes2DEnv()
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.array([2.5]))
    before = (env._state, env._k, env.target, env.np_random.bit_generator.state)
    for bad in ({"target": "nonexistent"}, {"initial_fields": np.zeros((3, 3))},
                {"initial_pressure": np.full((21, 21), np.nan)}, {"initial_pressure": np.zeros(5)},
                {"target": "A", "initial_fields": np.full((21, 21, 2), np.inf)}):
        with pytest.raises(ValueError):
            env.reset(seed=9, options=bad)
        assert (env._state, env._k, env.target) == before[:3] and env.np_random.bit_generator.state == before[3]
    obs, r, *_ = env.step(np.array([2.5]))  # the old episode goes on against its own target
    assert env._k == 6 and env.target.name == "linear"
    ref = rollout(gym_initial_condition(3)[0][None], np.full((1, 6), 2.5), np.full((1, 21, 21), gym_initial_condition(3)[1]))
    np.testing.assert_allclose(obs, ref[0, -1], atol=1e-12)


def test_a_given_target_is_checked_as_a_schedule_is():
    """A :class:`Target` object is refused, by reset and the constructor alike, unless it is a
    cavity target of 199 steps, finite and in the lid's range (else a NaN reward, a broadcast
    error or an IndexError mid-episode); a good one scores as the named target it copies."""
    from pdejepa.eval.cli import resolve_target
    from pdejepa.target import Target

    good = named_target("A")
    bad = {"NaN": Target("nan", good.actions, np.full((200, 21, 21, 2), np.nan)),
           "action range": Target("fast", np.full(199, 9.0), good.fields),
           "not a cavity target": resolve_target("zero", "transport1d"),
           "needs actions \\(199,\\)": Target("short", good.actions[:10], good.fields[:11]),
           "real numbers": Target("complex", good.actions + 0j, good.fields)}
    env = NavierStokes2DEnv()
    env.reset(seed=1)
    before = (env._state, env._k, env.target)
    for msg, target in bad.items():
        with pytest.raises(ValueError, match=msg):
            env.reset(seed=0, options={"target": target})
        assert (env._state, env._k, env.target) == before
        with pytest.raises(ValueError, match=msg):
            NavierStokes2DEnv(target=target)
    copy = Target("mine", np.array(good.actions), np.array(good.fields))
    rewards = []
    for target in ("A", copy):
        env.reset(seed=2, options={"target": target})
        rewards.append([env.step(np.array([a]))[1] for a in good.actions])
    assert rewards[0] == rewards[1]


def test_numpy_seeds_and_odd_option_keys():
    """A NumPy integer seed is the same seed as the int (gymnasium itself takes ints only); an
    option key that is not a string is refused by name, not by a failed sort."""
    env = NavierStokes2DEnv()
    for seed in (np.uint32(5), np.int64(5)):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, gym_initial_condition(5)[0])
    with pytest.raises(ValueError, match="named by strings, got the key 1"):
        env.reset(options={1: 1, "a": 2})
