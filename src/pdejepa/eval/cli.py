"""``pdejepa evaluate`` (closed-loop episodes on the real simulator), ``pdejepa compare``
(paired differences of two runs), ``pdejepa probe fit`` (an observable probe for a checkpoint)
and ``pdejepa probe check`` (that probe's error along a target's replay)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from pdejepa import files


from pdejepa.eval.simulate import parse_seeds
from pdejepa.target import Target
from pdejepa.eval import report
from pdejepa.corruption import Corruption, hidden_points
from pdejepa.eval.evaluation import Evaluation, run_evaluation
from pdejepa.eval.latent import PRECISIONS
from pdejepa.plan.probe_data import READOUT_TRAJECTORIES
from pdejepa.eval.registry import (RL, check_checkpoint_problem, check_controller_name, controller_names,
                                   exact_point, load_model)
from pdejepa.eval.tuned import planned_point
from pdejepa.limits import MAX_GYM_SEED, MAX_OPTIMAL_ITERATIONS, MAX_SAMPLES, MAX_SEED, check_int
from pdejepa.plan.mppi import REFINERS, MPPIConfig
from pdejepa.plan.observables import OBSERVABLES
from pdejepa.plan.operating_point import GENERIC, SOLVERS, OperatingPoint, operating_points
from pdejepa.plan.probe import VARIANTS
from pdejepa.problem import DEFAULT, PROBLEMS, Problem, get_problem


def resolve_target(spec: str | Path | None, problem: str = DEFAULT) -> Target:
    """One of ``problem``'s targets (the cavity's: linear, A, B, C, random:K, a .npy schedule or
    constant:X; None: its default), made by its plant."""
    problem = get_problem(problem)
    spec = problem.default_target if spec is None else str(spec) if isinstance(spec, Path) else spec
    if not isinstance(spec, str):
        raise TypeError(f"a target is a name or a path (e.g. {problem.default_target!r}), got {spec!r}")
    return problem.make_plant().target(spec)


TARGETS = "; ".join(f"{q.name}: {', '.join(q.targets)}, {q.target_forms}" for q in PROBLEMS.values())


SOLVER_FLAGS = ("samples", "sigma", "horizon", "iterations", "first_iterations", "noise_beta", "sigma_decay",
                "elites", "refine_steps", "refine", "cost_from", "goal_window")


def operating_point(args) -> tuple[OperatingPoint | None, dict[str, str] | None]:
    """The named operating point as planned (None: a baseline) with where each solver setting
    came from (:func:`pdejepa.eval.tuned.planned_point`: registered, tuned for the checkpoint,
    the solver preset, the command line); ``latent-mppi`` is built from the command line alone."""
    fixed = True if (args.fixed or args.setpoint is not None) else None
    changes = dict(temperature=args.temperature, setpoint=args.setpoint, fixed=fixed, integral=args.integral,
                   cost=args.cost, **{name: getattr(args, name) for name in SOLVER_FLAGS})
    if args.controller == GENERIC:
        if args.cost is None:
            raise ValueError(f"--controller {GENERIC} needs --cost, e.g. --cost \"field:1 + action:0.05\"")
        return planned_point(OperatingPoint(args.cost), GENERIC, None, SOLVERS[args.solver], changes)
    problem = get_problem(args.problem)
    point = operating_points(problem).get(args.controller)
    if args.controller == "true-mppi" and problem.true_model_point is not None:  # the exact plant, a cost string
        return planned_point(exact_point(problem, args.point), args.controller, None, SOLVERS[args.solver], changes)
    if args.point is not None:
        raise ValueError("--point names the operating point of true-mppi on a problem whose true-model MPPI plans "
                         f"a cost string; {args.controller} on {problem.name} has its own")
    if point is None:
        check_controller_name(args.controller, problem)
        sampled = args.controller == "true-mppi"  # the exact plant sampled by the solver: its count and seed
        given = [name for name, v in changes.items() if v is not None and not (sampled and name == "samples")]
        given += [name for name, unset in (("readout", "clean"), ("solver", "mppi"), ("precision", "auto"),
                                           ("untuned", False), *(() if sampled else (("mppi_seed", 0),)))
                  if getattr(args, name) != unset]
        if args.checkpoint is not None and args.controller not in RL:
            given.append("checkpoint")
        if given:
            one = len(given) == 1
            raise ValueError(f"the option{'' if one else 's'} {', '.join('--' + f.replace('_', '-') for f in given)} "
                             f"appl{'ies' if one else 'y'} to latent-MPPI controllers, not {args.controller}")
        return None, None
    check_checkpoint_problem(args.checkpoint, problem)
    return planned_point(point, args.controller, args.checkpoint, SOLVERS[args.solver], changes, args.untuned)


BUDGETS = ", ".join(f"{p.rl.timesteps:.0e} on {p.name}" for p in PROBLEMS.values() if p.rl is not None)


def replay_parser(psub, name: str, **texts):
    """A probe subcommand that replays a target of a checkpoint's problem: its two shared options."""
    p = psub.add_parser(name, **texts)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--target", default=None, help="the checkpoint's problem's goal (default its first): " + TARGETS)
    return p


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="run a controller in closed loop on the simulator",
                       description="Run a controller on the Gym's seeded episodes with the exact simulator "
                       "in the loop; write DIR/results.json and the KE and action figures.")
    p.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT, help=f"the PDE (default {DEFAULT})")
    p.add_argument("--controller", required=True,
                   help="; ".join(f"{name}'s: {', '.join(controller_names(name))} or constant-X" for name in PROBLEMS))
    p.add_argument("--checkpoint", "--policy", dest="checkpoint", default=None,
                   help="world-model checkpoint (latent-MPPI controllers), or a trained policy's directory "
                   "(--controller rl|ppo|sac: `pdejepa rl train`)")
    p.add_argument("--target", default=None,
                   help="the problem's goal (default its first; its regulation target for a fixed goal): " + TARGETS)
    p.add_argument("--seeds", default="0-49", help="episode seeds, e.g. 0-49 (default)")
    corrupt = p.add_mutually_exclusive_group()
    corrupt.add_argument("--noise", type=float, default=0.0, metavar="P",
                         help="measurement noise, std P%% of each channel's recent RMS")
    corrupt.add_argument("--missing", type=float, default=0.0, metavar="P", help="hide P%% of pixels (fixed mask)")
    p.add_argument("--fill", action="store_true",
                   help="with --missing: the controller reads each measurement with its hidden points filled from "
                   "the observed ones (harmonic interpolation over the grid; linear on a 1D grid) and no mask")
    p.add_argument("--zero-initial", action="store_true",
                   help="start every episode from the zero state (the quiescent state; the Gym's published RL protocol)")
    p.add_argument("--optimum", default=None, metavar="DIR", help="results of `--controller optimal` for regret")
    p.add_argument("--mppi-seed", type=int, default=0, help="seed of the planner's sampling (default 0)")
    p.add_argument("--samples", type=int, default=None,
                   help=f"MPPI candidates (default: the operating point's, else {MPPIConfig.n_samples})")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="predictor precision; auto (default): bf16 autocast where the CPU has AMX-BF16 (or on a "
                   "bf16 GPU), else fp32; results.json records the choice")
    p.add_argument("--readout", default="clean", choices=VARIANTS,
                   help="which fitted readouts the cost reads: clean (default) or robust (fitted on corrupted "
                   "measurements too: `probe fit --corruption`)")
    p.add_argument("--optimal-iterations", type=int, default=None,
                   help="Adam iterations of `optimal` (default the problem's: "
                   f"{', '.join(f'{q.optimal.iterations} on {q.name}' for q in PROBLEMS.values() if q.optimal)})")
    cost = p.add_argument_group("cost (latent-MPPI controllers; default: the named operating point's)")
    cost.add_argument("--point", default=None, metavar="NAME",
                      help="true-mppi on a problem whose true-model MPPI plans a cost string: the operating point "
                      "whose cost and settings it uses (default the problem's: " + ", ".join(
                          f"{q.true_model_point} on {q.name}" for q in PROBLEMS.values() if q.true_model_point)
                      + "; e.g. track-field for a moving target)")
    cost.add_argument("--cost", default=None, metavar="SPEC",
                      help='a weighted sum of terms, e.g. "field:1 + action:0.05", "ke:100 + action:0.05", '
                      '"latent:1@5 + action:0.01", "reward" (docs/planning.md); required by latent-mppi')
    cost.add_argument("--temperature", type=float, default=None, help="MPPI temperature lambda_T")
    cost.add_argument("--sigma", type=float, default=None, help="MPPI sampling std (default: the point's, else 0.6)")
    cost.add_argument("--horizon", type=int, default=None,
                      help="MPPI horizon in latent steps, each the model's stride of control steps (default: the "
                      "point's, else 5; a per-step readout must be fitted for it)")
    cost.add_argument("--iterations", type=int, default=None,
                      help=f"MPPI refinement iterations R per control step (default: the point's, else "
                      f"{MPPIConfig.iterations})")
    cost.add_argument("--first-iterations", type=int, default=None, metavar="R0",
                      help="MPPI refinement iterations at each episode's first plan, the one with no warm start "
                      "(default: the point's, else R)")
    cost.add_argument("--cost-from", type=int, default=None, metavar="K",
                      help="the cost's state terms score the rollout steps from K on (default: the point's, else 1; "
                      "the action terms score every step)")
    cost.add_argument("--goal-window", action=argparse.BooleanOptionalAction, default=None,
                      help="score each rollout step's field and observable goals against the target's mean over the "
                      "native steps its action is held, not the frame it ends on (default: the point's, else off)")
    cost.add_argument("--solver", choices=sorted(SOLVERS), default="mppi",
                      help="the sampler the point's settings start from: mppi (default: the paper's), or icem (an "
                      "eighth of the candidates in 2 iterations, coloured noise, carried elites and 3 gradient steps: "
                      "docs/planning.md); "
                      "the flags below override it")
    cost.add_argument("--untuned", action="store_true",
                      help="plan with the point's registered settings even where the checkpoint has tuned ones "
                      "(`pdejepa tune`: CKPT/tuned/POINT.json)")
    cost.add_argument("--noise-beta", type=float, default=None, metavar="BETA",
                      help="coloured sampling noise, power ~ 1/f^BETA over the horizon (default: the point's, "
                      "else 0: white, the paper's)")
    cost.add_argument("--sigma-decay", type=float, default=None, metavar="G",
                      help="sigma shrinks by G each refinement iteration (default: the point's, else 1)")
    cost.add_argument("--elites", type=int, default=None, metavar="E",
                      help="the E best candidates carried into the next iteration and, shifted, the next control "
                      "step (default: the point's, else 0)")
    cost.add_argument("--refine-steps", type=int, default=None, metavar="S",
                      help="refinement steps on the final plan through the frozen model (default: the "
                      "point's, else 0)")
    cost.add_argument("--refine", choices=REFINERS, default=None,
                      help="how each refinement step moves the plan: gradient (a projected-gradient step) or newton "
                      "(a Gauss-Newton step on the rollout's Jacobian; default: the point's, else gradient)")
    cost.add_argument("--integral", type=float, default=None, metavar="K",
                      help="offset-free regulation (a point with a setpoint): at every plan (every stride control steps) "
                      "the setpoint the cost compares with moves by K x (setpoint - the measured frame's observable), "
                      "per episode")
    cost.add_argument("--fixed", action="store_true",
                      help="hold the target's final field as the goal of every rollout step (regulation)")
    cost.add_argument("--setpoint", type=float, default=None,
                      help="a scalar q* as the goal of the cost's observable term (regulation)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--force", action="store_true",
                   help="replace the results of an earlier evaluation in --out and the figures its results.json "
                   "records (a file it does not record is never replaced or removed)")
    p.set_defaults(func=run_evaluate)

    c = sub.add_parser("compare", help="paired comparison of two evaluations on matched seeds",
                       description="Paired differences A - B on the seeds both runs share, with 95% CIs (ci95: 1.96 SE, as "
                                   "evaluate prints; ci95_t: Student's t), the paired t test's p-value and win counts.")
    c.add_argument("a", help="results directory (or results.json) A")
    c.add_argument("b", help="results directory (or results.json) B")
    c.set_defaults(func=run_compare)

    rl = sub.add_parser("rl", help="train the PPO / SAC baselines (stable-baselines3) on a problem's gymnasium env")
    rsub = rl.add_subparsers(dest="rl_command", metavar="ACTION", required=True)
    t = rsub.add_parser("train", help="train a policy on the problem's gymnasium env as the Gym's examples do",
                        description="MlpPolicy with stable-baselines3's defaults, actions in [-1, 1] (the Gym's "
                        f"examples' budgets: {BUDGETS}); saved as safetensors weights + JSON, evaluated with "
                        "`pdejepa evaluate --controller ppo --checkpoint DIR`.")
    t.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT, help=f"the PDE (default {DEFAULT})")
    t.add_argument("--algo", required=True, choices=("ppo", "sac"))
    t.add_argument("--initial", choices=("gym-seeded", "zero"), default="gym-seeded",
                   help="episodes from the Gym's seeded initial states (default) or the zero state (where the "
                   "problem has that protocol)")
    t.add_argument("--timesteps", type=float, default=None, help=f"env steps (default the Gym's examples': {BUDGETS})")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, type=Path, help="policy directory")
    t.set_defaults(func=run_rl_train)

    probe = sub.add_parser("probe", help="fit observable probes for a checkpoint")
    psub = probe.add_subparsers(dest="probe_command", metavar="ACTION", required=True)
    f = psub.add_parser("fit", help="ridge-fit a linear probe on predictor-rollout latents",
                        description="Fit q(z) = w.z + b on predictor-rollout latents of the dataset's train "
                        "trajectories (ridge weight chosen on held-out train trajectories), report R^2 on "
                        "the val split, and save the probe beside the checkpoint.")
    f.add_argument("--checkpoint", required=True)
    f.add_argument("--data", required=True, help="trajectory HDF5 file")
    f.add_argument("--observable", default=None, choices=sorted(OBSERVABLES) + ["field"],
                   help="what the readout reads: an observable (a scalar probe) or the whole velocity field")
    f.add_argument("--corruption", default=None, metavar="MIX",
                   help="also fit on latents of corrupted measurements, e.g. noise:0.05-0.15,missing:0.05-0.25 "
                   "(per trajectory one of clean or a listed model, its level drawn from the range); saved as "
                   "the robust readout (probe-NAME-robust), used by `evaluate --readout robust`")
    f.add_argument("--seed", type=int, default=0, help="seed of the corruption draws (default 0)")
    f.add_argument("--horizon", type=int, default=MPPIConfig.horizon,
                   help="predictor rollout steps (default 5); a per-step readout for another horizon than the "
                   "checkpoint's own is saved beside it (probe-NAME-hH) and serves `evaluate --horizon H`")
    f.add_argument("--max-trajectories", type=int, default=READOUT_TRAJECTORIES,
                   help=f"cap on train trajectories used (default {READOUT_TRAJECTORIES})")
    f.add_argument("--shared", action="store_true",
                   help="the paper's single probe for every rollout step (default: one per step)")
    f.add_argument("--force", action="store_true",
                   help="replace the checkpoint's readout of that name (its tuned points were tuned with the old one)")
    f.set_defaults(func=run_probe_fit)
    k = replay_parser(psub, "check", help="probe error along a target's replay (the latents a planner scores)",
                      description="Replay the target's schedule (held as the planner holds actions) from the "
                      "Gym's seeded initial states, roll the predictor from every start and print the probe's "
                      "bias and RMS error by rollout step, overall and over the episode's quarters.")
    k.add_argument("--seeds", default="0-9", help="episode seeds (default 0-9)")
    k.add_argument("--observable", default=None, choices=sorted(OBSERVABLES),
                   help="default: the problem's tracked observable, else the first of its observables "
                   "the checkpoint has a probe of")
    k.set_defaults(func=run_probe_check)
    g = replay_parser(psub, "figure", help="decoded fields beside the true ones (the field readout)",
                      description="Replay the target's schedule (held as the planner holds actions) from one "
                      "seeded initial state and draw, at a few frames, the target's field, the true one, and "
                      "the field readout of the predictor's rollout latents at h = 1 and 5.")
    g.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    g.add_argument("--readout", default="clean", choices=VARIANTS)
    g.add_argument("--out", type=Path, default=Path("out/decoded_fields.png"),
                   help="the figure's path, its format by the suffix (default out/decoded_fields.png)")
    g.add_argument("--force", action="store_true", help="replace a file already at the figure's path")
    g.set_defaults(func=run_probe_figure)


def run_evaluate(args) -> int:
    problem = get_problem(args.problem)
    check_int(args.mppi_seed, "--mppi-seed", 0, MAX_SEED)
    if args.samples is not None:
        check_int(args.samples, "--samples", 1, MAX_SAMPLES)
    if args.horizon is not None:  # latent steps of at least one native step each
        check_int(args.horizon, "--horizon", 1, problem.n_steps)
    mppi = MPPIConfig(n_samples=MPPIConfig.n_samples if args.samples is None else args.samples)  # checked first
    point, settings_source = operating_point(args)
    seeds = tuple(parse_seeds(args.seeds))
    regulating = point is not None and point.fixed
    for flag in ("noise", "missing"):
        if not 0 <= getattr(args, flag) < 100:
            raise ValueError(f"--{flag} must be a percentage in [0, 100)")
    if args.fill and not args.missing:
        raise ValueError("--fill fills the hidden points of --missing P; pass --missing too")
    n_points = math.prod(problem.grid)
    if args.fill and hidden_points(args.missing / 100, n_points) == n_points:
        raise ValueError(f"--missing {args.missing!r} hides every one of the {n_points} points of {problem.name}'s "
                         "grid, and --fill fills from the observed ones: hide fewer")
    if args.optimal_iterations is not None:
        check_int(args.optimal_iterations, "--optimal-iterations", 1, MAX_OPTIMAL_ITERATIONS)
    ev = Evaluation(
        controller=args.controller, checkpoint=args.checkpoint, point=point,
        problem=args.problem,
        target=resolve_target(args.target or (problem.regulation_target if regulating else problem.default_target),
                              args.problem),
        seeds=seeds, corruption=Corruption(noise=args.noise / 100, missing=args.missing / 100),
        fill=args.fill,
        zero_initial=args.zero_initial, mppi=mppi, mppi_seed=args.mppi_seed,
        precision=args.precision, readout=args.readout,
        optimal_iterations=args.optimal_iterations, optimum=args.optimum, settings_source=settings_source)
    res = run_evaluation(ev, args.out, force=args.force, plots=not args.no_plots)
    print(files.dumps_json({"results": res["results"], **res["summary"]}))
    return 0


def run_rl_train(args) -> int:
    from pdejepa.eval.rl import train_policy

    rl = get_problem(args.problem).rl
    if rl is None:
        raise ValueError(f"{args.problem} has no RL env")
    timesteps = args.timesteps if args.timesteps is not None else rl.timesteps
    if not float(timesteps).is_integer() or not 1 <= timesteps <= 10**9:
        raise ValueError(f"--timesteps must be a whole number in 1..1e9, got {timesteps}")
    check_int(args.seed, "--seed", 0, MAX_GYM_SEED)  # (stable-baselines3's and the Gym's seeds)
    out = train_policy(args.algo, int(timesteps), args.seed, args.out, args.problem, args.initial)
    print(files.dumps_json(json.loads((out / "policy.json").read_text())))
    return 0


def run_compare(args) -> int:
    print(files.dumps_json(report.compare(report.load_results(args.a), report.load_results(args.b),
                                          (args.a, args.b))))
    return 0


def run_probe_fit(args) -> int:
    from pdejepa.corruption import parse_corruption_mix
    from pdejepa.data.dataset import TrajectoryDataset

    check_int(args.max_trajectories, "--max-trajectories", 3, 10**6)  # (fit, choose and test need one each)
    check_int(args.seed, "--seed", 0, MAX_SEED)
    mix = parse_corruption_mix(args.corruption) if args.corruption else None
    model, ckpt = load_model(args.checkpoint)
    problem = get_problem(model.config.problem)
    check_int(args.horizon, "--horizon", 1, problem.n_steps // model.config.stride - 1)  # rollouts inside an episode
    args.observable = args.observable or problem.tracked
    if args.observable != "field":
        problem.observable(args.observable)  # one of this problem's, before any work
    data = TrajectoryDataset(args.data, in_memory=False)  # only a subset is read
    if data.config.problem != problem.name:
        raise ValueError(f"{args.data} holds {data.config.problem} trajectories, the checkpoint is a {problem.name} model")
    with files.checkpoint_writer(ckpt, "checkpoint's readouts"):  # one fit at a time into a checkpoint
        return _probe_fit(args, model, ckpt, problem, mix, data)


def _probe_fit(args, model, ckpt: Path, problem: Problem, mix, data) -> int:
    """``probe fit`` under the checkpoint's lock."""
    from pdejepa.eval.readout_study import observable_errors
    from pdejepa.plan.probe import LinearProbe, probe_path, r2_score, save_horizon
    from pdejepa.plan.probe_data import dataset_rollout_latents, readout_split, readout_targets

    variant = "clean" if mix is None else "robust"
    horizon = save_horizon(ckpt, args.observable, variant, args.horizon, not args.shared)
    stem = probe_path(ckpt, args.observable, variant, horizon)
    if not args.force and any(stem.with_suffix(x).exists() for x in (".json", ".safetensors")):
        raise ValueError(f"{ckpt} has a {variant} {args.observable!r} readout ({stem.name}.json); pass --force to "
                         "replace it with this fit")
    fit, choose, test = readout_split(data, args.max_trajectories)
    target = readout_targets(args.observable, problem)

    def latents(idx, corruption=mix):
        return dataset_rollout_latents(model, data, idx, target, args.horizon, corruption=corruption, seed=args.seed)

    sets = [latents(fit), latents(choose)]
    probe = LinearProbe.fit(*sets[0], *sets[1], args.observable, model.checkpoint_id, per_step=not args.shared,
                            corruption=None if mix is None else mix.spec)
    z_test, y_test = latents(test, None)  # held out, clean measurements
    probe = probe.with_test_score(z_test, y_test)
    stem = probe.save(ckpt, horizon)
    pred = probe(z_test.float()).reshape(y_test.shape)
    report = {"probe": str(stem), "observable": args.observable, "variant": probe.info.variant,
              "corruption": probe.info.corruption, "per_step": probe.info.per_step, "ridge": probe.info.ridge,
              "r2_validation": probe.info.r2_validation, "r2_heldout": probe.info.r2_test,
              "r2_heldout_by_step": [r2_score(pred[:, h], y_test[:, h], probe.outputs) for h in range(y_test.shape[1])],
              "trajectories": {"fit": len(fit), "validation": len(choose), "heldout": len(test)}}
    if mix is not None:
        z_bad, y_bad = latents(test)
        report["r2_heldout_corrupted"] = probe.score(z_bad, y_bad)
    if args.observable == "field":
        state_axes = (0,) + tuple(range(2, y_test.ndim))
        report["heldout_field_rmse_by_step"] = (pred - y_test).square().mean(dim=state_axes).sqrt().tolist()
        report["observables"] = observable_errors(probe, problem.observables, *sets[0], *sets[1], z_test, y_test)
    print(files.dumps_json(report))
    return 0


def run_probe_check(args) -> int:
    from pdejepa.eval.probe_check import replay_probe_errors, summarise_errors
    from pdejepa.plan.probe import LinearProbe, probe_path

    model, ckpt = load_model(args.checkpoint)
    problem = get_problem(model.config.problem)
    if args.observable is None:  # the tracked observable, else the first of the problem's the checkpoint has a probe of
        fitted = [o for o in (problem.tracked, *problem.observables)
                  if probe_path(ckpt, o).with_suffix(".json").exists()]
        args.observable = fitted[0] if fitted else problem.tracked
    get = problem.observable
    get(args.observable)  # one of this problem's, before its readout is looked for
    probe = LinearProbe.load(ckpt, args.observable, model.checkpoint_id, model.config.latent_dim)
    horizon = probe.steps or MPPIConfig.horizon
    target, seeds = resolve_target(args.target, model.config.problem), parse_seeds(args.seeds)
    errors, truths = replay_probe_errors(model, probe, target, seeds, get(args.observable), horizon)
    print(files.dumps_json({"probe": str(ckpt), "observable": args.observable, "target": target.name,
                            "seeds": len(seeds), **summarise_errors(errors, truths, model.config.stride)}))
    return 0


def run_probe_figure(args) -> int:
    from pdejepa.eval.probe_check import replay_fields
    from pdejepa.eval.readout_study import plot_decoded_fields
    from pdejepa.plan.probe import LinearProbe

    files.check_new_figure(args.out, args.force)
    check_int(args.seed, "--seed", 0, MAX_GYM_SEED)  # (the Gym's seeded initial state)
    model, ckpt = load_model(args.checkpoint)
    probe = LinearProbe.load(ckpt, "field", model.checkpoint_id, model.config.latent_dim, args.readout)
    target = resolve_target(args.target, model.config.problem)
    fields, actions = replay_fields(target, [args.seed], model.config.stride, model.config.problem)
    path = plot_decoded_fields(model, probe, target.fields, fields[0].numpy(), actions[0].numpy(), args.out)
    print(path)
    return 0
