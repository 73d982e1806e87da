"""MPPI against the paper's equations, on toy problems with known optima."""

import numpy as np
import pytest
import torch

from pdejepa.plan.mppi import MPPIConfig as _MPPIConfig
from pdejepa.plan.mppi import initial_plan, shift, solve, weights
from pdejepa.problem import get_problem

NS2D = get_problem("ns2d")


def MPPIConfig(**kw):
    """The solver's settings in the cavity's box [0, 4] from a_ref 2 (the box these toy optima lie in)."""
    return _MPPIConfig(**kw).within(NS2D)


def identity_rollout(candidates):
    return candidates


def quadratic(goal):
    return lambda pred, actions: (pred - goal).square().sum(dim=-1)


def test_converges_to_the_optimum_of_a_quadratic_for_every_episode():
    goal = torch.tensor([[1.0, 1.5, 2.5, 3.0, 0.5], [3.5, 3.5, 3.5, 3.5, 3.5]])[:, None, :]
    # small sigma, many samples: Monte Carlo error ~0.01, contraction 0.56 per iteration
    cfg = MPPIConfig(n_samples=2048, iterations=12, sigma=0.2)
    res = solve(identity_rollout, quadratic(goal), initial_plan(2, cfg), cfg, torch.Generator().manual_seed(0))
    np.testing.assert_allclose(res.plan.numpy(), goal[:, 0].numpy(), atol=0.03)


def test_an_episodes_first_plan_refines_first_iterations_times_and_reaches_a_far_optimum():
    """A cold plan at a_init far from the optimum (10 sigmas away) needs more iterations than a
    warm one: ``first_plan`` gives it ``first_iterations``; None keeps R."""
    cfg = _MPPIConfig(n_samples=256, iterations=3, sigma=1.0, a_min=-20.0, a_max=20.0, a_init=0.0,
                      first_iterations=12)
    assert cfg.first_plan() == _MPPIConfig(n_samples=256, iterations=12, sigma=1.0, a_min=-20.0, a_max=20.0,
                                           a_init=0.0, first_iterations=12)
    assert MPPIConfig(iterations=4).first_plan() == MPPIConfig(iterations=4)
    goal = torch.full((1, 1, 5), 10.0)
    gap = {}
    for name, c in (("warm settings", cfg), ("first plan", cfg.first_plan())):
        res = solve(identity_rollout, quadratic(goal), initial_plan(1, c), c, torch.Generator().manual_seed(0))
        gap[name] = (res.plan - 10.0).abs().max().item()
    assert gap["warm settings"] > 3.0 and gap["first plan"] < 1.0
    with pytest.raises(ValueError, match="first_iterations must be >= 1"):
        _MPPIConfig(first_iterations=0)


def test_optimum_outside_the_bounds_is_approached_from_inside_through_the_clip():
    cfg = MPPIConfig(iterations=6)
    seen = []

    def rollout(c):
        seen.append(c.clone())
        return c

    res = solve(rollout, quadratic(torch.full((1, 1, 5), 6.0)), initial_plan(1, cfg), cfg,
                torch.Generator().manual_seed(1))
    allc = torch.cat(seen)
    assert allc.min() >= 0.0 and allc.max() <= 4.0
    assert (allc == 4.0).float().mean() > 0.3  # clipped onto the bound, not resampled
    assert res.plan.min() > 3.9 and res.plan.max() <= 4.0


def test_the_plan_never_leaves_the_bounds_through_rounding():
    """Weights favouring candidates clipped to a_max: their float32 weighted mean can round one
    ulp above 4.0 (it did for 6 of these 50 seeds), and an executed 4.0000005 is an invalid action."""
    cfg = MPPIConfig(iterations=1)
    for seed in range(50):
        res = solve(identity_rollout, lambda p, a: -10 * a.sum(dim=-1), torch.full((8, 5), 4.0), cfg,
                    torch.Generator().manual_seed(seed))
        assert res.plan.max() <= 4.0 and res.action.max() <= 4.0
        assert res.plan.max() > 3.99  # pushed onto the bound, not away from it


def test_one_iteration_is_exactly_the_papers_update():
    """Candidates = clip(plan + sigma * eps) with eps drawn from the generator; the new plan is
    the plain-formula softmax-weighted mean of the clipped candidates."""
    cfg = MPPIConfig(n_samples=64, iterations=1, sigma=1.5, temperature=0.3)
    plan = torch.tensor([[0.2, 3.9, 2.0, 1.0, 3.0], [2.0, 2.0, 2.0, 2.0, 2.0]])
    goal = torch.tensor([0.0, 4.0, 1.0, 2.0, 3.0])
    eps = torch.randn((2, 64, 5), generator=torch.Generator().manual_seed(7)).numpy().astype(np.float64)
    cand = np.clip(plan.numpy()[:, None, :] + 1.5 * eps, 0.0, 4.0)
    cost = ((cand - goal.numpy()) ** 2).sum(-1) + np.abs(cand).sum(-1)
    w = np.exp(-(cost - cost.min(axis=1, keepdims=True)) / 0.3)
    w /= w.sum(axis=1, keepdims=True)
    expected = (w[..., None] * cand).sum(axis=1)

    res = solve(identity_rollout, lambda p, a: (p - goal).square().sum(-1) + a.abs().sum(-1), plan, cfg,
                torch.Generator().manual_seed(7))
    np.testing.assert_allclose(res.plan.numpy(), expected, atol=1e-5)


def test_weights_are_the_plain_softmax_and_ignore_a_common_offset():
    j = torch.tensor([[3.0, 1.0, 2.0, 10.0], [1000.0, 1000.2, 1000.1, 1003.0]], dtype=torch.float64)
    w = weights(j, 0.1).numpy()
    ref = np.exp(-j.numpy()[0] / 0.1) / np.exp(-j.numpy()[0] / 0.1).sum()
    np.testing.assert_allclose(w[0], ref, rtol=1e-12)
    np.testing.assert_allclose(w[1], weights(j[1:] - 1000.0, 0.1).numpy()[0], rtol=1e-12)
    assert np.isfinite(w).all() and np.allclose(w.sum(1), 1.0)
    inf = weights(torch.tensor([[1.0, float("inf"), 2.0]]), 0.1)  # an overflowed candidate weighs nothing
    np.testing.assert_allclose(inf[0].numpy(), weights(torch.tensor([[1.0, 2.0]]), 0.1)[0, [0, 0, 1]].numpy() *
                               np.array([1, 0, 1]), rtol=1e-6)
    for bad in ([[1.0, float("nan")]], [[float("inf"), float("inf")]], [[1.0, -float("inf")]]):  # all NaN weights
        with pytest.raises(ValueError, match="costs are NaN or -inf, or infinite for every candidate"):
            weights(torch.tensor(bad), 0.1)


def test_executes_the_first_action_and_warm_starts_with_the_shifted_plan():
    np.testing.assert_array_equal(shift(torch.tensor([[1.0, 2, 3, 4, 5]])).numpy(), [[2, 3, 4, 5, 5]])
    cfg = MPPIConfig(n_samples=32)
    res = solve(identity_rollout, quadratic(torch.tensor(3.0)), initial_plan(3, cfg), cfg,
                torch.Generator().manual_seed(0))
    assert torch.equal(res.action, res.plan[:, 0])
    assert torch.equal(res.warm_start, torch.cat((res.plan[:, 1:], res.plan[:, -1:]), dim=1))


def test_initial_plan_is_the_reference_action():
    assert torch.equal(initial_plan(2, MPPIConfig()), torch.full((2, 5), 2.0))  # the problem's a_ref
    assert torch.equal(initial_plan(2, _MPPIConfig()), torch.zeros(2, 5))  # the solver's own: a unit box
    assert (_MPPIConfig().a_min, _MPPIConfig().a_max) == (-1.0, 1.0)


def test_one_batched_rollout_per_iteration():
    calls = []

    def rollout(c):
        calls.append(tuple(c.shape))
        return c

    cfg = MPPIConfig()
    solve(rollout, quadratic(torch.tensor(1.0)), initial_plan(4, cfg), cfg, torch.Generator().manual_seed(0))
    assert calls == [(4, 512, 5)] * 3


def test_deterministic_under_a_seed():
    cfg = MPPIConfig(n_samples=16)

    def run(seed):
        return solve(identity_rollout, quadratic(torch.tensor(1.0)), initial_plan(2, cfg), cfg,
                     torch.Generator().manual_seed(seed)).plan

    assert torch.equal(run(3), run(3))
    assert not torch.equal(run(3), run(4))


def test_bad_shapes_and_configs_are_errors():
    cfg = MPPIConfig()
    with pytest.raises(ValueError, match="plan must be"):
        solve(identity_rollout, quadratic(torch.tensor(1.0)), torch.zeros(2, 4), cfg)
    with pytest.raises(ValueError, match="cost must return"):
        solve(identity_rollout, lambda p, a: p.sum(), initial_plan(1, cfg), cfg)
    with pytest.raises(ValueError):
        _MPPIConfig(temperature=0.0)
    with pytest.raises(ValueError):
        _MPPIConfig(a_init=5.0)
    for bad in (dict(temperature=1e-300), dict(sigma=1e39), dict(horizon=10**12), dict(n_samples=2.5),
                dict(iterations=2.0), dict(horizon=True), dict(first_iterations=1.5)):  # as OperatingPoint refuses them
        with pytest.raises(ValueError):
            _MPPIConfig(**bad)
    assert _MPPIConfig(n_samples=np.int64(8)).n_samples == 8


# ---- the sampler's options beside the paper's (iCEM) and gradient refinement

def test_default_sampler_draws_the_papers_white_noise_bit_for_bit():
    """noise_beta 0, sigma_decay 1, no elites: the paper's update (plain re-implementation) exactly."""
    cfg = MPPIConfig(n_samples=64, iterations=3)
    goal = torch.tensor([[[1.0, 2.0, 3.0, 2.5, 0.5]]])
    res = solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), cfg, torch.Generator().manual_seed(3))
    gen, plan = torch.Generator().manual_seed(3), initial_plan(1, cfg)
    for _ in range(3):
        cand = (plan[:, None] + 0.6 * torch.randn((1, 64, 5), generator=gen)).clamp(0.0, 4.0)
        w = torch.softmax(-((cand - goal).square().sum(-1) - (cand - goal).square().sum(-1).min()) / 0.1, dim=-1)
        plan = (w[..., None] * cand).sum(1).clamp(0.0, 4.0)
    assert torch.equal(res.plan, plan) and res.carry is None


def test_coloured_noise_has_unit_variance_and_correlates_neighbouring_steps_more_with_beta():
    from pdejepa.plan.noise import coloured
    gen = torch.Generator().manual_seed(0)
    lag1 = {}
    for beta in (0.0, 1.0, 2.0):
        x = coloured((100_000, 8), beta, gen, torch.float64)
        np.testing.assert_allclose(x.var(dim=0).numpy(), 1.0, atol=0.02)
        np.testing.assert_allclose(x.mean(dim=0).numpy(), 0.0, atol=0.02)
        lag1[beta] = float(torch.corrcoef(x.T)[0, 1])
    assert abs(lag1[0.0]) < 0.02 and 0.2 < lag1[1.0] < lag1[2.0]
    # white noise is the generator's randn stream itself
    assert torch.equal(coloured((3, 5), 0.0, torch.Generator().manual_seed(1)),
                       torch.randn((3, 5), generator=torch.Generator().manual_seed(1)))


def test_sigma_shrinks_by_sigma_decay_each_iteration():
    cfg = MPPIConfig(n_samples=4096, iterations=3, sigma=0.4, sigma_decay=0.5)
    spreads = []

    def rollout(c):
        spreads.append(float((c - c.mean(dim=1, keepdim=True)).std()))
        return c

    solve(rollout, lambda p, a: torch.zeros(a.shape[:2]), initial_plan(1, cfg), cfg, torch.Generator().manual_seed(0))
    np.testing.assert_allclose(spreads, [0.4, 0.2, 0.1], rtol=0.05)


def _plain_elite_mppi(cost, plan, cfg, generator, carry=None):
    """The reference: every iteration scores all its candidates, the carried elites included."""
    elites = carry
    for _ in range(cfg.iterations):
        cands = (plan[:, None] + cfg.sigma * torch.randn(plan.shape[0], cfg.n_samples, plan.shape[1],
                                                          generator=generator)).clamp(cfg.a_min, cfg.a_max)
        if elites is not None:
            cands = torch.cat((cands, elites), dim=1)
        c = cost(cands, cands)
        plan = (weights(c, cfg.temperature)[..., None] * cands).sum(1).clamp(cfg.a_min, cfg.a_max)
        elites = cands.gather(1, c.topk(cfg.elites, dim=1, largest=False).indices[..., None].expand(-1, -1, plan.shape[1]))
    return plan, shift(elites)


def test_elites_join_the_next_iteration_and_the_next_step_shifted():
    """The E best candidates of an iteration join the next one, and, shifted, the next control
    step's first. A candidate's cost is the same number all step, so an iteration scores only its
    new samples and reuses the elites' costs: the plan is the plain loop's that rescores them."""
    cfg = MPPIConfig(n_samples=32, iterations=3, elites=4)
    seen = []

    def rollout(c):
        seen.append(c.clone())
        return c

    goal = torch.tensor([[[1.0, 1.0, 3.0, 3.0, 2.0]], [[0.5, 3.0, 1.0, 2.0, 3.5]]])
    cost = quadratic(goal)
    res = solve(rollout, cost, initial_plan(2, cfg), cfg, torch.Generator().manual_seed(0))
    assert [s.shape[1] for s in seen] == [32, 32, 32]  # only new samples are scored within a step
    plan, carry = _plain_elite_mppi(cost, initial_plan(2, cfg), cfg, torch.Generator().manual_seed(0))
    assert torch.equal(res.plan, plan) and torch.equal(res.carry, carry)
    seen.clear()
    res2 = solve(rollout, cost, res.warm_start, cfg, torch.Generator().manual_seed(1), carry=res.carry)
    assert [s.shape[1] for s in seen] == [36, 32, 32]  # the carried ones are new at this step's state
    torch.testing.assert_close(seen[0][:, 32:], res.carry)
    plan, carry = _plain_elite_mppi(cost, res.warm_start, cfg, torch.Generator().manual_seed(1), res.carry)
    assert torch.equal(res2.plan, plan) and torch.equal(res2.carry, carry)


def test_gradient_refinement_never_worsens_the_plan_and_reaches_a_quadratics_optimum():
    from pdejepa.plan.refine import refine
    goal = torch.tensor([[1.0, 1.5, 2.5, 3.0, 0.5], [3.9, 3.5, 0.2, 3.5, 3.5]])
    weights_ = torch.tensor([1.0, 2.0, 0.5, 1.0, 3.0])  # a bowl of unequal curvatures
    cost = lambda p, a: ((p - goal[:, None]).square() * weights_).sum(-1)  # noqa: E731
    start = torch.full((2, 5), 2.0)
    before = cost(start[:, None], start[:, None])[:, 0]
    for steps in (1, 3, 40):
        out = refine(identity_rollout, cost, start, steps, 0.4, 0.0, 4.0)
        after = cost(out[:, None], out[:, None])[:, 0]
        assert (after <= before).all() and out.min() >= 0.0 and out.max() <= 4.0
    np.testing.assert_allclose(out.numpy(), goal.numpy(), atol=0.02)
    # a start at the optimum stays there (every step is undone)
    assert torch.equal(refine(identity_rollout, cost, goal, 5, 0.4, 0.0, 4.0), goal)


def test_refinement_is_plain_backtracking_descent_with_a_gradient_only_where_a_step_was_taken(monkeypatch):
    """S steps are S + 1 evaluations of the cost; the reverse pass runs at the start and after
    each of the first S - 1 steps that lowers some episode's cost (the others keep the gradient
    they had): the plan equals a plain loop's that computes every gradient, to the bit."""
    from pdejepa.plan import refine as module

    goal = torch.tensor([[1.0, 1.5, 2.5, 3.0, 0.5], [3.9, 3.5, 0.2, 3.5, 3.5]])
    cost = lambda p, a: ((p - goal[:, None]).square() * torch.arange(1.0, 6.0)).sum(-1)  # noqa: E731
    start = torch.full((2, 5), 2.0)

    def plain(steps, size):
        """The plan, and how many of the first steps - 1 steps lowered some episode's cost."""
        best, size, taken = start.clone(), torch.full((2,), size), 0
        best_cost = cost(best[:, None], best[:, None])[:, 0]
        for i in range(steps):
            x = best.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(cost(x[:, None], x[:, None]).sum(), x)
            trial = (best - size[:, None] * g / g.abs().amax(-1, keepdim=True)).clamp(0.0, 4.0)
            c = cost(trial[:, None], trial[:, None])[:, 0]
            better = c < best_cost
            taken += int(bool(better.any()) and i < steps - 1)
            best, best_cost = torch.where(better[:, None], trial, best), torch.where(better, c, best_cost)
            size = torch.where(better, size, size / 2)
        return best, taken

    real = torch.autograd.grad
    for size in (0.4, 8.0):  # 8: the first steps overshoot in both episodes and are undone
        reference, taken = plain(6, size)
        grads = []
        monkeypatch.setattr(torch.autograd, "grad", lambda *a, **k: grads.append(1) or real(*a, **k))
        out = module.refine(identity_rollout, cost, start, 6, size, 0.0, 4.0)
        monkeypatch.setattr(torch.autograd, "grad", real)
        assert len(grads) == 1 + taken
        assert torch.equal(out, reference)
    assert taken < 5  # the overshooting steps were not differentiated


def test_refinement_scores_its_steps_with_the_cost_about_the_given_plans_predictions():
    """A cost that offers about(predictions) is expanded about the start's predictions, and the
    cost it returns scores the start and every step."""
    from pdejepa.plan.refine import refine

    goal = torch.tensor([[1.0, 1.5, 2.5, 3.0, 0.5]])
    seen = []

    class Cost:
        def __init__(self, name):
            self.name = name

        def __call__(self, p, a):
            seen.append(self.name)
            return ((p - goal[:, None]).square()).sum(-1)

        def about(self, predictions):
            seen.append(("about", predictions.detach().clone()))
            return Cost("local")

    start = torch.full((1, 5), 2.0)
    out = refine(identity_rollout, Cost("cost"), start, 3, 0.4, 0.0, 4.0)
    assert seen[0][0] == "about" and seen[1:] == ["local"] * 4
    assert torch.equal(seen[0][1], start[:, None])  # the identity rollout's predictions of the start
    assert ((out - goal).abs() < (start - goal).abs()).all()


def test_solver_refines_through_the_gradient_rollout_and_asks_for_one():
    cfg = MPPIConfig(n_samples=16, iterations=1, refine_steps=20, refine_rate=0.1)
    goal = torch.tensor([[[1.0, 1.5, 2.5, 3.0, 0.5]]])
    plain = solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), MPPIConfig(n_samples=16, iterations=1),
                  torch.Generator().manual_seed(0))
    refined = solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), cfg, torch.Generator().manual_seed(0),
                    gradient=identity_rollout)
    assert (refined.plan - goal[0]).abs().max() < 0.5 * (plain.plan - goal[0]).abs().max()
    with pytest.raises(ValueError, match="differentiable rollout"):
        solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), cfg)
    for bad in (dict(noise_beta=-1.0), dict(sigma_decay=0.0), dict(elites=600), dict(refine_rate=2.0),
                dict(refine_steps=-1), dict(noise_beta=float("nan"))):
        with pytest.raises(ValueError):
            _MPPIConfig(**bad)


def identity_linearised(actions, jacobian=True):
    """The identity rollout with its Jacobian: predictions (B, H), d predictions / d actions (B, H, H)."""
    eye = torch.eye(actions.shape[1]).expand(actions.shape[0], -1, -1)
    return actions.clone(), eye.clone() if jacobian else None


def test_the_stencils_quadratic_model_is_a_quadratics_own_gradient_and_hessian():
    """Central differences on the stencil read a quadratic's gradient and Hessian exactly, whatever
    the spacing: against the formulas of c(x) = x^T A x / 2 + b^T x."""
    from pdejepa.plan.newton import quadratic_model, stencil

    offsets, pairs = stencil(4)
    assert offsets.shape == (1 + 8 + 6, 4) and pairs[0] == (0, 1) and len(pairs) == 6
    assert torch.equal(offsets[0], torch.zeros(4)) and torch.equal(offsets[1], torch.eye(4)[0])
    assert torch.equal(offsets[2], -torch.eye(4)[0]) and torch.equal(offsets[-1], torch.tensor([0.0, 0, 1, 1]))
    g = torch.Generator().manual_seed(0)
    m = torch.randn(2, 4, 4, generator=g, dtype=torch.float64)
    a, b, x0 = m @ m.transpose(1, 2), torch.randn(2, 4, generator=g, dtype=torch.float64), torch.randn(2, 4, dtype=torch.float64)
    for step in (0.01, 0.3):
        x = x0[:, None] + step * offsets.double()  # (B, P, H)
        phi = 0.5 * torch.einsum("bpi,bij,bpj->bp", x, a, x) + (b[:, None] * x).sum(-1)
        gradient, hessian = quadratic_model(phi, step, pairs)
        torch.testing.assert_close(gradient, (a @ x0[..., None])[..., 0] + b, rtol=1e-7, atol=1e-7)
        torch.testing.assert_close(hessian, a, rtol=1e-6, atol=1e-6)


def test_newton_reaches_a_coupled_quadratics_optimum_in_the_box_in_a_few_iterations():
    """A coupled bowl whose free optimum lies partly outside the box: a few Gauss-Newton iterations
    reach the box-constrained optimum (scipy's L-BFGS-B as the reference), from inside the box, never
    raising the cost; far fewer than the gradient steps that approach it."""
    from scipy.optimize import minimize

    from pdejepa.plan.newton import newton
    from pdejepa.plan.refine import refine

    g = torch.Generator().manual_seed(1)
    m = torch.randn(2, 5, 5, generator=g)
    a = m @ m.transpose(1, 2) + 0.5 * torch.eye(5)
    goal = torch.tensor([[1.0, 1.5, 2.5, 3.0, 0.5], [5.0, 3.5, -0.7, 3.5, 3.5]])  # episode 1: two past the box

    def cost(p, actions):
        e = p - goal[:, None]
        return torch.einsum("bni,bij,bnj->bn", e, a, e)

    an, gn = a.double().numpy(), goal.double().numpy()
    reference = np.stack([minimize(lambda x, i=i: (x - gn[i]) @ an[i] @ (x - gn[i]), np.full(5, 2.0),
                                   jac=lambda x, i=i: 2 * an[i] @ (x - gn[i]), method="L-BFGS-B",
                                   bounds=[(0.0, 4.0)] * 5, options={"ftol": 1e-15, "gtol": 1e-12}).x
                          for i in range(2)])
    assert (reference.min(), reference.max()) == (0.0, 4.0)  # the box holds the optimum back
    start = torch.full((2, 5), 2.0)
    before = cost(start[:, None], None)[:, 0]
    for steps in (1, 2, 4):
        out = newton(identity_linearised, cost, start, steps, 0.2, 0.0, 4.0)
        assert (cost(out[:, None], None)[:, 0] <= before).all() and out.min() >= 0.0 and out.max() <= 4.0
    np.testing.assert_allclose(out.numpy(), reference, atol=2e-3)
    gradient = refine(identity_rollout, cost, start, 4, 0.2, 0.0, 4.0)
    assert (cost(out[:, None], None) < cost(gradient[:, None], None)).all()
    # a start at the optimum stays there: every step is scored and undone unless it lowers the cost
    at = torch.tensor(reference, dtype=torch.float32)
    stay = newton(identity_linearised, cost, at, 3, 0.2, 0.0, 4.0)
    assert (cost(stay[:, None], None) <= cost(at[:, None], None)).all()


def test_newton_undoes_a_step_that_raises_the_cost_and_damps_the_next():
    """A cost whose quadratic model at the start points the wrong way (a concave bump): the step is
    scored, undone, and the damping grows until a step lowers the cost; the plan never gets worse."""
    from pdejepa.plan.newton import newton

    def cost(p, actions):  # a bump at 2 inside a wide bowl: Newton's step from 2.1 climbs the bump
        return torch.exp(-((p - 2.0) ** 2).sum(-1) * 4.0) + 0.01 * ((p - 3.0) ** 2).sum(-1)

    start = torch.full((1, 3), 2.1)
    seen = []

    def linearised(actions, jacobian=True):
        seen.append(actions.clone())
        return identity_linearised(actions, jacobian)

    out = newton(linearised, cost, start, 6, 0.1, 0.0, 4.0)
    costs = [cost(x[:, None], None)[0, 0].item() for x in seen]
    assert cost(out[:, None], None)[0, 0] <= costs[0]
    assert any(c > costs[0] for c in costs[1:])  # a step was undone


def test_solver_refines_by_newton_through_the_linearised_rollout_and_asks_for_one():
    cfg = MPPIConfig(n_samples=16, iterations=1, refine_steps=2, refine="newton")
    goal = torch.tensor([[[1.0, 1.5, 2.5, 3.0, 0.5]]])
    refined = solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), cfg, torch.Generator().manual_seed(0),
                    linearised=identity_linearised)
    np.testing.assert_allclose(refined.plan.numpy(), goal[0].numpy(), atol=1e-5)  # a quadratic: 2 damped steps
    with pytest.raises(ValueError, match=r"differentiable rollout \(linearised=\)"):
        solve(identity_rollout, quadratic(goal), initial_plan(1, cfg), cfg, gradient=identity_rollout)
    with pytest.raises(ValueError, match="refine must be one of gradient, newton"):
        _MPPIConfig(refine="lbfgs")
