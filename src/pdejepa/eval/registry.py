"""Controllers by name: the baselines (no checkpoint needed) and the latent-MPPI operating points."""

from __future__ import annotations

from pathlib import Path

from pdejepa.eval.controllers import ConstantController, Controller, ReplayController
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.eval.optimal import OptimalConfig, OptimalController
from pdejepa.eval.true_model import TrueModelMPPI
from pdejepa.plan.costs import GENERIC, OPERATING_POINTS, POINTS, OperatingPoint, Readouts, adjust_point
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.probe import LinearProbe
from pdejepa.problems import DEFAULT, Problem, get_problem

RL = ("ppo", "sac", "rl")  # a trained policy; "rl": whichever algorithm the policy's JSON names
BASELINES = ("constant-2.5", "constant-2.0", "replay", "true-mppi", "optimal") + RL
CONTROLLERS = BASELINES + tuple(OPERATING_POINTS) + (GENERIC,)
# Per problem, the controllers evaluation knows (constant-X for any X in the problem's box).
PROBLEM_CONTROLLERS = {"ns2d": CONTROLLERS,
                       "transport1d": ("backstepping", "constant-0", "replay", "true-mppi", "optimal") + RL
                       + tuple(POINTS["transport1d"]) + (GENERIC,)}
# The operating point whose cost the transport PDE's true-model MPPI optimises by default
# (the JEPA controller's cost on the exact plant; --cost replaces it).
EXACT_POINT = {"transport1d": "stabilise-l2"}
# Its horizon in the plant's 0.1 s control steps (tuned on seeds 100..109 from 8 to 40,
# docs/transport_control.md; 12 until 2026-12-18): the latent points' horizons count the world
# model's latent steps, which may span several control steps.
EXACT_HORIZON = {"transport1d": 18}


def exact_point(problem: str, name: str | None = None) -> OperatingPoint:
    """The operating point ``name`` (default the problem's EXACT_POINT) as true-model MPPI
    plans it: the same cost, temperature, sigma and samples, over EXACT_HORIZON control steps."""
    points = POINTS[problem]
    name = name or EXACT_POINT[problem]
    if name not in points:
        raise ValueError(f"--point {name!r} is not one of {problem}'s operating points: {', '.join(points)}")
    return adjust_point(points[name], horizon=EXACT_HORIZON[problem])


def load_model(checkpoint: str | Path):
    """(frozen WorldModel, its checkpoint directory) from a checkpoint or training-run path."""
    from pdejepa.model import WorldModel
    from pdejepa.model.world_model import resolve_checkpoint

    ckpt = resolve_checkpoint(checkpoint)
    if not ckpt.exists():
        raise FileNotFoundError(f"no checkpoint at {checkpoint}")
    return WorldModel.load(ckpt), ckpt


def load_readouts(ckpt: Path, model, point: OperatingPoint, variant: str = "clean") -> Readouts:
    """The readouts ``point``'s cost reads (the field readout, scalar probes), in ``variant``
    (clean or robust), with a JSON record of each fit."""
    probes, record, field = {}, {}, None
    for name in sorted(point.objective.needs("readout")):
        probe = LinearProbe.load(ckpt, name, model.checkpoint_id, model.config.latent_dim, variant)
        record[name] = {"variant": variant, "corruption": probe.info.corruption, "per_step": probe.info.per_step,
                        "r2_test": probe.info.r2_test, "ridge": probe.info.ridge}
        if name == "field":
            field = probe
        else:
            probes[name] = probe
    shape = tuple(field.info.out_shape) if field is not None else model.config.state_shape
    return Readouts(field, shape, probes, record)


def build_controller(name: str, checkpoint: str | None = None, seed: int = 0, precision: str = "auto",
                     mppi: MPPIConfig = MPPIConfig(), optimal: OptimalConfig = OptimalConfig(),
                     point: OperatingPoint | None = None, readout: str = "clean",
                     problem: str | Problem = DEFAULT) -> Controller:
    """A controller of ``problem`` by name. ``constant-X`` accepts any X in the problem's action
    box; latent-MPPI points load the checkpoint and the readouts their cost reads (``readout``:
    the clean or robust ones); ``point`` replaces the named operating point (see
    :func:`pdejepa.plan.costs.adjust_point`); ``latent-mppi`` needs one."""
    problem = get_problem(problem)
    if name.startswith("constant-"):
        try:
            value = float(name[len("constant-"):])
        except ValueError:
            raise ValueError(f"bad constant controller {name!r}; e.g. constant-{problem.a_ref:g}") from None
        return ConstantController(value, problem)
    known = PROBLEM_CONTROLLERS[problem.name]
    if name not in known:
        raise ValueError(f"unknown controller {name!r} for {problem.name}; known: {', '.join(known)} (or constant-X)")
    if name == "backstepping":
        from pdejepa.eval.backstepping import BacksteppingController

        return BacksteppingController()
    if name in RL:
        from pdejepa.eval.rl import PolicyController

        if checkpoint is None:
            raise ValueError(f"controller {name} needs its trained policy: pass --policy DIR (`pdejepa rl train`)")
        controller = PolicyController(checkpoint)
        if name != "rl" and controller.name != name:
            raise ValueError(f"{checkpoint} holds a {controller.name} policy, not {name}")
        if controller.problem.name != problem.name:
            raise ValueError(f"{checkpoint} is a policy of {controller.problem.name}, not of {problem.name} "
                             f"(pass --problem {controller.problem.name})")
        return controller
    if name == "replay":
        return ReplayController(problem)
    if name == "true-mppi" and problem.name in EXACT_POINT:
        from pdejepa.eval.exact_mppi import ExactMPPI

        return ExactMPPI(point or exact_point(problem.name), mppi, seed)
    if name == "true-mppi":
        return TrueModelMPPI(mppi, seed=seed)
    if name == "optimal" and problem.name == "transport1d":
        from pdejepa.eval.transport_optimal import TransportOptimal, TransportOptimalConfig

        return TransportOptimal(TransportOptimalConfig(iterations=optimal.iterations))
    if name == "optimal":
        return OptimalController(optimal)
    if name == GENERIC and point is None:
        raise ValueError(f"controller {GENERIC} needs its cost: pass --cost, e.g. --cost \"field:1 + action:0.05\"")
    if checkpoint is None:
        raise ValueError(f"controller {name} plans with a world model: pass --checkpoint")
    model, ckpt = load_model(checkpoint)
    if model.config.problem != problem.name:
        raise ValueError(f"{checkpoint} is a {model.config.problem} world model; this evaluation is of {problem.name} "
                         f"(pass --problem {model.config.problem})")
    point = point or POINTS[problem.name][name]
    point.objective.check_problem(problem)  # before its readouts are looked for
    return LatentMPPIController(model, point, name, load_readouts(ckpt, model, point, readout), mppi, seed, precision)
