"""The latent-MPPI controller's bookkeeping: history, once-per-episode target encoding, goal
times, determinism."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

import pdejepa

from pdejepa.problems.ns2d.targets import load_target
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.model import MODEL_PRESETS, WorldModel
from pdejepa.plan.costs import Readouts
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import operating_points, adjust_point
from pdejepa.plan.probe import LinearProbe, ProbeInfo

TARGET = load_target("linear")

OPERATING_POINTS = operating_points("ns2d")


class SpyModel(WorldModel):
    def __init__(self):
        torch.manual_seed(0)
        super().__init__(MODEL_PRESETS["tiny"])
        self.eval()
        self.encoded, self.histories = [], []

    def encode(self, fields, mask=None):
        self.encoded.append(tuple(fields.shape))
        return super().encode(fields, mask)

    def pad_history(self, z_seen, a_seen):
        self.histories.append((z_seen.clone(), a_seen.clone()))
        return super().pad_history(z_seen, a_seen)


def ke_readouts(probe):
    return Readouts(probes={"ke": probe})


def controller(name="latent-reward", model=None, seed=0):
    model = model or SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    return LatentMPPIController(model, OPERATING_POINTS[name], name, ke_readouts(probe), mppi=MPPIConfig(n_samples=32),
                                seed=seed, precision="fp32")  # the same arithmetic on every machine


def run(ctrl, n_steps=6, b=2):
    ctrl.reset(TARGET, b)
    rng = np.random.default_rng(0)
    meas = [rng.normal(size=(b, 21, 21, 2)) for _ in range(n_steps)]
    acts = [ctrl.act(m, 2 * i) for i, m in enumerate(meas)]
    return meas, acts


def test_acting_before_a_reset_or_on_a_non_finite_measurement_is_a_clear_error():
    """No AttributeError before reset and no NaN actions from a NaN measurement; a refused
    measurement changes nothing (the next act is a fresh controller's first)."""
    ctrl, fresh = controller(), controller()
    meas = np.random.default_rng(0).normal(size=(2, 21, 21, 2))
    with pytest.raises(RuntimeError, match="call reset"):
        ctrl.act(meas, 0)
    ctrl.reset(TARGET, 2)
    fresh.reset(TARGET, 2)
    for bad in (np.nan, np.inf):
        broken = meas.copy()
        broken[1, 3, 4, 0] = bad
        with pytest.raises(ValueError, match="NaN or infinite"):
            ctrl.act(broken, 0)
    np.testing.assert_array_equal(ctrl.act(meas, 0), fresh.act(meas, 0))
    # a NaN where the mask says nothing was measured is never read: the same action as a 0 there
    masked, nan_masked = controller(), controller()
    masked.reset(TARGET, 2)
    nan_masked.reset(TARGET, 2)
    mask = np.ones((2, 21, 21))
    mask[1, 3, 4] = 0
    zeroed, unmeasured = meas.copy(), meas.copy()
    zeroed[1, 3, 4], unmeasured[1, 3, 4] = 0.0, np.nan
    np.testing.assert_array_equal(nan_masked.act(unmeasured, 0, mask), masked.act(zeroed, 0, mask))
    with pytest.raises(ValueError, match="NaN or infinite values at observed points"):
        nan_masked.act(unmeasured, 2, np.ones((2, 21, 21)))


def test_history_holds_the_last_k_measurements_and_executed_actions():
    ctrl = controller()
    meas, acts = run(ctrl)
    model = ctrl.model
    z_seen, a_seen = model.histories[-1]
    with torch.inference_mode():
        expected = torch.stack([WorldModel.encode(model, torch.tensor(m, dtype=torch.float32)) for m in meas[-4:]], 1)
    torch.testing.assert_close(z_seen, expected)
    np.testing.assert_allclose(a_seen.numpy(), np.stack(acts[-4:-1], 1), rtol=1e-6)
    assert [h[0].shape[1] for h in model.histories] == [1, 2, 3, 4, 4, 4]  # padded by the model at the start


def test_target_is_encoded_once_per_episode_and_goals_are_two_native_steps_apart():
    ctrl = controller()
    run(ctrl, n_steps=2)
    assert ctrl.model.encoded.count((200, 21, 21, 2)) == 1 and len(ctrl.model.encoded) == 3
    with torch.inference_mode():
        z_star = WorldModel.encode(ctrl.model, torch.tensor(TARGET.fields, dtype=torch.float32))
    torch.testing.assert_close(ctrl._goal(10).latents, z_star[[12, 14, 16, 18, 20]])
    torch.testing.assert_close(ctrl._goal(196).latents, z_star[[198, 199, 199, 199, 199]])


def test_observable_goals_and_the_setpoint():
    ctrl = controller("ke-reward")
    ctrl.reset(TARGET, 1)
    ke = (TARGET.fields ** 2).sum(axis=(1, 2, 3)) / (2 * 21 * 21)
    np.testing.assert_allclose(ctrl._goal(0).values["ke"].numpy(), ke[[2, 4, 6, 8, 10]], rtol=1e-6)
    reg = controller("ke-regulate")
    reg.reset(TARGET, 1)
    assert reg._goal(40).values["ke"].item() == pytest.approx(0.232)


def test_a_goal_window_scores_each_step_against_the_mean_of_the_frames_its_action_is_held():
    """With goal_window, the field and observable goals of rollout step h at control step t are
    the target's means over native frames t + 2h - 1 and t + 2h (the last frame repeated past the
    end); the latent goal stays the frame's. Without it, the frames themselves."""
    from pdejepa.plan.operating_point import OperatingPoint

    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    readouts = Readouts(field=lambda z: z, field_shape=(21, 21, 2), probes={"ke": probe})
    flat = TARGET.fields.reshape(200, -1)
    ke = (TARGET.fields ** 2).sum(axis=(1, 2, 3)) / (2 * 21 * 21)
    with torch.inference_mode():
        z_star = WorldModel.encode(model, torch.tensor(TARGET.fields, dtype=torch.float32))
    for window in (False, True):
        point = OperatingPoint("field:1 + ke:1 + latent:1", goal_window=window)
        ctrl = LatentMPPIController(model, point, "x", readouts, mppi=MPPIConfig(n_samples=8), precision="fp32")
        ctrl.reset(TARGET, 1)
        for t in (10, 196):
            ends = np.minimum(t + 2 * np.arange(1, 6), 199)
            starts = ends - 1 if window else ends
            goal = ctrl._goal(t)
            np.testing.assert_allclose(goal.fields.numpy(), (flat[starts] + flat[ends]) / 2, rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(goal.values["ke"].numpy(), (ke[starts] + ke[ends]) / 2, rtol=1e-5)
            torch.testing.assert_close(goal.latents, z_star[ends])


def test_integral_action_moves_each_episodes_setpoint_by_the_measured_ke_error():
    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    point = adjust_point(OPERATING_POINTS["ke-regulate"], integral=0.5)
    ctrl = LatentMPPIController(model, point, "ke-regulate", ke_readouts(probe), mppi=MPPIConfig(n_samples=32),
                                precision="fp32")
    meas, _ = run(ctrl, n_steps=3)
    ke = [(m ** 2).sum(axis=(1, 2, 3)) / (2 * 21 * 21) for m in meas]  # the cavity's KE, plainly
    expected = 0.232 + 0.5 * sum(0.232 - k for k in ke)
    np.testing.assert_allclose(ctrl._goal(4).values["ke"].reshape(-1).numpy(), expected, rtol=1e-5)


def test_deterministic_under_a_seed_and_observable_costs_need_a_probe():
    a1, a2, a3 = (run(controller(seed=s))[1] for s in (5, 5, 6))
    np.testing.assert_array_equal(np.stack(a1), np.stack(a2))
    assert not np.array_equal(np.stack(a1), np.stack(a3))
    with pytest.raises(ValueError, match=r"needs the readouts \['ke'\]"):
        LatentMPPIController(SpyModel(), OPERATING_POINTS["ke-reward"], "ke-reward")
    with pytest.raises(ValueError, match=r"needs the readouts \['field'\]"):
        LatentMPPIController(SpyModel(), OPERATING_POINTS["field-reward"], "field-reward")


def test_only_each_episodes_first_plan_runs_first_iterations(monkeypatch):
    """The first act after a reset plans from a_init (no warm start): first_iterations
    iterations there, R at every later act; the batch's one-iteration thread trial aside."""
    import pdejepa.eval.latent as latent

    seen, real = [], latent.solve
    monkeypatch.setattr(latent, "solve", lambda r, c, plan, config, g=None, *more: seen.append(config.iterations)
                        or real(r, c, plan, config, g, *more))
    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    ctrl = LatentMPPIController(model, OPERATING_POINTS["latent-reward"], "latent-reward", ke_readouts(probe),
                                mppi=MPPIConfig(n_samples=32, first_iterations=7), precision="fp32")
    run(ctrl, n_steps=3)
    run(ctrl, n_steps=2)
    r = MPPIConfig.iterations  # 3; the thread trial's solves are the one-iteration ones
    assert [n for n in seen if n != 1] == [7, r, r, 7, r]


def test_a_per_step_probe_must_match_the_planner_horizon():
    """A probe fitted per step for H = 3 is refused at H = 5; at H = 3 it is the cost the planner
    follows, each step with its own weights."""
    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(3, d) / d, torch.zeros(3), ProbeInfo("ke", "x", [0.0] * 3, 0.0, per_step=True))
    with pytest.raises(ValueError, match="fitted per step for H = 3"):
        LatentMPPIController(model, OPERATING_POINTS["ke-reward"], "ke-reward", ke_readouts(probe),
                             mppi=MPPIConfig(horizon=5))
    torch.manual_seed(0)
    model = WorldModel(MODEL_PRESETS["tiny"]).eval()
    probe = LinearProbe(torch.randn(3, d), torch.zeros(3), ProbeInfo("ke", "x", [0.0] * 3, 0.0, per_step=True))
    low, high = (_plan_to_the_reading_of(goal, model, probe, horizon=3) for goal in (0.5, 3.5))
    _assert_follows_its_cost(low, high)
    assert (low[2] < 2.0).all() and (high[2] > 2.0).all(), (low[2], high[2])


def _executed_plan_cost(ctrl, t):
    """The controller's own cost of the plan it executed at control step t (rebuilt from the
    executed action and the shifted warm start), against the cost of the nominal plan it started from."""
    model = ctrl.model
    z_hist, a_hist = model.pad_history(ctrl.z_seen, ctrl.a_seen)
    plan = torch.cat((ctrl.last_action[:, None], ctrl.plan[:, :-1]), dim=1)[:, None]  # (B, 1, H)
    nominal = torch.full_like(plan, ctrl.mppi.a_init)
    rollout = model.candidate_rollout(z_hist, a_hist)
    cost = ctrl._cost(t)
    return cost(rollout(plan), plan), cost(rollout(nominal), nominal)


def _plan_to_the_reading_of(goal_action, model, probe, horizon=5, precision="fp32"):
    """Regulate ``probe``'s reading at the last of ``horizon`` rollout steps to the value the
    model predicts under the constant action ``goal_action``, from one measurement in two
    episodes: the executed plan's cost, the nominal plan's, and the executed actions."""
    fields = torch.tensor(TARGET.fields[20:21], dtype=torch.float32).expand(2, -1, -1, -1)
    with torch.no_grad():
        z = model.encode(fields)[:, None]
        z_hist, a_hist = model.pad_history(z, torch.zeros(2, 0))
        reach = probe(model.rollout(z_hist, a_hist, torch.full((2, horizon), goal_action)))[:, -1]
    point = adjust_point(OPERATING_POINTS["ke-regulate"], cost=f"ke:100@{horizon}", setpoint=float(reach[0]))
    ctrl = LatentMPPIController(model, point, "ke-regulate", ke_readouts(probe),
                                mppi=MPPIConfig(n_samples=256, horizon=horizon), precision=precision)
    ctrl.reset(TARGET, 2)
    action = ctrl.act(fields.numpy(), 0)
    planned, nominal = _executed_plan_cost(ctrl, 0)
    return planned, nominal, action


def _assert_follows_its_cost(low, high):
    """``_plan_to_the_reading_of`` for a low and a high goal action: each executed plan costs
    under half the nominal plan's, and the two goals are reached by different actions. A
    planner that ignored its cost (uniform weights: the plan moves only by its samples' mean
    noise, a few hundredths) keeps 0.8 to 1.1 of the nominal's cost here and, its samples drawn
    from the same seed, plays the same actions for both goals."""
    for planned, nominal, _ in (low, high):
        assert (planned < 0.5 * nominal).all(), (planned, nominal)
    assert (high[2] - low[2] > 0.2).all(), (low[2], high[2])


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("goal_action", [0.5, 3.5])
def test_the_planner_follows_its_cost(goal_action, precision):
    """Regulate a probe reading to the value the model predicts under a constant action: the
    executed plan must cost far less than the nominal plan it started from, and the two goals
    must be reached by different actions. A planner that ignored the cost (uniform weights:
    the plan stays at the nominal one) fails both."""
    torch.manual_seed(0)
    model = WorldModel(MODEL_PRESETS["tiny"]).eval()
    d = model.config.latent_dim
    probe = LinearProbe(torch.randn(d), torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    planned, nominal, action = _plan_to_the_reading_of(goal_action, model, probe, precision=precision)
    assert (planned < 0.2 * nominal).all(), (planned, nominal)
    assert ((action < 2.0) if goal_action < 2 else (action > 2.0)).all(), action


def test_a_history_of_one_latent_plans_in_closed_loop():
    """K = 1 (the config allows it, training handles it): no action history, every step."""
    torch.manual_seed(0)
    model = WorldModel(dataclasses.replace(MODEL_PRESETS["tiny"], history=1)).eval()
    ctrl = controller("latent-reward", model=model)
    _, acts = run(ctrl, n_steps=4)
    assert all(np.isfinite(a).all() and a.shape == (2,) for a in acts)
    assert ctrl.a_seen.shape == (2, 0) and ctrl.z_seen.shape[1] == 1
    probe = LinearProbe(torch.randn(model.config.latent_dim), torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    _assert_follows_its_cost(*(_plan_to_the_reading_of(goal, model, probe) for goal in (0.5, 3.5)))
    z, a = torch.randn(3, 1, model.config.latent_dim), torch.rand(3, 4, 5) * 4
    fast = model.candidate_rollout(z, torch.zeros(3, 0))(a)
    plain = model.rollout(z.repeat_interleave(4, 0), torch.zeros(12, 0), a.reshape(12, 5)).reshape(fast.shape)
    torch.testing.assert_close(fast, plain, rtol=1e-5, atol=1e-5)


def test_the_committed_checkpoint_and_its_probe_load_and_plan_a_step():
    from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
    from pdejepa.eval.registry import build_controller

    for name in ("ke-tracking", "latent-tracking"):
        ctrl = build_controller(name, str(DEFAULT_CHECKPOINT), mppi=MPPIConfig(n_samples=64), precision="fp32")
        assert ctrl.model.checkpoint_id and ctrl.model.config.latent_dim == 256
        ctrl.reset(TARGET, 1)
        a = ctrl.act(TARGET.fields[None, 0], 0)
        assert a.shape == (1,) and 0.0 <= a[0] <= 4.0


def test_readouts_of_another_checkpoint_or_state_shape_are_refused():
    """Readouts fitted on another checkpoint planned silently with the wrong costs (a transport
    model with another model's probes scored 0 where its own scored 180): refused by the probes'
    checkpoint id, and a field readout of another state shape by its shape."""
    from pdejepa.eval.registry import load_model
    from pdejepa.plan.operating_point import operating_points
    from pdejepa.plan.probe import load_readouts

    point = adjust_point(operating_points("transport1d")["stabilise-field"], horizon=10)  # the readouts' H
    committed = Path(pdejepa.__file__).parent / "checkpoints"
    model, ckpt = load_model(committed / "transport-branch-cpu")
    other, other_ckpt = load_model(committed / "transport-cpu-refit")
    assert model.checkpoint_id != other.checkpoint_id
    own = load_readouts(ckpt, model, point)
    LatentMPPIController(model, point, "stabilise-field", own)  # its own: accepted
    with pytest.raises(ValueError, match="fitted on checkpoint .* not on this model's"):
        LatentMPPIController(model, point, "stabilise-field", load_readouts(other_ckpt, other, point))
    reshaped = Readouts(own.field, (50, 2), own.probes, own.record)
    with pytest.raises(ValueError, match=r"reads fields of shape \(50, 2\), not this model's states \(100, 1\)"):
        LatentMPPIController(model, point, "stabilise-field", reshaped)


def test_auto_precision_follows_the_cpu_flags(monkeypatch):
    from pdejepa.eval import latent

    cpu = torch.device("cpu")
    for amx, expected in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(latent, "cpu_has_amx_bf16", lambda: amx)
        assert latent.resolve_precision("auto", cpu) == expected
        assert controller_with_precision("auto").precision == expected
    assert latent.resolve_precision("fp32", cpu) == "fp32" and latent.resolve_precision("bf16", cpu) == "bf16"
    with pytest.raises(ValueError, match="precision must be one of"):
        controller_with_precision("fp16")


def controller_with_precision(precision):
    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    return LatentMPPIController(model, OPERATING_POINTS["ke-reward"], "ke-reward", ke_readouts(probe), precision=precision)


@pytest.mark.parametrize("precision, solver, episodes, samples", [("fp32", "mppi", 10, 512), ("bf16", "mppi", 2, 128),
                                                                  ("fp32", "icem", 2, 512)])
def test_planning_threads_do_not_change_the_actions(precision, solver, episodes, samples):
    """The controller plans with one thread or the process's count, whichever its first step
    timed faster; the actions must be the same either way (committed checkpoint, KE probe, the
    paper's sampler on the quickstart's ten episodes (bf16, slow without AMX: two episodes of 128
    candidates), icem on two, two steps; each count forced,
    so both are exercised whatever the timing says). Ten episodes caught the encoder: its kernels
    split sums by thread count, so it encodes on one. (icem's 72 candidates x 10 episodes is a GEMM
    whose BLAS split depends on the thread count: docs/planning.md.)"""
    from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
    from pdejepa.eval.registry import build_controller
    from pdejepa.plan.operating_point import SOLVERS
    from pdejepa.threads import torch_threads

    actions = {}
    for planning in (1, 2, None):  # None: the controller's own choice
        point = dataclasses.replace(OPERATING_POINTS["ke-tracking"], samples=samples)
        ctrl = build_controller("ke-tracking", str(DEFAULT_CHECKPOINT), precision=precision,
                                point=SOLVERS[solver](point))
        ctrl.reset(TARGET, episodes)
        with torch_threads(2):
            if planning is not None:
                ctrl.plan_threads[(episodes, 2)] = planning
            actions[planning] = [ctrl.act(TARGET.fields[None, 2 * i].repeat(episodes, 0), 2 * i) for i in range(2)]
        assert ctrl.plan_threads[(episodes, 2)] in {1, 2}
    np.testing.assert_array_equal(actions[1], actions[2])
    np.testing.assert_array_equal(actions[None], actions[1])


@pytest.mark.parametrize("refine", ["gradient", "newton"])
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_refinement_steps_lower_the_plans_cost_through_the_committed_model(precision, refine):
    """The same first plan (same seed, same samples) with and without three refinement steps (gradient
    or Gauss-Newton): the refined plan's planning cost is no higher (up to the rollout paths' rounding
    in bf16), the action in the box, and the point's iCEM settings reach the solver."""
    from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
    from pdejepa.model.world_model import WorldModel as WM
    from pdejepa.plan.operating_point import fast_sampler
    from pdejepa.plan.probe import load_readouts

    model = WM.load(DEFAULT_CHECKPOINT)
    icem = fast_sampler(OPERATING_POINTS["ke-tracking"])
    readouts = load_readouts(DEFAULT_CHECKPOINT, model, icem)
    costs = {}
    for steps in (0, 3):
        point = dataclasses.replace(icem, refine_steps=steps, refine=refine)
        ctrl = LatentMPPIController(model, point, "ke-tracking", readouts, precision=precision, score_plans=True)
        assert (ctrl.mppi.n_samples, ctrl.mppi.elites, ctrl.mppi.noise_beta, ctrl.mppi.refine_steps,
                ctrl.mppi.refine) == (64, 8, 2.0, steps, refine)
        ctrl.reset(TARGET, 2)
        a = ctrl.act(TARGET.fields[None, 40].repeat(2, 0), 40)
        assert a.shape == (2,) and (0.0 <= a).all() and (a <= 4.0).all()
        costs[steps] = ctrl.plan_costs[0]
    tol = 1e-4 if precision == "fp32" else 2e-2
    assert (costs[3] <= costs[0] * (1 + tol) + 1e-9).all(), costs
