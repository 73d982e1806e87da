"""The reaction-diffusion PDE: the exact batched map against a plain transcription of PDE Control
Gym's loop, backstepping and the zero action against rewards measured in the Gym's own code, the
open-loop growth rate, the gymnasium env (gymnasium's and stable-baselines3's check_env), the plant
through the runner, the corpus and the targets."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import reaction_diffusion1d_gym_loop as gym_loop
import torch
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pdejepa
from pdejepa.data.config import preset
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.data.generate import generate
from pdejepa.eval.registry import build_controller
from pdejepa.eval.runner import run_episodes
from pdejepa.problem import get_problem
from pdejepa.problems import reaction_diffusion1d as rd_problem
from pdejepa.problems.reaction_diffusion1d import backstepping as bs
from pdejepa.problems.reaction_diffusion1d import solver as rd
from pdejepa.problems.reaction_diffusion1d.gym_env import ReactionDiffusion1DEnv

CFG = rd.DEFAULT_CONFIG
ROWS = np.arange(CFG.n_steps + 1) * CFG.n_substeps  # the history rows at the control steps
PROBLEM = get_problem("reaction_diffusion1d")

# Episode rewards measured in the Gym's own code (lukebhan/PDEControlGym cd267eb, its
# ReactionDiffusionPDE1D and TunedReward1D with the example's parameters, under NumPy 2.4: float32
# states and reward sums) after np.random.seed(s), s = 0, 1, 2: the notebook's backstepping
# kernel, and U = 0.
GYM_BACKSTEPPING = (298.95053, 299.16003, 299.12994)
GYM_ZERO = (-67.0826, -53.68605, -55.614525)
# The notebook's printed table, u0 = 1 and u0 = 10 (backstepping).
NOTEBOOK_TABLE = (299.82330386477986, 298.23300542427603)


def test_config_matches_the_gym_example():
    assert (CFG.nx, CFG.nt, CFG.n_substeps, CFG.n_steps, CFG.reward_window, CFG.reward_nt) == \
        (201, 100001, 100, 1000, 100, 100000)
    assert CFG.dt / CFG.dx**2 == pytest.approx(0.4) and CFG.dx == rd_problem.DX
    assert PROBLEM.state_shape == (CFG.nx, 1) and PROBLEM.n_steps == CFG.n_steps
    assert PROBLEM.dt == pytest.approx(CFG.control_sample_rate)
    assert bs.backstepping_kernel().shape == (200, 200)
    assert bs.backstepping_kernel(rd.ReactionDiffusionConfig(kernel_grid="script")).shape == (201, 201)
    assert bs.backstepping_gain()[-1] == 0 and len(bs.backstepping_gain()) == CFG.nx
    beta = rd.gym_beta()
    assert beta.dtype == np.float32 and beta[0] == 50 and beta[-1] == 50  # cos(8 acos 0) = 1, cos(0) = 1
    with pytest.raises(ValueError, match="kernel_grid"):
        rd.ReactionDiffusionConfig(kernel_grid="paper")
    with pytest.raises(ValueError, match="dt/dx"):
        rd.ReactionDiffusionConfig(dt=2e-5)
    with pytest.raises(ValueError, match="whole control steps"):
        rd.ReactionDiffusionConfig(control_sample_rate=3e-3)


def test_substep_map_is_the_gyms_update():
    m, e = rd.substep_map()
    u = rd.gym_initial_state(4) * np.cos(np.linspace(0, 5, CFG.nx)).astype(np.float32)
    np.testing.assert_allclose(m @ u + 3.0 * e, rd.gym_substep(u.astype(np.float64), 3.0, rd.gym_beta().astype(np.float64)),
                               rtol=0, atol=1e-13)
    assert not m[0].any() and not m[-1].any() and e[-1] == 1 and not e[:-1].any()


def test_affine_map_matches_gym_loop_over_whole_episodes():
    """Random normalised actions over whole episodes (1,000 steps, 100,000 substeps). Against the
    same loop in float64 the map is exact (2e-12 measured); against the Gym's float32 loop the gap
    (2.8e-6 of the episode's peak measured) is the Gym's own rounding: its float32 and float64
    loops differ by as much."""
    rs = np.random.RandomState(0)
    for seed in range(2):
        u0 = rd.gym_initial_state(seed)
        a = rs.uniform(-1, 1, CFG.n_steps).astype(np.float32)
        ep = rd.rollout(u0[None], a[None], normalize=True)
        ref32 = gym_loop.gym_reference_episode(u0, a, normalize=True)
        ref64 = gym_loop.gym_reference_episode(u0, a, normalize=True, dtype=np.float64)
        r32, r64 = ref32.u[ROWS], ref64.u[ROWS]
        assert ref32.terminated and not ref32.truncated and ref32.time_index == CFG.nt - 1
        assert np.abs(ep.states[0] - r64).max() <= 1e-10 * np.abs(r64).max()
        gap32 = np.abs(ep.states[0] - r32).max() / np.abs(r32).max()
        loop_gap = np.abs(r64 - r32).max() / np.abs(r32).max()
        assert gap32 <= 5e-6 and gap32 <= 1.01 * loop_gap + 1e-9
        np.testing.assert_array_equal(ep.actions[0], ref32.actions)
        np.testing.assert_allclose(ep.rewards[0], ref64.rewards, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ep.rewards[0], ref32.rewards, rtol=0, atol=1e-3)


def test_modal_rollout_is_the_affine_maps():
    """The slow modes hold the state to float64 rounding: what they drop of A is 4e-15 of its
    largest entry, and held feedback episodes on them are the dense map's to 1e-12."""
    mm = rd.modal_map()
    a, _ = rd.affine_map()
    basis = mm.nodes[:-1].T
    assert mm.nodes.shape == (62, CFG.nx) and not mm.nodes[:, 0].any()
    gram = np.diag(np.append(np.ones(61), mm.nodes[-1] @ mm.nodes[-1]))
    np.testing.assert_allclose(mm.nodes @ mm.nodes.T, gram, rtol=0, atol=1e-14)
    assert np.abs(a[1:-1] - basis[1:-1] @ (basis.T @ a)).max() <= 1e-14 * np.abs(a).max()
    rs = np.random.RandomState(2)
    u0 = rd.gym_initial_states(range(3))
    gains, offsets = rs.uniform(0, 1.5, (3, CFG.n_steps)), rs.uniform(-5, 5, (3, CFG.n_steps))
    states, actions = bs.feedback_rollout(u0, gains, offsets, hold=20)
    sim, gain, u, dense = rd.solver(), bs.backstepping_gain(), u0.astype(np.float64), [u0]
    for k in range(CFG.n_steps):
        if k % 20 == 0:
            _, U = sim.prepare(u, np.clip(gains[:, k] * (u @ gain) + offsets[:, k], -20, 20))
        u = sim.step(u, U)
        dense.append(u)
    dense = np.stack(dense, 1)
    assert np.abs(states - dense).max() <= 1e-12 * np.abs(dense).max()
    held, returns = bs.feedback_returns(u0, gains, offsets, hold=20)
    np.testing.assert_allclose(held, actions, rtol=0, atol=4e-6)  # a float32 ulp at |U| = 20, if any
    np.testing.assert_allclose(returns, rd.step_rewards(dense, held)[0].sum(1), rtol=0, atol=1e-9)


def test_backstepping_through_the_gym_loop_and_the_map():
    """The examples' solveControl inside the plain loop, and the batched gain in the map, seed 0."""
    kernel = bs.backstepping_kernel()
    u0 = rd.gym_initial_state(0)
    ref = gym_loop.gym_reference_episode(u0, lambda obs: gym_loop.backstepping_control_reference(kernel, obs))
    ep = rd.rollout(u0[None], bs.backstepping_policy())
    assert ref.rewards.sum() == pytest.approx(GYM_BACKSTEPPING[0], abs=2e-4)
    assert np.abs(ep.states[0] - ref.u[ROWS]).max() <= 1e-6 * np.abs(ref.u[0]).max()
    np.testing.assert_allclose(ep.actions[0], ref.actions, rtol=0, atol=1e-5)
    assert abs(ep.returns[0] - ref.rewards.sum()) <= 2e-4


def test_backstepping_gain_equals_the_examples_control():
    u = rd.gym_initial_state(3) * np.linspace(-1, 2, CFG.nx, dtype=np.float32)
    for cfg in (CFG, rd.ReactionDiffusionConfig(kernel_grid="script")):
        ref = gym_loop.backstepping_control_reference(bs.backstepping_kernel(cfg), u)
        assert bs.backstepping_policy(cfg)(u[None])[0] == pytest.approx(ref, rel=1e-12)


def test_rewards_against_the_gyms_own_code():
    """Seeds 0..2 against the Gym's own episodes: backstepping within 2e-4, U = 0 within 1e-2.
    The zero action's gap is the Gym's float32 drift: open loop its float32 states grow 5e-5
    slower than its own arithmetic in float64 (which the map reproduces), and its return is
    ||u_0|| - ||u_1000|| (||u_1000|| = 121-151)."""
    u0 = rd.gym_initial_states(range(3))
    ep = rd.rollout(u0, bs.backstepping_policy())
    np.testing.assert_allclose(ep.returns, GYM_BACKSTEPPING, rtol=0, atol=2e-4)
    assert not ep.truncated.any() and (np.linalg.norm(ep.states[:, -1], axis=-1) < 1e-2).all()
    zero = rd.rollout(u0, np.zeros((3, CFG.n_steps)))
    np.testing.assert_allclose(zero.returns, GYM_ZERO, rtol=0, atol=1e-2)
    assert (np.linalg.norm(zero.states[:, -1], axis=-1) > 20).all()  # no terminal bonus
    table = rd.rollout(np.stack([np.ones(CFG.nx), 10 * np.ones(CFG.nx)]), bs.backstepping_policy())
    np.testing.assert_allclose(table.returns, NOTEBOOK_TABLE, rtol=0, atol=2e-4)


def test_the_hold_measurement():
    """The problem's hold (docs/reaction_diffusion1d.md): over seeds 0..19, backstepping decided every
    h ms earns at least its every-millisecond reward up to h = 50, less from h = 60 on."""
    u0 = rd.gym_initial_states(range(20))
    ones, zeros = np.ones((20, CFG.n_steps)), np.zeros((20, CFG.n_steps))
    mean = {h: bs.feedback_returns(u0, ones, zeros, hold=h)[1].mean() for h in (1, 20, 50, 60, 100)}
    assert mean[1] == pytest.approx(299.067, abs=1e-3) and mean[20] == pytest.approx(299.905, abs=1e-3)
    assert mean[20] > mean[1] and mean[50] > mean[1] and mean[60] < mean[1] and mean[100] < 270
    states, _ = bs.feedback_rollout(u0, ones, zeros)  # the closed loop every 1 ms
    change = {h: np.median(np.linalg.norm(states[:, h::h] - states[:, :-h:h], axis=-1)
                           / np.linalg.norm(states[:, :-h:h], axis=-1)) for h in (1, PROBLEM.hold)}
    assert change[1] == pytest.approx(0.0091, abs=1e-4) and change[PROBLEM.hold] == pytest.approx(0.167, abs=1e-3)


def test_observables():
    u = rd.gym_initial_states(range(2))[..., None] * np.linspace(0, 1, CFG.nx)[:, None]
    np.testing.assert_allclose(PROBLEM.observable("rd-l2")(u), np.linalg.norm(u[..., 0], axis=-1), rtol=1e-12)
    np.testing.assert_allclose(PROBLEM.observable("rd-log-l2")(torch.tensor(u)).numpy(),
                               np.log1p(np.linalg.norm(u[..., 0], axis=-1)), rtol=1e-12)
    np.testing.assert_allclose(PROBLEM.observable("rd-flux0")(u), u[:, 1, 0] / CFG.dx, rtol=1e-12)  # u(0) = 0
    np.testing.assert_allclose(PROBLEM.observable("rd-mean")(u), u[..., 0].mean(-1), rtol=1e-12)


def test_open_loop_growth_rate():
    lam = rd.open_loop_rates()
    assert abs(lam[0].imag) < 1e-9 and lam[0].real == pytest.approx(0.85017, abs=1e-4)
    assert lam[1].real == pytest.approx(-44.757, abs=1e-2)  # the only unstable mode; the next decays in 22 ms
    ep = rd.rollout(np.ones((1, CFG.nx)), np.zeros((1, CFG.n_steps)))
    norms = np.linalg.norm(ep.states[0], axis=-1)
    late = np.log(norms[-1] / norms[500]) / 0.5  # the norm's rate over the second half second
    assert late == pytest.approx(lam[0].real, abs=2e-3)


def test_torch_batch_equals_numpy():
    u0 = rd.gym_initial_states(range(3))
    a = np.random.RandomState(1).uniform(-20, 20, (3, CFG.n_steps))
    ep = rd.rollout(u0, a)
    ep_t = rd.rollout(torch.tensor(u0, dtype=torch.float64), torch.tensor(a))
    assert np.abs(ep_t.states.numpy() - ep.states).max() <= 1e-9 * np.abs(ep.states).max()
    np.testing.assert_allclose(ep_t.returns.numpy(), ep.returns, rtol=1e-12)
    np.testing.assert_array_equal(ep_t.truncated.numpy(), ep.truncated)


def test_truncation_masks_the_rest_of_the_episode():
    """A state past 1e10 truncates: that step's reward is -1e3 (100000 - t), the rest zero."""
    u0 = np.full((1, CFG.nx), 1e10)
    u0[0, 0] = 0
    ep = rd.rollout(u0, np.zeros((1, CFG.n_steps)))
    assert ep.truncated[0] and ep.n_steps[0] == 1
    assert ep.rewards[0, 0] == -1e3 * (CFG.reward_nt - CFG.n_substeps) and not ep.rewards[0, 1:].any()


def test_seeded_initial_draw_is_the_gyms():
    state = np.random.get_state()
    try:
        for s in (0, 7):
            np.random.seed(s)
            gym_u = np.zeros((1, CFG.nx), dtype=np.float32)
            gym_u[0] = np.ones(CFG.nx) * np.random.uniform(1, 10)  # getInitialCondition(nx), stored
            np.testing.assert_array_equal(rd.gym_initial_state(s), gym_u[0])
    finally:
        np.random.set_state(state)


# --------------------------------------------------------------------------------------------
# The gymnasium env

ENV_ID = PROBLEM.rl.env_id


@pytest.mark.parametrize("normalize", [True, False])
def test_check_env(normalize):
    env = gym.make(ENV_ID, normalize=normalize)
    check_env(env.unwrapped)
    bound = 1.0 if normalize else CFG.max_control_value
    assert env.action_space.low[0] == -bound and env.action_space.high[0] == bound
    assert env.observation_space.shape == (CFG.nx,) and env.observation_space.dtype == np.float32


@pytest.mark.parametrize("normalize", [True, False])
def test_stable_baselines3_check_env(normalize):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(ENV_ID, normalize=normalize).unwrapped, warn=True)  # raises on a failure
    said = [str(w.message) for w in caught if "stable_baselines3" in str(w.filename)]
    # its only advice: the raw box [-20, 20] is not [-1, 1] (the RL examples use the normalised one)
    assert all("symmetric and normalized Box action space" in m for m in said) and (len(said) > 0) != normalize


def test_env_episode_matches_the_gym_loop():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, CFG.n_steps).astype(np.float32)
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=5)
    states, rewards, applied = [obs], [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
        states.append(obs)
        rewards.append(r)
        applied.append(info["applied_action"])
    assert term and not trunc and info["time_index"] == CFG.nt - 1
    ref = gym_loop.gym_reference_episode(rd.gym_initial_state(5), actions, normalize=True)
    np.testing.assert_array_equal(applied, ref.actions)
    ref_states = ref.u[ROWS]
    assert np.abs(np.array(states) - ref_states).max() <= 5e-6 * np.abs(ref_states).max()
    assert abs(sum(rewards) - ref.rewards.sum()) <= 1e-3
    ep = rd.rollout(rd.gym_initial_state(5)[None], actions[None], normalize=True)
    np.testing.assert_allclose(rewards, ep.rewards[0], rtol=1e-9, atol=1e-9)


def test_env_inputs_are_checked_as_the_transports():
    env = ReactionDiffusion1DEnv()
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1, dtype=np.float32))
    before = np.random.get_state()
    obs, _ = env.reset(seed=1)
    after = np.random.get_state()
    assert np.array_equal(before[1], after[1])  # the global generator is left alone
    np.testing.assert_array_equal(obs, rd.gym_initial_state(1))
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([bad], dtype=np.float32))
    with pytest.raises(ValueError, match="one boundary value"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    *_, info = env.step(np.array([3.0], dtype=np.float32))
    assert info["action_clipped"] and info["applied_action"] == CFG.max_control_value


# --------------------------------------------------------------------------------------------
# Around it: the plant through the runner, the corpus, the targets


def test_backstepping_through_the_runner_is_the_batched_rollout():
    plant = PROBLEM.make_plant()
    seeds = list(range(4))
    ep = run_episodes(build_controller("backstepping", problem=PROBLEM), plant.target("zero"), seeds)
    ref = rd.rollout(rd.gym_initial_states(seeds), bs.backstepping_policy())
    np.testing.assert_array_equal(ep.fields[..., 0], ref.states)
    np.testing.assert_allclose(ep.returns, ref.returns, rtol=0, atol=1e-9)


def test_held_backstepping_start_schedule_replays_to_its_return():
    plant = PROBLEM.make_plant()
    state = plant.start([0, 1])
    schedule, returns = plant.start_schedule(state, plant.target("zero"))
    assert schedule.shape == (2, PROBLEM.n_steps // PROBLEM.hold)
    again = plant.schedule_returns(state, None)(torch.tensor(schedule))
    np.testing.assert_allclose(again.numpy(), returns, rtol=0, atol=1e-9)
    assert (returns > 299).all()  # held 20 ms, backstepping keeps its reward (docs/reaction_diffusion1d.md)


def test_tracking_targets_are_seeded_and_bounded():
    plant = PROBLEM.make_plant()
    a, b = plant.target("track:100"), plant.target("track:100")
    assert a.fields.shape == (CFG.n_steps + 1, CFG.nx, 1) and a.actions.shape == (CFG.n_steps,)
    np.testing.assert_array_equal(a.fields, b.fields)
    assert not np.array_equal(a.actions, plant.target("track:101").actions)
    assert np.abs(a.actions).max() <= 20 and np.abs(a.fields).max() < 20
    with pytest.raises(ValueError, match="track:K"):
        plant.target("ones")


def test_tiny_corpus(tmp_path):
    """The tiny preset: actions held 20 steps, branches sharing their parent's prefix bit for bit,
    frames the exact map's under the stored actions."""
    path = generate(preset("tiny", "reaction_diffusion1d"), tmp_path / "tiny.h5", progress=False, threads=1)
    ds = TrajectoryDataset(path)
    fields, actions = ds.fields(np.arange(ds.n)), ds.actions
    assert fields.shape == (14, CFG.n_steps + 1, CFG.nx, 1) and fields.dtype == np.float32
    held = actions.reshape(14, -1, PROBLEM.hold)
    assert (held == held[..., :1]).all() and np.abs(actions).max() <= 20
    for k in range(0, CFG.n_steps, 250):  # spot checks of the exact map
        np.testing.assert_allclose(rd.solver().step(fields[:, k, :, 0], actions[:, k]), fields[:, k + 1, :, 0],
                                   rtol=1e-6, atol=1e-6)
    branch = np.flatnonzero(ds.parent >= 0)
    assert len(branch)
    for i in branch:
        p, s = ds.parent[i], ds.branch_step[i]
        assert s % PROBLEM.hold == 0 and np.array_equal(fields[i, : s + 1], fields[p, : s + 1])


def test_generic_code_names_no_reaction_diffusion():
    """tests/test_layout.py's scan, for this problem's names (its word list predates it)."""
    import re
    from pathlib import Path

    src = Path(pdejepa.__file__).parent
    words = re.compile(r"reaction.?diffusion|REACTION_DIFFUSION|ReactionDiffusion|parabolic", re.IGNORECASE)
    bad = [str(f) for pkg in ("model", "train", "plan", "eval", "data", "reproduce") for f in (src / pkg).rglob("*.py")
           if words.search(f.read_text())]
    assert not bad, bad


def test_the_throughput_benchmark_runs():
    """benchmarks/sim_throughput.py's reaction-diffusion rows, quick and on one thread, as
    tests/test_benchmarks.py runs the others (nothing is timed here)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "sim_throughput.py"
    out = subprocess.run([sys.executable, str(script), "--problem", "reaction_diffusion1d", "--quick"],
                         capture_output=True, text=True, timeout=600, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout.splitlines()
    assert "episodes/s" in out[0] and sum(ln.rstrip().endswith("x") for ln in out) == 5


def test_the_steady_state_is_the_schemes_fixed_point_and_the_equilibrium_action_its_mean():
    """u* = (I - M)^{-1} e is left unchanged by a control step under U = 1 (the substeps applied
    by hand), zero at x = 0 and 1 at x = 1; equilibrium_action(m) holds the mean m."""
    m, e = rd.substep_map()
    u = rd.steady_state()
    after = u.copy()
    for _ in range(rd.DEFAULT_CONFIG.n_substeps):
        after = m @ after + e
    np.testing.assert_allclose(after, u, rtol=0, atol=1e-9 * np.abs(u).max())
    assert u[0] == 0 and u[-1] == pytest.approx(1.0)
    U = rd.equilibrium_action(1.0)
    held = U * u
    for _ in range(rd.DEFAULT_CONFIG.n_substeps):  # the profile U u* held by U through a control step
        held = m @ held + e * U
    assert held.mean() == pytest.approx(1.0, rel=1e-9) and U == pytest.approx(-0.1922, abs=1e-4)
