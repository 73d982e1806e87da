"""Planner costs and observables against plain formulas; the planning package's wall."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from pdejepa.plan.costs import Goal, Objective, Readouts, WeightedTerm, parse_cost
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.observables import OBSERVABLES
from pdejepa.plan.operating_point import operating_points, OperatingPoint
from pdejepa.problem import get_problem
from pdejepa.problems.ns2d import enstrophy, kinetic_energy, upper_mean_u
from pdejepa.problems.ns2d import reward as ns2d_reward

rng = np.random.default_rng(0)
B, N, H, D = 2, 3, 5, 4
NY, NX = 21, 21
M = NY * NX * 2

OPERATING_POINTS = operating_points("ns2d")
NS2D = get_problem("ns2d")


def cost_of(spec, z, a, goal=Goal(), readouts=Readouts(), stride=2):
    return Objective(spec).bind(goal, readouts, stride, NS2D)(torch.tensor(z), torch.tensor(a)).numpy()


def plain_latent_cost(z, goal, a, alpha, lam, steps, a_ref=2.0):
    out = np.zeros((B, N))
    for b in range(B):
        for n in range(N):
            out[b, n] = alpha * sum(np.sum((z[b, n, h - 1] - goal[b, h - 1]) ** 2) for h in steps)
            out[b, n] += lam * sum((a[b, n, h] - a_ref) ** 2 for h in range(H))
    return out


def test_latent_term_is_the_papers_formula_with_a_step_subset():
    z, goal, a = rng.normal(size=(B, N, H, D)), rng.normal(size=(H, D)), rng.uniform(0, 4, (B, N, H))
    goals = np.broadcast_to(goal, (B, H, D))
    for spec, alpha, lam, steps in [("latent:1", 1.0, 0.0, None), ("latent:0.05@3-5 + action:0.05", 0.05, 0.05, (3, 4, 5)),
                                    ("latent:2@5 + action:1", 2.0, 1.0, (5,))]:
        got = cost_of(spec, z, a, Goal(latents=torch.tensor(goal)))
        np.testing.assert_allclose(got, plain_latent_cost(z, goals, a, alpha, lam, steps or range(1, H + 1)))


def test_cost_from_scores_the_state_terms_from_a_step_on_and_every_action():
    """Objective(spec, state_from=K): the state terms score steps K..H (the formula with that step
    subset), the action terms every step; K outside 1..H is refused before planning."""
    z, goal, a = rng.normal(size=(B, N, H, D)), rng.normal(size=(H, D)), rng.uniform(0, 4, (B, N, H))
    got = Objective("latent:2 + action:0.5", state_from=3).bind(Goal(latents=torch.tensor(goal)), Readouts(), 2, NS2D)(
        torch.tensor(z), torch.tensor(a)).numpy()
    np.testing.assert_allclose(got, plain_latent_cost(z, np.broadcast_to(goal, (B, H, D)), a, 2.0, 0.5, (3, 4, 5)))
    assert OperatingPoint("latent:1", cost_from=4).objective.state_from == 4
    with pytest.raises(ValueError, match="cost-from 6"):
        Objective("latent:1", state_from=6).check_horizon(H)
    # a state term whose steps all lie before K would score nothing: refused; an action term is not a state term
    with pytest.raises(ValueError, match="'latent' scores rollout steps \\[1, 2\\], all before"):
        Objective("latent:1@1-2 + action:0.5", state_from=3).check_horizon(H)
    Objective("latent:1@2-4 + action:0.5@1", state_from=3).check_horizon(H)


def test_fixed_latent_goal_broadcasts_over_the_horizon():
    z, a = rng.normal(size=(B, N, H, D)), rng.uniform(0, 4, (B, N, H))
    star = rng.normal(size=D)
    got = cost_of("latent:1 + action:0.1", z, a, Goal(latents=torch.tensor(star)))
    np.testing.assert_allclose(got, plain_latent_cost(z, np.broadcast_to(star, (B, H, D)), a, 1.0, 0.1, range(1, H + 1)))


def test_probe_term_is_the_papers_observable_formula():
    z, a = rng.normal(size=(B, N, H, D)), rng.uniform(0, 4, (B, N, H))
    w = rng.normal(size=D)
    q_star = rng.normal(size=H)
    readouts = Readouts(probes={"ke": lambda zz: zz @ torch.tensor(w)})
    for goal, qs in [(torch.tensor(q_star), np.broadcast_to(q_star, (B, H))), (torch.tensor(0.232), np.full((B, H), 0.232))]:
        got = cost_of("ke:100@2,5 + action:0.05", z, a, Goal(values={"ke": goal}), readouts)
        ref = np.zeros((B, N))
        for b in range(B):
            for n in range(N):
                ref[b, n] = 100 * sum((z[b, n, h - 1] @ w - qs[b, h - 1]) ** 2 for h in (2, 5))
                ref[b, n] += 0.05 * np.sum((a[b, n] - 2.0) ** 2)
        np.testing.assert_allclose(got, ref)


def field_setup():
    z, a = rng.normal(size=(B, N, H, D)), rng.uniform(0, 4, (B, N, H))
    w, bias = rng.normal(size=(D, M)) * 0.1, rng.normal(size=M) * 0.1
    goal = rng.normal(size=(H, M)) * 0.1
    readouts = Readouts(field=lambda zz: zz @ torch.tensor(w) + torch.tensor(bias), field_shape=(NY, NX, 2))
    return z, a, w, bias, goal, readouts


def test_field_and_reward_terms_against_plain_formulas():
    z, a, w, bias, goal, readouts = field_setup()
    g = Goal(fields=torch.tensor(goal))
    field_ref, reward_ref, smooth_ref = np.zeros((B, N)), np.zeros((B, N)), np.zeros((B, N))
    last = np.array([1.0, 3.0])
    for b in range(B):
        for n in range(N):
            for h in range(H):
                sq = np.sum((z[b, n, h] @ w + bias - goal[h]) ** 2)
                field_ref[b, n] += sq / (NY * NX)
                # the Gym's step reward r = -|U - U*|^2 / (2 ny nx) - 0.05 (a - 2)^2, held 2 native steps
                reward_ref[b, n] -= 2 * (-sq / (2 * NY * NX) - 0.05 * (a[b, n, h] - 2) ** 2)
                prev = last[b] if h == 0 else a[b, n, h - 1]
                smooth_ref[b, n] += (a[b, n, h] - prev) ** 2
    np.testing.assert_allclose(cost_of("field:3", z, a, g, readouts), 3 * field_ref)
    np.testing.assert_allclose(cost_of("reward", z, a, g, readouts), reward_ref)
    np.testing.assert_allclose(cost_of("field:1 + reward:2", z, a, g, readouts), field_ref + 2 * reward_ref)
    got = cost_of("smooth:0.5", z, a, Goal(last_action=torch.tensor(last)))
    np.testing.assert_allclose(got, 0.5 * smooth_ref)
    first = cost_of("smooth", z, a)  # no action executed yet: differences within the plan only
    np.testing.assert_allclose(first, np.square(np.diff(a, axis=-1)).sum(axis=-1))


def test_observables_of_the_decoded_field():
    z, a, w, bias, goal, readouts = field_setup()
    q_star = rng.normal(size=H)
    got = cost_of("field-ke:10 + field-upper-u:2@1", z, a, Goal(values={"ke": torch.tensor(q_star),
                                                                       "upper-u": torch.tensor(0.3)}), readouts)
    dec = (z @ w + bias).reshape(B, N, H, NY, NX, 2)
    ref = 10 * ((kinetic_energy(dec) - q_star) ** 2).sum(-1) + 2 * (upper_mean_u(dec)[..., 0] - 0.3) ** 2
    np.testing.assert_allclose(got, ref)


def test_steady_term_is_the_decoded_fields_change_per_grid_point():
    z, a, w, bias, _, readouts = field_setup()
    dec = z @ w + bias
    ref = np.zeros((B, N))
    for b in range(B):
        for n in range(N):
            for h in range(1, H):  # none at h = 1: the plan's first field has no predicted predecessor
                ref[b, n] += np.sum((dec[b, n, h] - dec[b, n, h - 1]) ** 2) / (NY * NX)
    np.testing.assert_allclose(cost_of("steady:0.3", z, a, Goal(), readouts), 0.3 * ref)
    np.testing.assert_allclose(cost_of("steady@5", z, a, Goal(), readouts),
                               np.sum((dec[:, :, 4] - dec[:, :, 3]) ** 2, axis=-1) / (NY * NX))
    assert Objective("mean:1 + steady:1").needs("readout") == {"field", "mean"}
    assert Objective("mean:1 + steady:1").needs("goal") == {"mean"}


def test_the_field_is_decoded_once_per_cost_call():
    z, a, w, bias, goal, _ = field_setup()
    calls = []
    readouts = Readouts(field=lambda zz: calls.append(1) or zz @ torch.tensor(w), field_shape=(NY, NX, 2))
    cost_of("field:1 + reward + field-ke:1", z, a, Goal(fields=torch.tensor(goal), values={"ke": torch.tensor(0.1)}),
            readouts)
    assert len(calls) == 1


@pytest.mark.parametrize("spec, msg", [
    ("", "at least one term"), ("latent:", "bad cost term"), ("latent:-1", "finite number >= 0"),
    ("latent:nan", "finite number >= 0"), ("velocity:1", "unknown cost term 'velocity'"),
    ("latent:1@0", "distinct steps from 1 up"), ("latent:1@5,5", "distinct steps"), ("latent:1@x", "bad cost term"),
    ("latent:1 + ", "bad cost term"), ("ke:1:2", "bad cost term"),
    ("field:1e300", r"\(--cost\) must be a finite number >= 0 and <= 1e\+12"), ("field:1 + action:1e39", "<= 1e"),
    ("latent:1@5-3", "both its ends"), ("latent:1@1,5-3", "both its ends"), ("latent:1@3-", "both its ends"),
])
def test_bad_cost_strings_are_clear_errors(spec, msg):
    with pytest.raises(ValueError, match=msg):
        parse_cost(spec)


def test_the_weight_and_temperature_bounds_keep_the_float32_planner_finite():
    """At the largest weights and the smallest temperature a point accepts, the float32 MPPI
    weights of large costs are finite and sum to 1; past them (which the point refuses) they
    turn NaN, or the costs overflow (which the weights refuse)."""
    from pdejepa.limits import MAX_WEIGHT, MIN_TEMPERATURE
    from pdejepa.plan.mppi import weights

    z = torch.tensor(rng.normal(size=(B, N, H, D)) * 1e3, dtype=torch.float32)
    a = torch.tensor(rng.uniform(0, 4, (B, N, H)), dtype=torch.float32)
    point = OperatingPoint(f"latent:{MAX_WEIGHT:g} + action:{MAX_WEIGHT:g}", temperature=MIN_TEMPERATURE)
    costs = point.objective.bind(Goal(latents=torch.zeros(D)), Readouts(), 2, NS2D)(z, a)
    w = weights(costs, point.temperature)
    assert torch.isfinite(w).all() and torch.allclose(w.sum(-1), torch.ones(B))
    assert torch.isnan(weights(costs, 1e-320)).all()
    with pytest.raises(ValueError, match="infinite for every candidate"):  # costs past float32's range
        weights(costs / MAX_WEIGHT * 1e39, 1.0)
    with pytest.raises(ValueError, match=r"temperature must be a finite number > 0, at least 1e-12 \(--temperature\)"):
        OperatingPoint("latent:1", temperature=1e-320)


def test_parse_reads_weights_and_steps():
    assert parse_cost("latent:1@5 + action:0.01") == (WeightedTerm("latent", 1.0, (5,)), WeightedTerm("action", 0.01, None))
    assert parse_cost(" reward ") == (WeightedTerm("reward", 1.0, None),)
    assert parse_cost("ke:1e2@3-5") == (WeightedTerm("ke", 100.0, (3, 4, 5)),)
    assert parse_cost("ke@1, 3 - 4") == (WeightedTerm("ke", 1.0, (1, 3, 4)),)  # spaces around , and -
    with pytest.raises(ValueError, match="bad rollout steps @1 2"):  # not step 12
        parse_cost("ke@1 2")
    assert Objective("field:1 + ke:2 + field-enstrophy + latent").needs("readout") == {"field", "ke"}
    assert Objective("field:1 + ke:2 + field-enstrophy + latent").needs("goal") == {"field", "ke", "enstrophy", "latent"}


def test_step_subset_out_of_range_is_an_error():
    with pytest.raises(ValueError, match="1..5"):
        Objective("latent:1@6").check_horizon(5)
    with pytest.raises(ValueError, match="1..5"):
        cost_of("latent:1@2,6", rng.normal(size=(B, N, H, D)), np.zeros((B, N, H)), Goal(latents=torch.zeros(D)))


def test_setpoints_need_a_fixed_goal_of_one_observable():
    with pytest.raises(ValueError, match="only to regulation"):
        OperatingPoint("ke:1", setpoint=0.2)
    with pytest.raises(ValueError, match="goal of one observable"):
        OperatingPoint("latent:1", fixed=True, setpoint=0.2)
    with pytest.raises(ValueError, match="temperature"):
        OperatingPoint("ke:1", temperature=0.0)
    assert OperatingPoint("ke:1 + action:0.1", fixed=True, setpoint=0.2).setpoint == 0.2


@pytest.mark.parametrize("setting, value, what", [
    ("horizon", 2.5, "an integer or None"), ("samples", 2.5, "an integer"), ("iterations", 1.5, "an integer"),
    ("horizon", True, "an integer"), ("refine_steps", 1.5, "an integer"), ("cost_from", 2.5, "an integer"),
    ("elites", 1.0, "an integer"), ("temperature", "0.1", "a real number, got '0.1'"), ("temperature", True, "a real"),
    ("sigma", False, "a real number or None"), ("fixed", 1, r"a bool \(True or False\), got 1"),
    ("goal_window", "yes", "a bool"), ("refine", 3, "a string or None"),
])
def test_an_operating_points_settings_are_of_their_types(setting, value, what):
    """A count that is not an integer (or is a bool), a number that is not a real one, a flag that
    is not a bool: refused by name and flag before anything runs, not deep in torch."""
    flag = setting.replace("_", "-")
    with pytest.raises(ValueError, match=rf"the operating point's {setting} \(--{flag}\) must be {what}"):
        OperatingPoint("field:1", **{setting: value})
    assert OperatingPoint("field:1", temperature=1, sigma=0.5, horizon=5, fixed=True).temperature == 1


def test_a_goal_window_needs_a_tracked_field_or_observable_goal():
    for point in (dict(cost="field:1", fixed=True), dict(cost="latent:1"), dict(cost="action:1")):
        with pytest.raises(ValueError, match="--goal-window"):
            OperatingPoint(**point, goal_window=True)
    with pytest.raises(ValueError, match="--no-goal-window plans it without one"):  # e.g. --fixed on a windowed point
        OperatingPoint("field:1", fixed=True, goal_window=True)
    assert OperatingPoint("latent:1 + ke:1", goal_window=True).goal_window
    assert OperatingPoint("field:1", fixed=True, goal_window=False).goal_window is False


def test_window_means_are_the_mean_of_each_hold_windows_frames():
    """Row f: the mean of rows f - w + 1 .. f (from row 0 at the start), against a plain loop;
    width 1 is the frames themselves."""
    from pdejepa.target import window_means

    frames = torch.as_tensor(np.random.default_rng(0).normal(size=(9, 2, 3)), dtype=torch.float32)
    for w in (1, 2, 5):
        plain = np.stack([frames.numpy()[max(0, f - w + 1): f + 1].mean(axis=0) for f in range(9)])
        np.testing.assert_allclose(window_means(frames, w).numpy(), plain, rtol=1e-6, atol=1e-7)
    assert torch.equal(window_means(frames, 1), frames) and window_means(frames, 2).dtype == torch.float32
    with pytest.raises(ValueError, match=">= 1 native step"):
        window_means(frames, 0)


def test_the_papers_operating_points_are_cost_strings():
    p = OPERATING_POINTS
    assert p["latent-tracking"].cost == "latent:1" and p["latent-reward"].cost == "latent:0.05 + action:0.05"
    assert (p["ke-reward"].cost, p["ke-reward"].temperature) == ("ke:1 + action:0.05", 0.1)
    assert p["ke-tracking"].cost == "ke:100 + action:0.05"
    assert (p["ke-aperiodic"].cost, p["ke-aperiodic"].temperature) == ("ke:1", 0.004)
    assert p["ke-regulate"].setpoint == 0.232 and p["ke-regulate"].fixed and p["latent-regulate"].fixed
    # our choice (docs/planning.md): score the last rollout step only
    assert p["latent-regulate"].cost == "latent:1@5 + action:0.01"
    assert p["field-reward"].cost == "reward"
    assert MPPIConfig.temperature == 0.1  # the one default temperature


def test_kinetic_energy_is_the_paper_formula_on_numpy_and_torch():
    f = rng.normal(size=(3, 7, 21, 21, 2))
    plain = np.array([[sum(f[a, b, i, j, 0] ** 2 + f[a, b, i, j, 1] ** 2 for i in range(21) for j in range(21))
                       / (2 * 21 ** 2) for b in range(7)] for a in range(3)])
    assert kinetic_energy is ns2d_reward.kinetic_energy  # the probe reads out the evaluation metric itself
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
    assert set(OBSERVABLES) >= {"ke", "enstrophy", "upper-u", "centre-u", "centre-v"}
    g[10, 10] = (0.7, -0.2)
    assert (OBSERVABLES["centre-u"](g), OBSERVABLES["centre-v"](g)) == (0.7, -0.2)
    with pytest.raises(ValueError, match="unknown observable 'vorticity' of ns2d"):
        get_problem("ns2d").observable("vorticity")


def test_planning_and_the_model_never_import_a_simulator():
    """The walls: the planner, the world model and the problem interface import no plant: of a
    problem's folder only its data (its definition, operating points and reward formula) loads."""
    code = ("import sys, pdejepa.plan, pdejepa.plan.probe_data, pdejepa.model, pdejepa.problems; "
            "bad = [m for m in sys.modules if m.startswith('pdejepa.eval') or (m.startswith('pdejepa.problems.') "
            "and m.count('.') == 3 and m.rsplit('.', 1)[1] not in ('points', 'reward'))]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
