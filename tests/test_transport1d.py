"""The transport PDE's exact batched map against a plain transcription of PDE Control Gym's
loop, its open-loop instability, backstepping against the Gym notebook's printed numbers, and
the seeded initial draw."""

import numpy as np
import pytest
import torch

from pdejepa.problems.transport1d import solver as t
import transport1d_gym_loop
from pdejepa.checkpoint import COMMITTED

HEAD, V2024, V2025 = t.DEFAULT_CONFIG, t.CONFIG_2024_01, t.CONFIG_2025_01


def _rows(cfg):
    return np.minimum(np.arange(cfg.n_steps + 1) * cfg.n_substeps, cfg.nt - 1)


def test_config_matches_the_gym_example():
    assert (HEAD.nx, HEAD.nt, HEAD.n_substeps, HEAD.n_steps, HEAD.reward_window) == (100, 50001, 1000, 50, 100)
    assert (V2025.nx, V2025.nt, V2025.kernel_grid) == (101, 50001, "notebook")
    assert (V2024.nx, V2024.nt, V2024.kernel_grid, V2024.step_substeps(49)) == (100, 50000, "script", 999)
    assert len(t.backstepping_kernel(HEAD)) == 101 and len(t.backstepping_gain(HEAD)) == 100


@pytest.mark.parametrize("cfg", [HEAD, V2024], ids=lambda c: c.gym_version)
def test_affine_map_matches_gym_loop_over_whole_episodes(cfg):
    """Random normalised actions over whole episodes. Against the same loop in float64 the map
    is exact to ~1e-12; against the Gym's float32 storage the gap (~2.6e-6 measured) is the
    Gym's own rounding over 50,000 substeps, the same size as float32-vs-float64 loop."""
    rs = np.random.RandomState(0)
    for seed in range(2):
        u0 = t.gym_initial_state(seed, cfg)
        a = rs.uniform(-1, 1, cfg.n_steps).astype(np.float32)
        ep = t.rollout(u0[None], a[None], cfg, normalize=True)
        ref32 = transport1d_gym_loop.gym_reference_episode(u0, a, cfg, normalize=True)
        ref64 = transport1d_gym_loop.gym_reference_episode(u0, a, cfg, normalize=True, dtype=np.float64)
        r32, r64 = ref32.u[_rows(cfg)], ref64.u[_rows(cfg)]
        assert ref32.terminated and not ref32.truncated and ref32.time_index == cfg.nt - 1
        assert np.abs(ep.states[0] - r64).max() <= 1e-10 * np.abs(r64).max()
        gap32 = np.abs(ep.states[0] - r32).max() / np.abs(r32).max()
        loop_gap = np.abs(r64 - r32).max() / np.abs(r32).max()
        assert gap32 <= 5e-6 and gap32 <= 2 * loop_gap + 1e-7
        np.testing.assert_allclose(ep.actions[0], ref32.actions, rtol=0, atol=0)
        np.testing.assert_allclose(ep.rewards[0], ref64.rewards, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ep.rewards[0], ref32.rewards, rtol=0, atol=2e-3)


def test_torch_batch_equals_numpy():
    u0 = t.gym_initial_states(range(4))
    a = np.random.RandomState(1).uniform(-20, 20, (4, HEAD.n_steps))
    ep = t.rollout(u0, a)
    ep_t = t.rollout(torch.tensor(u0, dtype=torch.float64), torch.tensor(a))
    assert np.abs(ep_t.states.numpy() - ep.states).max() <= 1e-9 * np.abs(ep.states).max()
    np.testing.assert_allclose(ep_t.returns.numpy(), ep.returns, rtol=1e-12)


def test_open_loop_unstable_pair():
    lam = t.open_loop_rates(HEAD)
    assert lam[0].real == pytest.approx(0.9938, abs=1e-3) and abs(lam[0].imag) == pytest.approx(10.580, abs=1e-2)
    assert lam[1] == pytest.approx(np.conj(lam[0])) and lam[2].real < 0  # the only unstable pair
    ep = t.rollout(np.ones((1, HEAD.nx)), np.zeros((1, HEAD.n_steps)))
    growth = np.linalg.norm(ep.states[0, -1]) / np.linalg.norm(ep.states[0, 0])
    assert np.exp(HEAD.T * lam[0].real) == pytest.approx(144, abs=2)  # the mode's growth over 5 s
    assert 30 < growth < 60  # u0 = 1 with U = 0: the norm grows 44.6x (transients, not only the mode)


def test_backstepping_reproduces_notebook_table():
    """The notebook's u0 = 1 and u0 = 10 rows (289.8379892610982, 198.37980383622647) were
    printed with the 2024-01 env; the plain Gym loop and the batched map both reproduce them."""
    kernel = t.backstepping_kernel(V2024)
    u0 = np.stack([np.ones(V2024.nx), 10 * np.ones(V2024.nx)]).astype(np.float32)
    ref = transport1d_gym_loop.gym_reference_episode(u0[0], lambda obs: transport1d_gym_loop.backstepping_control_reference(kernel, obs), V2024)
    assert ref.rewards.sum() == pytest.approx(289.8379892610982, abs=1e-4)
    ep = t.rollout(u0, t.backstepping_policy(V2024), V2024)
    np.testing.assert_allclose(ep.returns, [289.8379892610982, 198.37980383622647], atol=1e-4)
    np.testing.assert_allclose(ep.rewards[0], ref.rewards, atol=1e-5)
    norms = np.linalg.norm(ep.states, axis=-1)
    assert (norms[:, -1] < 1e-2 * norms[:, 0]).all() and (norms[:, 20:].max(1) < norms[:, 0]).all()


def test_backstepping_gain_equals_examples_loop():
    u = t.gym_initial_state(3) * np.linspace(-1, 2, HEAD.nx, dtype=np.float32)
    ref = transport1d_gym_loop.backstepping_control_reference(t.backstepping_kernel(HEAD), u)
    assert t.backstepping_policy(HEAD)(u[None])[0] == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("cfg, expected", [(V2025, 242.83846), (HEAD, 247.90032), (V2024, 245.29309)],
                         ids=lambda x: getattr(x, "gym_version", ""))
def test_backstepping_50_episode_mean(cfg, expected):
    """Seeds 0..49 (the notebook never seeds, so its 243.06 — printed with the 2025-01 env — is
    one unseeded draw); ours agrees within its sampling error (standard error ~4)."""
    ep = t.rollout(t.gym_initial_states(range(50), cfg), t.backstepping_policy(cfg), cfg)
    mean, sem = ep.returns.mean(), ep.returns.std(ddof=1) / np.sqrt(50)
    assert not ep.truncated.any() and mean == pytest.approx(expected, abs=1e-3)
    if cfg is V2025:
        assert abs(mean - 243.06317949052624) < 2 * sem


def test_seeded_initial_draw_is_the_gyms():
    state = np.random.get_state()
    try:
        for s in (0, 7, 49):
            np.random.seed(s)
            gym = np.zeros((1, HEAD.nx), dtype=np.float32)
            gym[0] = np.ones(HEAD.nx) * np.random.uniform(1, 10)  # getInitialCondition, stored
            np.testing.assert_array_equal(t.gym_initial_state(s), gym[0])
    finally:
        np.random.set_state(state)
    a, b = t.gym_initial_states(range(50)), t.gym_initial_states(range(50))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32 and (a.min(1) == a.max(1)).all() and 1 <= a.min() and a.max() <= 10
    assert len(np.unique(a[:, 0])) == 50


def test_the_default_points_episodes_replay_in_the_gym_loop(tmp_path):
    """The quickstart's JEPA row (the committed branch-stage model at its tuned point) on two reported
    seeds: its recorded applied actions, stepped through the transcription of the Gym's own loop,
    earn the rewards its results.json records."""
    import json

    from pdejepa.cli import main
    from pdejepa.problems.transport1d import solver as tp

    out = tmp_path / "ev"
    assert main(["evaluate", "--problem", "transport1d", "--controller", "stabilise-field", "--checkpoint",
                 str(COMMITTED / "transport-branch-cpu"), "--seeds", "0-1", "--out", str(out), "--no-plots"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res["settings_source"].values()) == {"tuned"}
    for ep in res["episodes"]:
        ref = transport1d_gym_loop.gym_reference_episode(tp.gym_initial_state(ep["seed"]), np.array(ep["actions"]))
        assert float(np.sum(ref.rewards)) == pytest.approx(ep["native_reward"], abs=1e-2)
        assert ep["native_reward"] > 150  # stabilised: the zero action earns < 0 on these seeds
