"""Each loss term against a plain re-implementation of the paper's formula."""

import math

import numpy as np
import torch

from pdejepa.train import losses

rs = np.random.RandomState(0)


def test_rollout_loss_formula():
    zp, zt = rs.normal(size=(2, 5, 3, 4))
    plain = np.mean([np.mean([np.sum((zp[b, h] - zt[b, h]) ** 2) for h in range(3)]) for b in range(5)])
    assert math.isclose(float(losses.rollout_loss(torch.tensor(zp), torch.tensor(zt))), plain, rel_tol=1e-12)


def test_vicreg_variance_and_covariance_formulas():
    z = rs.normal(size=(9, 6)) * np.array([0.1, 0.3, 0.5, 1.0, 0.05, 2.0])
    n, d = z.shape
    zc = z - z.mean(0)
    c = zc.T @ zc / (n - 1)
    np.testing.assert_allclose(c, np.cov(z, rowvar=False), atol=1e-12)
    gamma, eps = 0.4, 1e-4
    plain_var = sum(max(0.0, gamma - math.sqrt(c[j, j] + eps)) for j in range(d)) / d
    plain_cov = sum(c[i, j] ** 2 for i in range(d) for j in range(d) if i != j) / d
    zt = torch.tensor(z)
    assert math.isclose(float(losses.vicreg_variance(zt, gamma, eps)), plain_var, rel_tol=1e-12)
    assert math.isclose(float(losses.vicreg_covariance(zt)), plain_cov, rel_tol=1e-12)


def test_straightening_formula_and_eps_cosine():
    z = rs.normal(size=(3, 6, 4))
    z[1, 2] = z[1, 1]  # a zero displacement: the eps-stabilised cosine must stay finite
    eps = 1e-8
    total, count = 0.0, 0
    for b in range(3):
        for t in range(4):
            a, c = z[b, t + 1] - z[b, t], z[b, t + 2] - z[b, t + 1]
            cos = a @ c / (max(np.linalg.norm(a), eps) * max(np.linalg.norm(c), eps))
            total += 1 - cos
            count += 1
    got = float(losses.straightening_loss(torch.tensor(z), eps))
    assert math.isfinite(got) and math.isclose(got, total / count, rel_tol=1e-12)
    line = torch.linspace(0, 1, 7, dtype=torch.float64)[None, :, None] * torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    assert float(losses.straightening_loss(line)) < 1e-12  # a straight trajectory costs nothing


def test_action_decoding_loss_formula():
    ap, at = rs.normal(size=(2, 4, 3))
    assert math.isclose(float(losses.action_decoding_loss(torch.tensor(ap), torch.tensor(at))),
                        float(np.mean((ap - at) ** 2)), rel_tol=1e-12)


def test_effective_rank_limits():
    iso = torch.tensor(rs.normal(size=(4000, 8)))
    assert 7.5 < losses.effective_rank(iso) <= 8.0
    line = torch.tensor(rs.normal(size=(100, 1))) * torch.tensor([[1.0, 2.0, -1.0]])
    assert abs(losses.effective_rank(line) - 1.0) < 1e-6
