"""Controlling the transport PDE: its cost terms and operating points, and the PPO / SAC
baselines run as evaluation controllers against the gymnasium env they were trained on."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import pdejepa  # noqa: F401  (registers the envs)
from pdejepa.eval.registry import build_controller, exact_point
from pdejepa.cli import main
from pdejepa.eval.rl import WEIGHTS, train_policy
from pdejepa.eval.runner import run_episodes
from pdejepa.plan.costs import Goal, Objective, Readouts
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import operating_points, OperatingPoint, adjust_point
from pdejepa.problem import get_problem
from pdejepa.problems.transport1d import l2_norm, log_l2_norm, recirculation, spatial_mean

TRANSPORT, NS2D = get_problem("transport1d"), get_problem("ns2d")
TRANSPORT1D = TRANSPORT


def test_transport_observables_are_their_formulas():
    u = np.random.default_rng(0).normal(size=(3, 7, 100, 1))
    np.testing.assert_allclose(l2_norm(u), np.linalg.norm(u[..., 0], axis=-1))
    np.testing.assert_array_equal(recirculation(u), u[..., 0, 0])
    np.testing.assert_allclose(spatial_mean(u), u[..., 0].mean(axis=-1))
    np.testing.assert_allclose(log_l2_norm(u), [[math.log(1 + np.linalg.norm(v)) for v in row[..., 0]] for row in u])
    t = torch.as_tensor(u)
    np.testing.assert_allclose(l2_norm(t).numpy(), l2_norm(u))
    np.testing.assert_allclose(log_l2_norm(t).numpy(), log_l2_norm(u))


def test_the_effort_term_is_the_absolute_deviation_from_the_problems_a_ref():
    a = torch.tensor(np.random.default_rng(1).uniform(-20, 20, size=(2, 3, 4)))
    z = torch.zeros(2, 3, 4, 5)
    cost = Objective("effort:0.5").bind(Goal(), Readouts(), 1, TRANSPORT1D)(z, a)
    np.testing.assert_allclose(cost.numpy(), 0.5 * np.abs(a.numpy()).sum(axis=-1))
    shifted = Objective("effort").bind(Goal(), Readouts(), 1, NS2D)(z, a)
    np.testing.assert_allclose(shifted.numpy(), np.abs(a.numpy() - 2.0).sum(axis=-1))


def test_terms_of_another_problem_are_refused():
    with pytest.raises(ValueError, match="the cost term 'reward' of 'reward' is ns2d's, not transport1d's"):
        Objective("reward").check_problem(TRANSPORT)
    with pytest.raises(ValueError, match="the cost term 'ke' of 'ke:1' is ns2d's"):
        Objective("ke:1").check_problem(TRANSPORT)
    with pytest.raises(ValueError, match="the cost term 'l2' of 'l2:1' is transport1d's, not ns2d's"):
        Objective("l2:1").check_problem(NS2D)
    for point in operating_points("transport1d").values():
        point.objective.check_problem(TRANSPORT)
    for point in operating_points("ns2d").values():
        point.objective.check_problem(NS2D)


def test_a_point_replaces_only_the_solver_settings_it_has():
    base = MPPIConfig().within(TRANSPORT)
    assert (base.a_min, base.a_max, base.a_init) == (-20.0, 20.0, 0.0)
    assert OperatingPoint("l2:1", temperature=2.0, sigma=4.0, horizon=12).solver(base) == \
        MPPIConfig(temperature=2.0, sigma=4.0, horizon=12, a_min=-20.0, a_max=20.0, a_init=0.0)
    assert OperatingPoint("latent:1").solver(MPPIConfig()) == MPPIConfig()
    with pytest.raises(ValueError, match="sigma must be a finite number > 0"):
        OperatingPoint("l2:1", sigma=0.0)
    assert OperatingPoint("l2:1", samples=256).solver(MPPIConfig()) == MPPIConfig(n_samples=256)
    with pytest.raises(ValueError, match=r"sample count \(--samples\) must be in 1.."):
        OperatingPoint("l2:1", samples=0)
    assert OperatingPoint("l2:1", iterations=6).solver(MPPIConfig()) == MPPIConfig(iterations=6)
    assert OperatingPoint("l2:1", first_iterations=10).solver(MPPIConfig()) == MPPIConfig(first_iterations=10)
    with pytest.raises(ValueError, match=r"first plan's iteration count \(--first-iterations\) must be in 1.."):
        OperatingPoint("l2:1", first_iterations=0)
    for bad, msg in ((dict(refine_steps=-1), r"refinement step count \(--refine-steps\) must be in 0..1000, got -1"),
                     (dict(refine_steps=10**5), r"\(--refine-steps\) must be in 0..1000"),
                     (dict(elites=600), r"carried elites \(--elites\) must be in 0..512 \(the candidates"),
                     (dict(samples=38, elites=39), r"\(--elites\) must be in 0..38"),
                     (dict(noise_beta=9.0), r"exponent \(--noise-beta\) must be a number in \[0, 4\], got 9.0"),
                     (dict(noise_beta=float("nan")), r"\(--noise-beta\)"),
                     (dict(sigma_decay=0.0), r"sigma decay \(--sigma-decay\) must be a number in \(0, 1\]"),
                     (dict(refine="lbfgs"), r"refinement \(--refine\) must be one of gradient, newton, got 'lbfgs'")):
        with pytest.raises(ValueError, match=msg):
            OperatingPoint("l2:1", **bad)
    assert OperatingPoint("l2:1", samples=38, elites=38, refine_steps=0, noise_beta=4.0, sigma_decay=1.0).solver(
        MPPIConfig()) == MPPIConfig(n_samples=38, elites=38, noise_beta=4.0)


def test_the_transport_planners_sample_count_is_the_points_unless_the_command_line_names_one(tmp_path):
    """results.json records the candidates the planner drew: the point's 256, or --samples; and
    true-model MPPI's horizon: its own 18 control steps (not the latent points'), or --horizon."""
    import json

    base = ["evaluate", "--problem", "transport1d", "--controller", "true-mppi", "--seeds", "100", "--no-plots"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    assert main(base + ["--samples", "16", "--horizon", "8", "--iterations", "2", "--out", str(tmp_path / "b")]) == 0
    assert main(base + ["--point", "track-field", "--out", str(tmp_path / "c")]) == 0
    got = [json.loads((tmp_path / d / "results.json").read_text()) for d in "abc"]
    assert [r["mppi_samples"] for r in got] == [256, 16, 256]
    assert [r["operating_point"]["samples"] for r in got] == [256, 16, 256]
    assert [r["operating_point"]["horizon"] for r in got] == [18, 8, 18]  # the tuned 18 (docs), or --horizon
    assert [r["operating_point"]["iterations"] for r in got] == [None, 2, None]  # the solver's 3, or --iterations
    assert TRANSPORT.true_model_horizon == 18 and operating_points("transport1d")["stabilise-field"].horizon == 5  # latent steps


@pytest.fixture(scope="module")
def ppo(tmp_path_factory):
    """A PPO policy trained one rollout (2,048 steps) through the command line: asked for 2,000,
    it trains the whole rollout, and policy.json records both."""
    out = tmp_path_factory.mktemp("ppo") / "policy"
    assert main(["rl", "train", "--problem", "transport1d", "--algo", "ppo", "--timesteps", "2000", "--out", str(out)]) == 0
    meta = json.loads((out / "policy.json").read_text())
    assert (meta["timesteps"], meta["timesteps_trained"]) == (2000, 2048)
    return out


def test_a_trained_policy_scores_in_our_runner_what_it_scores_in_the_gym_env(ppo):
    """The policy through the runner and the plant's reward against the same policy stepping
    the gymnasium env itself (float32 observations and actions, the env's TunedReward1D)."""
    controller = build_controller("ppo", str(ppo), problem=TRANSPORT)
    plant = TRANSPORT.make_plant()
    target = plant.target("zero")
    seeds = [0, 1, 2]
    ep = run_episodes(controller, target, seeds)
    ours = ep.returns
    env = gym.make("pdejepa/Transport1D-v0")
    for i, seed in enumerate(seeds):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            a, _ = controller.policy.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(a)
            total, done = total + r, term or trunc
        assert ours[i] == pytest.approx(total, rel=1e-4, abs=1e-3)


def test_a_policy_with_altered_weights_or_of_another_algorithm_is_refused(ppo, tmp_path):
    with pytest.raises(ValueError, match="holds a ppo policy, not sac"):
        build_controller("sac", str(ppo), problem=TRANSPORT)
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in ppo.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    data = bytearray((bad / WEIGHTS).read_bytes())
    data[-1] ^= 1
    (bad / WEIGHTS).write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match the hash"):
        build_controller("ppo", str(bad), problem=TRANSPORT)
    with pytest.raises(FileNotFoundError, match="no trained RL policy"):
        build_controller("ppo", str(tmp_path / "none"), problem=TRANSPORT)
    with pytest.raises(FileExistsError, match="holds a trained policy already"):
        train_policy("ppo", 2048, 0, ppo, "transport1d")


def assert_rolls_out_exactly(controller, stride):
    """The controller's rollout of random candidates (2 episodes x 3 x 4 planner steps) is the
    plant's own steps, each value held ``stride`` control steps, read after each held value."""
    from pdejepa.problems.transport1d import solver as tp

    controller.reset(TRANSPORT.make_plant().target("zero"), 2)
    u0 = tp.gym_initial_states([0, 1])
    controller.observe_state(u0, 0)
    cand = torch.tensor(np.random.default_rng(stride).uniform(-20, 20, (2, 3, 4)))
    states = controller._rollout(controller.state, 0)(cand)[..., 0]
    u = np.repeat(u0[:, None].astype(np.float64), 3, axis=1)
    for h in range(4):
        for k in range(stride):
            u = tp.solver().step(u, cand[..., h].numpy(), stride * h + k)
        np.testing.assert_allclose(states[:, :, h].numpy(), u, rtol=1e-12, atol=1e-9)


def test_true_model_mppi_rolls_candidates_out_exactly_and_stabilises():
    controller = build_controller("true-mppi", problem=TRANSPORT, mppi=MPPIConfig(n_samples=64))
    assert_rolls_out_exactly(controller, 1)
    target = TRANSPORT.make_plant().target("zero")
    seeds = [100, 101]
    returns = {}
    for name, ctrl in (("mppi", controller), ("zero", build_controller("constant-0", problem=TRANSPORT))):
        returns[name] = run_episodes(ctrl, target, seeds).returns
    assert (returns["mppi"] > returns["zero"]).all()


def test_a_moving_target_is_the_closed_loop_its_docstring_states():
    """track:K: U_k = clip(K_bs . u_k + s(t_{k+1}), -20, 20) from u0 = 0, each frame the exact step
    of the last; a member depends on K alone; a malformed spec names the form."""
    from pdejepa.problems.transport1d import solver as tp
    from pdejepa.problems.transport1d.targets import track_pulses

    plant = TRANSPORT.make_plant()
    target = plant.target("track:3")
    b, pulses = track_pulses(3)
    t = 0.1 * np.arange(1, 51)
    s = b + sum(c * np.exp(-0.5 * ((t - mu) / w) ** 2) for c, mu, w in pulses)  # the formula, again
    u = target.fields[..., 0]
    assert (u[0] == 0).all() and target.actions.shape == (50,) and u.shape == (51, 100)
    np.testing.assert_allclose(target.actions, np.clip(u[:-1] @ tp.backstepping_gain() + s, -20, 20), atol=1e-5)
    for k in range(50):
        np.testing.assert_allclose(u[k + 1], tp.solver().step(u[k], target.actions[k], k), atol=1e-12)
    assert 2 <= len(pulses) <= 4 and all(2 <= abs(c) <= 6 and 1.5 <= mu <= 4.5 for c, mu, _ in pulses)
    np.testing.assert_array_equal(plant.target("track:003").fields, target.fields)
    assert not np.array_equal(plant.target("track:4").fields, target.fields)
    for bad in ("track:", "track:x", "track:-1", "tracking"):
        with pytest.raises(ValueError, match="track:K"):
            plant.target(bad)


def test_true_model_mppi_tracks_a_moving_target_step_by_step_and_beats_replay():
    """A tracking point's goal at step t is the target's frames t+1..t+H (the last one held);
    on the unstable plant the open-loop replay of the schedule drifts away, MPPI does not."""
    target = TRANSPORT.make_plant().target("track:0")
    mppi = MPPIConfig(n_samples=64)
    ctrl = build_controller("true-mppi", problem=TRANSPORT, mppi=mppi, point=exact_point("transport1d", "track-field"))
    ctrl.reset(target, 2)
    goal = ctrl._goal(45)
    flat = target.fields[..., 0]
    h = TRANSPORT.true_model_horizon
    np.testing.assert_array_equal(goal.fields.numpy(), flat[np.minimum(np.arange(46, 46 + h), 50)])
    fixed = build_controller("true-mppi", problem=TRANSPORT, mppi=mppi)
    fixed.reset(target, 2)
    np.testing.assert_array_equal(fixed._goal(3).fields.numpy(), flat[-1])
    rmse = {}
    for name, c in (("mppi", ctrl), ("replay", build_controller("replay", problem=TRANSPORT))):
        fields = run_episodes(c, target, [100, 101]).fields
        rmse[name] = np.sqrt(((fields[:, -12:, :, 0] - flat[-12:]) ** 2).mean(axis=(1, 2)))
    assert (rmse["mppi"] < 2).all() and (rmse["replay"] > 20).all()


def test_true_model_mppi_at_stride_2_holds_each_planned_value_two_control_steps():
    """As a stride-2 world model plans: the rollout reads the exact state after each held pair,
    and the runner executes each planned value for two control steps."""
    from pdejepa.eval.true_model import TrueModelMPPI

    ctrl = TrueModelMPPI(TRANSPORT, MPPIConfig(n_samples=16), point=exact_point("transport1d"), stride=2)
    assert_rolls_out_exactly(ctrl, 2)
    actions = run_episodes(ctrl, TRANSPORT.make_plant().target("zero"), [100, 101]).actions  # (B, steps)
    np.testing.assert_array_equal(actions[:, 0::2], actions[:, 1::2])
    assert not np.allclose(actions[:, 0], actions[:, 2])
    with pytest.raises(ValueError, match="stride must be >= 1"):
        TrueModelMPPI(TRANSPORT, point=exact_point("transport1d"), stride=0)


def test_true_model_mppis_goal_window_is_the_latent_controllers():
    """A tracking point's goal window reaches the true-model baseline too: the same goals, from
    the target's exact frames."""
    from pdejepa.eval.true_model import TrueModelMPPI

    target = TRANSPORT.make_plant().target("track:3")
    point = adjust_point(exact_point("transport1d", "track-field"), goal_window=True)
    ctrl = TrueModelMPPI(TRANSPORT, MPPIConfig(n_samples=8), point=point, stride=2)
    ctrl.reset(target, 1)
    frames = torch.tensor(target.fields, dtype=torch.float64).flatten(1)
    h = np.arange(1, ctrl.mppi.horizon + 1)
    idx = np.minimum(6 + 2 * h, len(frames) - 1)
    torch.testing.assert_close(ctrl._goal(6).fields, (frames[idx - 1] + frames[idx]) / 2)
    assert not torch.allclose(ctrl._goal(6).fields, frames[idx])


def test_true_model_mppi_refines_each_episodes_first_plan_first_iterations_times():
    """Candidates are rolled out once per MPPI iteration: first_iterations times at the first act
    after each reset (the cold plan), R times at every later act."""
    from pdejepa.eval.true_model import TrueModelMPPI

    ctrl = TrueModelMPPI(TRANSPORT, MPPIConfig(n_samples=8), stride=2,
                         point=adjust_point(exact_point("transport1d"), iterations=2, first_iterations=5))
    calls = []
    rollout = ctrl.plant.candidate_rollout
    ctrl.plant.candidate_rollout = lambda *args: calls.append(1) or rollout(*args)
    run_episodes(ctrl, TRANSPORT.make_plant().target("zero"), [100])
    per_plan = len(TRANSPORT.make_plant().target("zero").fields) // 2  # the episode's plans, one per held pair
    assert len(calls) == 5 + 2 * (per_plan - 1)
    calls.clear()
    run_episodes(ctrl, TRANSPORT.make_plant().target("zero"), [101])  # reset: cold again
    assert len(calls) == 5 + 2 * (per_plan - 1)


def test_the_field_and_l2_stabilisation_costs_are_one_cost_on_exact_states():
    """stabilise-field's field:10 (10 sum u^2 / nx) is stabilise-l2's l2:0.1 (0.1 ||u||^2) when the
    readouts are exact: true-model MPPI plans the same actions with either."""
    target = TRANSPORT.make_plant().target("zero")
    actions = {}
    for name in ("stabilise-l2", "stabilise-field"):
        ctrl = build_controller("true-mppi", problem=TRANSPORT, mppi=MPPIConfig(n_samples=32),
                                point=exact_point("transport1d", name))
        actions[name] = run_episodes(ctrl, target, [100, 101]).actions
    np.testing.assert_allclose(actions["stabilise-field"], actions["stabilise-l2"], rtol=1e-9, atol=1e-9)


def test_the_optimal_schedule_plays_the_reward_it_found_and_beats_its_backstepping_start():
    import dataclasses

    from pdejepa.eval.optimal import OptimalSchedule
    from pdejepa.problems.transport1d import solver as tp

    seeds = [100, 101]
    ctrl = OptimalSchedule(dataclasses.replace(TRANSPORT, optimal=dataclasses.replace(TRANSPORT.optimal, lr=0.2)), 100)
    ep = run_episodes(ctrl, TRANSPORT.make_plant().target("zero"), seeds)
    np.testing.assert_allclose(ep.returns, ctrl.expected, rtol=1e-12)  # the runner's reward is the optimiser's
    start = tp.rollout(tp.gym_initial_states(seeds), tp.backstepping_policy()).returns
    assert (ep.returns > start + 1).all() and (np.abs(ep.actions) <= 20).all()
    with pytest.raises(ValueError, match="iterations >= 1"):
        OptimalSchedule(TRANSPORT, 0)


def test_point_names_true_mppis_point_and_only_its(capsys, tmp_path):
    base = ["evaluate", "--problem", "transport1d", "--seeds", "0", "--out", str(tmp_path / "x"), "--no-plots"]
    assert main(base + ["--controller", "true-mppi", "--point", "nope"]) == 2
    assert "--point 'nope' is not one of transport1d's operating points" in capsys.readouterr().err
    assert main(base + ["--controller", "backstepping", "--point", "track-field"]) == 2
    assert "--point names the operating point of true-mppi" in capsys.readouterr().err


def test_the_steady_state_is_the_schemes_fixed_point_and_the_continuous_formula():
    from pdejepa.problems.transport1d import solver as tp

    m, e = tp.substep_map()
    s = tp.steady_state()
    np.testing.assert_allclose(m @ s + e, s, atol=1e-13)  # held by U = 1, substep after substep
    x = np.linspace(0, 1, s.size)
    beta = tp.gym_beta().astype(np.float64)
    tail = np.array([np.trapezoid(beta[i:], x[i:]) for i in range(s.size)])  # int_x^1 beta
    np.testing.assert_allclose(s, 1 + tail / (1 - tail[0]), atol=0.04)  # u_ss(x) / U, to the grid's error
    assert tp.equilibrium_action(2.0) * s.mean() == pytest.approx(2.0)


def test_a_cavity_cost_on_the_transport_model_is_refused_before_its_readouts_are_sought(capsys, tmp_path):
    from pdejepa.checkpoint import COMMITTED

    assert main(["evaluate", "--problem", "transport1d", "--controller", "latent-mppi", "--cost", "ke:1",
                 "--checkpoint", str(COMMITTED / "transport-cpu"), "--out", str(tmp_path / "x")]) == 2
    assert "the cost term 'ke' of 'ke:1' is ns2d's, not transport1d's" in capsys.readouterr().err


def test_a_policy_of_one_problem_is_refused_for_the_other():
    from pdejepa.checkpoint import COMMITTED

    with pytest.raises(ValueError, match="is a policy of transport1d, not of ns2d"):
        build_controller("ppo", str(COMMITTED / "transport-ppo"), problem="ns2d")


def test_without_the_rl_extra_rl_commands_say_what_to_install(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    assert main(["rl", "train", "--algo", "ppo", "--timesteps", "10", "--out", str(tmp_path / "p")]) == 2
    assert "pip install -e '.[rl]'" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


def test_the_setpoint_integrator_moves_each_episodes_setpoint_by_the_measured_error():
    from pdejepa.plan.operating_point import SetpointIntegrator

    point = adjust_point(operating_points("transport1d")["mean-regulate"], integral=0.25)
    integ = SetpointIntegrator.of(point, TRANSPORT, 2)
    frames = [np.full((2, 100, 1), 1.0) * np.array([1.5, 2.4])[:, None, None] + k for k in (0.0, 0.1)]
    for f in frames:
        integ.update(f)
    expected = 2.0 + 0.25 * sum(2.0 - f[:, :, 0].mean(axis=1) for f in frames)  # plain sum of the errors
    goal = integ.goal(torch.float64, "cpu")
    assert goal.shape == (2, 1, 1)
    np.testing.assert_allclose(goal.reshape(-1).numpy(), expected)
    assert SetpointIntegrator.of(operating_points("transport1d")["mean-regulate"], TRANSPORT, 2) is None
    with pytest.raises(ValueError, match="give the point a setpoint"):
        OperatingPoint("field:1", fixed=True, integral=0.1)
    with pytest.raises(ValueError, match="finite number > 0"):
        adjust_point(operating_points("transport1d")["mean-regulate"], integral=-1.0)


def test_the_setpoint_integrator_reads_hidden_points_filled_not_as_the_sensors_zeros():
    """A measurement whose hidden points a sensor zeroed reads a mean 30 % low; the integrator
    reads the observed points' fill, so a state at the setpoint moves nothing (it settled the
    loop 1 / (1 - 0.3) - 1 = 43 % above the setpoint)."""
    from pdejepa.corruption import Corruption, Sensor
    from pdejepa.plan.operating_point import SetpointIntegrator

    point = adjust_point(operating_points("transport1d")["mean-regulate"], integral=0.25)
    state = np.full((2, 1, 100, 1), point.setpoint)  # (B, t+1, *state_shape): at the setpoint
    measurement, mask = Sensor(Corruption(missing=0.3), [0, 1], state.shape[2:]).measure(state)
    assert measurement[..., 0].mean() < 0.75 * point.setpoint  # the zeros the sensor left
    for with_mask in (True, False):
        integ = SetpointIntegrator.of(point, TRANSPORT, 2)
        integ.update(measurement, mask if with_mask else None)
        moved = integ.goal(torch.float64, "cpu").reshape(-1).numpy() - point.setpoint
        if with_mask:
            np.testing.assert_allclose(moved, 0.0, atol=1e-12)
        else:
            assert (moved > 0.1).all()


def test_integral_action_removes_the_offset_of_a_biased_model():
    # a static plant y = a and a model that believes y = a + 0.3: MPPI on the model settles 0.3 below
    # the setpoint; with the integrator the measured y reaches it (the real solver, cost and integrator)
    from pdejepa.plan.mppi import initial_plan, solve
    from pdejepa.plan.operating_point import SetpointIntegrator

    readouts = Readouts(probes={"mean": lambda z: z[..., 0]})
    final = {}
    for k in (None, 0.5):
        point = OperatingPoint("mean:1", temperature=0.01, fixed=True, setpoint=1.0, integral=k)
        mppi = point.solver(MPPIConfig(n_samples=128, horizon=3, sigma=0.3, a_min=-5, a_max=5, a_init=0.0))
        integ = SetpointIntegrator(point, lambda m: m[:, 0], 3) if k else None
        plan, gen, y = initial_plan(3, mppi, dtype=torch.float64), torch.Generator().manual_seed(0), None
        for _ in range(40):
            value = integ.goal(torch.float64, "cpu") if k else torch.tensor(1.0, dtype=torch.float64)
            cost = point.objective.bind(Goal(values={"mean": value}), readouts, 1, TRANSPORT)
            result = solve(lambda a: (a + 0.3)[..., None], cost, plan, mppi, gen)
            plan, y = result.warm_start, result.action.numpy()  # the plant: y = a
            if integ:
                integ.update(y[:, None])
        final[k] = np.abs(y - 1.0)
    assert (np.abs(final[None] - 0.3) < 0.05).all() and (final[0.5] < 0.03).all(), final


def test_integral_needs_a_latent_mppi_point_with_a_setpoint(capsys, tmp_path):
    base = ["evaluate", "--problem", "transport1d", "--seeds", "0", "--out", str(tmp_path / "x"), "--no-plots",
            "--integral", "0.3"]
    assert main(base + ["--controller", "backstepping"]) == 2
    assert "the option --integral applies to latent-MPPI controllers, not backstepping" in capsys.readouterr().err
    assert main(base + ["--controller", "true-mppi", "--point", "stabilise-field"]) == 2
    assert "integral action moves a setpoint" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
