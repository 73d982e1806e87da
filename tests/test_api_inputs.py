"""The Python API's bad inputs beside the command line's: a hand-edited tuned point, a controller
or target given as something other than its name, each a clear error naming what is wrong."""

import json
import shutil

import numpy as np
import pytest

from pdejepa.checkpoint import COMMITTED
from pdejepa.eval.cli import resolve_target
from pdejepa.eval.registry import build_controller
from pdejepa.eval.tuned import load_tuned, tuned_path
from pdejepa.plan.operating_point import operating_points

POINT = operating_points("reaction_diffusion1d")["stabilise-field"]


@pytest.mark.parametrize("setting, value", [("refine_steps", 1.5), ("iterations", 2.5), ("cost_from", 2.5),
                                            ("horizon", 5.5), ("horizon", True), ("temperature", "0.5")])
def test_a_hand_edited_tuned_point_is_refused_naming_the_file_and_the_setting(tmp_path, setting, value):
    """A tuned file's setting of the wrong type fails as it is loaded, not deep in torch (or as a
    readout that reads "5 rollout steps, not 5.5")."""
    ckpt = tmp_path / "rd"
    shutil.copytree(COMMITTED / "rd-cpu" / "tuned", ckpt / "tuned")
    path = tuned_path(ckpt, "stabilise-field")
    record = json.loads(path.read_text())
    tuned = load_tuned(ckpt, "stabilise-field", record["checkpoint_id"], POINT)
    assert {k: getattr(tuned, k) for k in record["settings"]} == record["settings"]
    record["settings"][setting] = value
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=f"{path}.*the operating point's {setting} "):
        load_tuned(ckpt, "stabilise-field", record["checkpoint_id"], POINT)


@pytest.mark.parametrize("name", [None, 5, ["constant-2"]])
def test_a_controller_is_named_by_a_string(name):
    with pytest.raises(TypeError, match="a controller is named by a string"):
        build_controller(name)


@pytest.mark.parametrize("name, problem", [("constant-2.5", "ns2d"), ("replay", "ns2d"), ("optimal", "ns2d"),
                                           ("backstepping", "transport1d"), ("ppo", "transport1d")])
def test_a_controller_that_plans_no_cost_refuses_an_operating_point(name, problem, tmp_path):
    """build ignored the point of a baseline, whose evaluation then ran every episode and failed
    writing its results (no readouts to record)."""
    from pdejepa.eval.evaluation import Evaluation, run_evaluation
    from pdejepa.plan.operating_point import OperatingPoint

    point = OperatingPoint("field:1", fixed=True)
    with pytest.raises(ValueError, match=f"applies to latent-MPPI controllers and true-mppi; {name} plans with none"):
        build_controller(name, problem=problem, point=point)
    ev = Evaluation(name, resolve_target(None, problem), (0,), problem=problem, point=point)
    with pytest.raises(ValueError, match="applies to latent-MPPI controllers"):
        run_evaluation(ev, tmp_path / "run", plots=False)
    assert not (tmp_path / "run").exists()


def test_a_target_path_may_be_a_path_and_nothing_else_but_a_name(tmp_path):
    schedule = np.linspace(1.0, 3.0, 199)
    np.save(tmp_path / "ramp.npy", schedule)
    by_path, by_name = resolve_target(tmp_path / "ramp.npy"), resolve_target(str(tmp_path / "ramp.npy"))
    np.testing.assert_array_equal(by_path.actions, schedule)
    np.testing.assert_array_equal(by_path.fields, by_name.fields)
    for bad in (5, ["linear"]):
        with pytest.raises(TypeError, match="a target is a name or a path"):
            resolve_target(bad)


@pytest.mark.parametrize("name, problem", [("constant-2.5", "ns2d"), ("replay", "ns2d"), ("true-mppi", "ns2d"),
                                           ("optimal", "ns2d"), ("backstepping", "transport1d"),
                                           ("backstepping", "reaction_diffusion1d")])
def test_every_controller_refuses_to_act_before_a_reset(name, problem):
    from pdejepa.problem import get_problem

    ctrl = build_controller(name, problem=problem)
    frames = np.zeros((1, *get_problem(problem).state_shape))
    with pytest.raises(RuntimeError, match=r"call reset\(target, n_episodes\) before act\(\)"):
        ctrl.act(frames, 0)
    ctrl.reset(resolve_target(None, problem), 1)  # and after it, it acts
    if hasattr(ctrl, "observe_state"):
        return  # (a privileged controller also needs the state first: the runner's)
    assert ctrl.act(frames, 0).shape == (1,)


@pytest.mark.parametrize("name, problem", [("constant-2.5", "ns2d"), ("backstepping", "transport1d")])
def test_reset_and_act_refuse_what_no_episode_is(name, problem):
    """A NaN or ragged target at reset, and at act a step outside the episode or a measurement that
    is not reset's batch of states (the env's unbatched observation, say): each a ValueError."""
    import dataclasses

    from pdejepa.problem import get_problem

    ctrl, target = build_controller(name, problem=problem), resolve_target(None, problem)
    shape = get_problem(problem).state_shape
    for bad, needle in ((dataclasses.replace(target, fields=np.full_like(target.fields, np.nan)), "non-finite"),
                        (dataclasses.replace(target, fields=target.fields[:10]), "frames for"),
                        (target, "n_episodes must be an integer >= 1")):
        with pytest.raises(ValueError, match=needle):
            ctrl.reset(bad, 0 if bad is target else 1)
    ctrl.reset(target, 2)
    frames = np.zeros((2, *shape))
    for t in (-1, target.actions.shape[0], 2.0, True):
        with pytest.raises(ValueError, match="t is the native step"):
            ctrl.act(frames, t)
    for wrong in (np.zeros(shape), np.zeros((1, *shape)), frames.astype(complex)):  # (complex: cast to real)
        with pytest.raises(ValueError, match=r"must be real numbers of shape \(n_episodes, \*state_shape\)"):
            ctrl.act(wrong, 0)
    with pytest.raises(ValueError, match=r"the mask must be \(n_episodes, \*grid\)"):
        ctrl.act(frames, 0, np.ones(shape))
    assert ctrl.act(frames, np.int64(0)).shape == (2,)
    import torch  # a tensor of the caller's autograd graph is read by its values

    assert ctrl.act(torch.zeros((2, *shape), requires_grad=True), 0).shape == (2,)
