"""Planner costs and observables against plain formulas; the planning package's wall."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from pdejepa import metrics
from pdejepa.plan.costs import OPERATING_POINTS, CostWeights, LatentTracking, ObservableTracking
from pdejepa.plan.observables import OBSERVABLES, enstrophy, get, kinetic_energy, upper_mean_u

rng = np.random.default_rng(0)
B, N, H, D = 2, 3, 5, 4


def plain_latent_cost(z, goal, a, alpha, lam, steps, a_ref=2.0):
    out = np.zeros((B, N))
    for b in range(B):
        for n in range(N):
            out[b, n] = alpha * sum(np.sum((z[b, n, h - 1] - goal[b, h - 1]) ** 2) for h in steps)
            out[b, n] += lam * sum((a[b, n, h] - a_ref) ** 2 for h in range(H))
    return out


def test_latent_tracking_is_the_papers_formula_with_a_step_subset():
    z, goal, a = rng.normal(size=(B, N, H, D)), rng.normal(size=(B, H, D)), rng.uniform(0, 4, (B, N, H))
    for steps, alpha, lam in [(None, 1.0, 0.0), ((3, 4, 5), 0.05, 0.05), ((5,), 2.0, 1.0)]:
        cost = LatentTracking(CostWeights(alpha, lam, steps=steps), torch.tensor(goal)[:, None])
        got = cost(torch.tensor(z), torch.tensor(a)).numpy()
        np.testing.assert_allclose(got, plain_latent_cost(z, goal, a, alpha, lam, steps or range(1, H + 1)))


def test_fixed_latent_goal_broadcasts_over_the_horizon():
    z, a = rng.normal(size=(B, N, H, D)), rng.uniform(0, 4, (B, N, H))
    star = rng.normal(size=D)
    got = LatentTracking(CostWeights(1.0, 0.1), torch.tensor(star))(torch.tensor(z), torch.tensor(a)).numpy()
    ref = plain_latent_cost(z, np.broadcast_to(star, (B, H, D)), a, 1.0, 0.1, range(1, H + 1))
    np.testing.assert_allclose(got, ref)


def test_observable_tracking_is_the_papers_formula():
    z, a = rng.normal(size=(B, N, H, D)), rng.uniform(0, 4, (B, N, H))
    w = rng.normal(size=D)
    q_star = rng.normal(size=(B, H))
    readout = lambda zz: zz @ torch.tensor(w)  # noqa: E731
    for goal, qs in [(torch.tensor(q_star)[:, None], q_star), (torch.tensor(0.232), np.full((B, H), 0.232))]:
        got = ObservableTracking(CostWeights(100.0, 0.05, steps=(2, 5)), readout, goal)(torch.tensor(z), torch.tensor(a))
        ref = np.zeros((B, N))
        for b in range(B):
            for n in range(N):
                ref[b, n] = 100 * sum((z[b, n, h - 1] @ w - qs[b, h - 1]) ** 2 for h in (2, 5))
                ref[b, n] += 0.05 * np.sum((a[b, n] - 2.0) ** 2)
        np.testing.assert_allclose(got.numpy(), ref)


def test_step_subset_out_of_range_is_an_error():
    with pytest.raises(ValueError, match="1..5"):
        LatentTracking(CostWeights(1.0, 0.0, steps=(0, 6)), torch.zeros(D))(torch.zeros(B, N, H, D), torch.zeros(B, N, H))
    with pytest.raises(ValueError, match="at least one rollout step"):
        CostWeights(1.0, 0.0, steps=())
    with pytest.raises(ValueError, match="must be >= 0"):
        CostWeights(1.0, -0.05)


def test_the_papers_operating_points():
    p = OPERATING_POINTS
    assert (p["latent-tracking"].weights.scale, p["latent-tracking"].weights.action_weight) == (1.0, 0.0)
    assert (p["latent-reward"].weights.scale, p["latent-reward"].weights.action_weight) == (0.05, 0.05)
    assert (p["ke-reward"].weights.scale, p["ke-reward"].weights.action_weight, p["ke-reward"].temperature) == (1.0, 0.05, 0.1)
    assert (p["ke-tracking"].weights.scale, p["ke-tracking"].weights.action_weight) == (100.0, 0.05)
    assert (p["ke-aperiodic"].weights.scale, p["ke-aperiodic"].weights.action_weight, p["ke-aperiodic"].temperature) == (1.0, 0.0, 0.004)
    assert p["ke-regulate"].setpoint == 0.232 and p["ke-regulate"].fixed and p["latent-regulate"].fixed
    # our choice (docs/planning.md): score the last rollout step only
    assert p["latent-regulate"].weights.steps == (5,)


def test_kinetic_energy_is_the_paper_formula_on_numpy_and_torch():
    f = rng.normal(size=(3, 7, 21, 21, 2))
    plain = np.array([[sum(f[a, b, i, j, 0] ** 2 + f[a, b, i, j, 1] ** 2 for i in range(21) for j in range(21))
                       / (2 * 21 ** 2) for b in range(7)] for a in range(3)])
    assert kinetic_energy is metrics.kinetic_energy  # the probe reads out the evaluation metric itself
    np.testing.assert_allclose(kinetic_energy(f), plain, rtol=1e-12)
    np.testing.assert_allclose(kinetic_energy(torch.tensor(f)).numpy(), plain, rtol=1e-12)


def test_enstrophy_of_solid_body_rotation_and_upper_mean_u():
    y, x = np.meshgrid(np.arange(21) * 0.05, np.arange(21) * 0.05, indexing="ij")
    f = np.stack((-(y - 0.5), x - 0.5), axis=-1)  # vorticity 2 everywhere -> enstrophy 2
    np.testing.assert_allclose(enstrophy(f), 2.0, rtol=1e-12)
    np.testing.assert_allclose(enstrophy(torch.tensor(f)).item(), 2.0, rtol=1e-12)
    g = np.zeros((21, 21, 2))
    g[10:, :, 0] = 3.0
    g[:10, :, 0] = -1.0
    assert upper_mean_u(g) == pytest.approx(3.0)
    assert set(OBSERVABLES) >= {"ke", "enstrophy", "upper-u"}
    with pytest.raises(ValueError, match="unknown observable"):
        get("vorticity")


def test_planning_never_imports_the_simulator():
    code = ("import sys, pdejepa.plan, pdejepa.plan.probe_data; "
            "bad = [m for m in sys.modules if m.startswith('pdejepa.envs')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
