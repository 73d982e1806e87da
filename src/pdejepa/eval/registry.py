"""Controllers by name: the baselines every problem has, each problem's own (its ``controllers``
factories: backstepping, true-model MPPI, the optimal schedule), trained RL policies, and the
latent-MPPI operating points (the problem's ``points``, or ``latent-mppi`` with a cost string)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pdejepa.checkpoint import COMMITTED
from pdejepa.eval.controllers import ConstantController, Controller, ReplayController
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.eval.optimal import OptimalSchedule
from pdejepa.eval.true_model import TrueModelMPPI
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import GENERIC, OperatingPoint, adjust_point, operating_points
from pdejepa.plan.probe import load_readouts
from pdejepa.problem import DEFAULT, PROBLEMS, Problem, get_problem

RL = ("ppo", "sac", "rl")  # a trained policy; "rl": whichever algorithm the policy's JSON names


@dataclass(frozen=True)
class ControllerRequest:
    """What a problem's controller factory may read: the solver settings and the planner's seed."""

    mppi: MPPIConfig
    seed: int


def controller_names(problem: str | Problem) -> tuple[str, ...]:
    """The controllers evaluation knows for ``problem`` (constant-X also for any X in its box)."""
    problem = get_problem(problem)
    return problem.baselines + RL + tuple(problem.points) + (GENERIC,)


def reads_checkpoint(name: str, problem: str | Problem) -> bool:
    """Whether controller ``name`` reads its checkpoint (a world model, or an RL policy's weights):
    the baselines and the privileged controllers ignore one."""
    problem = get_problem(problem)
    return name in RL or name in problem.points or name == GENERIC


def exact_point(problem: str | Problem, name: str | None = None) -> OperatingPoint:
    """The operating point ``name`` (default the problem's ``true_model_point``) as true-model MPPI
    plans it: the same cost, temperature, sigma and samples, over ``true_model_horizon`` native steps."""
    problem = get_problem(problem)
    points = operating_points(problem)
    name = name or problem.true_model_point
    if name not in points:
        raise ValueError(f"--point {name!r} is not one of {problem.name}'s operating points: {', '.join(points)}")
    return adjust_point(points[name], horizon=problem.true_model_horizon)


def committed_checkpoints() -> str:
    """Where the committed world models lie, and their names: for an error that asks for one."""
    shipped = ", ".join(sorted(p.name for p in COMMITTED.iterdir() if (p / "meta.json").is_file()))
    return f"the committed ones are in {COMMITTED}: {shipped}"


def check_checkpoint_problem(checkpoint: str | Path | None, problem: Problem) -> None:
    """Refuse a checkpoint of another problem from its metadata alone, before its tuned points or
    readouts are read (their errors would hide the real one)."""
    from pdejepa.checkpoint import read_meta
    from pdejepa.model.config import ModelConfig
    from pdejepa.model.world_model import resolve_checkpoint

    if checkpoint is None or not resolve_checkpoint(checkpoint).is_dir():
        return  # (missing: load_model says where the committed ones are)
    try:
        other = ModelConfig.from_dict(read_meta(resolve_checkpoint(checkpoint))["model_config"]).problem
    except (ValueError, KeyError, TypeError):
        return  # (a damaged one: the loader names what is wrong with it)
    if other != problem.name:
        raise ValueError(f"{checkpoint} is a {other} world model; this evaluation is of {problem.name} "
                         f"(pass --problem {other})")


def load_model(checkpoint: str | Path):
    """(frozen WorldModel, its checkpoint directory) from a checkpoint or training-run path."""
    from pdejepa.model import WorldModel
    from pdejepa.model.world_model import resolve_checkpoint

    ckpt = resolve_checkpoint(checkpoint)
    if not ckpt.exists():
        raise FileNotFoundError(f"no checkpoint at {checkpoint} ({committed_checkpoints()}; "
                                "or train one with `pdejepa train`)")
    return WorldModel.load(ckpt), ckpt


def _policy(name: str, checkpoint: str | None, problem: Problem) -> Controller:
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


def check_controller_name(name: str, problem: Problem) -> None:
    """A one-line error for a controller ``problem`` does not know, naming the problem it is of."""
    if name.startswith("constant-") or name in controller_names(problem):
        return
    of = [q for q in PROBLEMS if name in controller_names(q)]
    raise ValueError(f"unknown controller {name!r} for {problem.name}; known: {', '.join(controller_names(problem))} "
                     f"(or constant-X)" + (f"; {name} is {of[0]}'s: pass --problem {of[0]}" if of else ""))


def build_controller(name: str, checkpoint: str | None = None, seed: int = 0, precision: str = "auto",
                     mppi: MPPIConfig = MPPIConfig(), optimal_iterations: int | None = None,
                     point: OperatingPoint | None = None, readout: str = "clean",
                     problem: str | Problem = DEFAULT) -> Controller:
    """A controller of ``problem`` by name. ``constant-X`` accepts any X in the problem's action
    box; latent-MPPI points load the checkpoint and the readouts their cost reads (``readout``:
    the clean or robust ones); ``point`` replaces the named operating point (see
    :func:`pdejepa.plan.operating_point.adjust_point`); ``latent-mppi`` needs one."""
    problem = get_problem(problem)
    if not isinstance(name, str):
        raise TypeError(f"a controller is named by a string (e.g. 'constant-{problem.a_ref:g}'), got {name!r}")
    latent = name == GENERIC or name in operating_points(problem)
    if readout != "clean" and not latent:
        raise ValueError(f"--readout {readout} chooses the fitted readouts a latent-MPPI cost reads; {name} reads none")
    if point is not None and not latent and name != "true-mppi":
        raise ValueError(f"an operating point (a cost and its solver settings) applies to latent-MPPI controllers "
                         f"and true-mppi; {name} plans with none")
    if name.startswith("constant-"):
        try:
            value = float(name[len("constant-"):])
        except ValueError:
            raise ValueError(f"bad constant controller {name!r}; e.g. constant-{problem.a_ref:g}") from None
        return ConstantController(value, problem)
    check_controller_name(name, problem)
    if name in RL:
        return _policy(name, checkpoint, problem)
    if name == "replay":
        return ReplayController(problem)
    if name == "optimal":
        return OptimalSchedule(problem, optimal_iterations)
    if name == "true-mppi":
        point = point or (exact_point(problem) if problem.true_model_point is not None else None)
        return TrueModelMPPI(problem, mppi, seed, point)
    own = problem.controllers() if problem.controllers is not None else {}
    if name in own:
        return own[name](ControllerRequest(mppi, seed))
    if name in problem.baselines:
        raise ValueError(f"{problem.name} lists the baseline {name!r} but supplies no factory for it")
    if name == GENERIC and point is None:
        raise ValueError(f"controller {GENERIC} needs its cost: pass --cost, e.g. --cost \"field:1 + action:0.05\"")
    if checkpoint is None:
        raise ValueError(f"controller {name} plans with a world model: pass --checkpoint ({committed_checkpoints()})")
    check_checkpoint_problem(checkpoint, problem)
    model, ckpt = load_model(checkpoint)
    point = point or operating_points(problem)[name]
    point.objective.check_problem(problem)  # before its readouts are looked for
    if readout != "clean" and not point.objective.needs("readout"):
        raise ValueError(f"--readout {readout} chooses the fitted readouts a cost reads; {name}'s cost {point.cost!r} "
                         "reads none")
    horizon, episode = point.horizon or mppi.horizon, problem.n_steps // model.config.stride
    if horizon > episode:
        raise ValueError(f"--horizon {horizon}: a {problem.name} episode is {episode} latent steps of this model "
                         f"(stride {model.config.stride}); plan at most that many")
    readouts = load_readouts(ckpt, model, point, readout, horizon)
    return LatentMPPIController(model, point, name, readouts, mppi, seed, precision)
