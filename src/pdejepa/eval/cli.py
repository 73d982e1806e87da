"""``pdejepa evaluate`` (closed-loop episodes on the real simulator), ``pdejepa compare``
(paired differences of two runs), ``pdejepa probe fit`` (an observable probe for a checkpoint)
and ``pdejepa probe check`` (that probe's error along a target's replay)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pdejepa.envs.cli import parse_seeds
from pdejepa.envs.targets import Target, load_target, target_from_actions
from pdejepa.eval import report
from pdejepa.corruption import Corruption
from pdejepa.eval.optimal import OptimalConfig
from pdejepa.eval.evaluation import Evaluation, run_evaluation
from pdejepa.eval.latent import PRECISIONS
from pdejepa.eval.registry import CONTROLLERS, load_model
from pdejepa.plan.costs import OPERATING_POINTS, OperatingPoint, adjust_point
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.observables import OBSERVABLES


def resolve_target(spec: str) -> Target:
    """linear, A, B, C, a .npy schedule, or ``constant:X`` (the field held at lid speed X)."""
    if spec.startswith("constant:"):
        try:
            value = float(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"bad target {spec!r}: constant:X needs a lid speed X in [0, 4], e.g. constant:2.5") from None
        n_steps = load_target("linear").actions.shape[0]
        return target_from_actions(np.full(n_steps, value), name=spec)
    return load_target(spec)


def _floats(text: str) -> tuple[float, float]:
    try:
        scale, action_weight = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SCALE,LAMBDA_A (two numbers), got {text!r}") from None
    return scale, action_weight


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated step numbers, got {text!r}") from None


def operating_point(args) -> OperatingPoint | None:
    """The named operating point with the command line's cost options applied (None: a baseline)."""
    point = OPERATING_POINTS.get(args.controller)
    overrides = (args.weights, args.cost_steps, args.temperature, args.setpoint)
    if point is None:
        if any(v is not None for v in overrides):
            raise ValueError(f"--weights/--cost-steps/--temperature/--setpoint apply to latent-MPPI "
                             f"controllers, not {args.controller}")
        return None
    scale, action_weight = args.weights or (None, None)
    return adjust_point(point, scale, action_weight, args.cost_steps, args.temperature, args.setpoint)


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="run a controller in closed loop on the simulator",
                       description="Run a controller on the Gym's seeded episodes with the exact simulator "
                       "in the loop; write DIR/results.json and the KE and action figures.")
    p.add_argument("--controller", required=True, help=f"one of {', '.join(CONTROLLERS)} or constant-X")
    p.add_argument("--checkpoint", default=None, help="world-model checkpoint (latent-MPPI controllers only)")
    p.add_argument("--target", default=None,
                   help="linear, A, B, C, FILE.npy or constant:X (default linear; constant:2.5 for *-regulate)")
    p.add_argument("--seeds", default="0-49", help="episode seeds, e.g. 0-49 (default)")
    corrupt = p.add_mutually_exclusive_group()
    corrupt.add_argument("--noise", type=float, default=0.0, metavar="P",
                         help="measurement noise, std P%% of each channel's recent RMS")
    corrupt.add_argument("--missing", type=float, default=0.0, metavar="P", help="hide P%% of pixels (fixed mask)")
    p.add_argument("--zero-initial", action="store_true",
                   help="start every episode from the quiescent cavity (the Gym's published protocol)")
    p.add_argument("--optimum", default=None, metavar="DIR", help="results of `--controller optimal` for regret")
    p.add_argument("--mppi-seed", type=int, default=0, help="seed of the planner's sampling (default 0)")
    p.add_argument("--samples", type=int, default=MPPIConfig.n_samples, help="MPPI candidates (default 512)")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="predictor precision; auto (default): bf16 autocast where the CPU has AMX-BF16 (or on a "
                   "bf16 GPU), else fp32; results.json records the choice")
    p.add_argument("--observable", default="ke", choices=sorted(OBSERVABLES), help="probe of observable costs")
    p.add_argument("--optimal-iterations", type=int, default=OptimalConfig.iterations,
                   help="projected-gradient iterations of `optimal`")
    cost = p.add_argument_group("cost (latent-MPPI controllers; default: the named operating point's)")
    cost.add_argument("--weights", type=_floats, default=None, metavar="SCALE,LAMBDA_A",
                      help="alpha (latent) or beta (observable), and the action weight lambda_a")
    cost.add_argument("--cost-steps", type=_ints, default=None, metavar="H1,H2,...",
                      help="scored rollout steps, 1-based (default all of 1..H)")
    cost.add_argument("--temperature", type=float, default=None, help="MPPI temperature lambda_T")
    cost.add_argument("--setpoint", type=float, default=None, help="the scalar q* of observable regulation")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--force", action="store_true", help="replace the results of an earlier evaluation in --out")
    p.set_defaults(func=run_evaluate)

    c = sub.add_parser("compare", help="paired comparison of two evaluations on matched seeds",
                       description="Paired differences A - B on the seeds both runs share, with 95% CIs and win counts.")
    c.add_argument("a", help="results directory (or results.json) A")
    c.add_argument("b", help="results directory (or results.json) B")
    c.set_defaults(func=run_compare)

    probe = sub.add_parser("probe", help="fit observable probes for a checkpoint")
    psub = probe.add_subparsers(dest="probe_command", metavar="ACTION", required=True)
    f = psub.add_parser("fit", help="ridge-fit a linear probe on predictor-rollout latents",
                        description="Fit q(z) = w.z + b on predictor-rollout latents of the dataset's train "
                        "trajectories (ridge weight chosen on held-out train trajectories), report R^2 on "
                        "the val split, and save the probe beside the checkpoint.")
    f.add_argument("--checkpoint", required=True)
    f.add_argument("--data", required=True, help="trajectory HDF5 file")
    f.add_argument("--observable", default="ke", choices=sorted(OBSERVABLES))
    f.add_argument("--horizon", type=int, default=MPPIConfig.horizon, help="predictor rollout steps (default 5)")
    f.add_argument("--max-trajectories", type=int, default=600, help="cap on train trajectories used")
    f.add_argument("--shared", action="store_true",
                   help="the paper's single probe for every rollout step (default: one per step)")
    f.set_defaults(func=run_probe_fit)
    k = psub.add_parser("check", help="probe error along a target's replay (the latents a planner scores)",
                        description="Replay the target's schedule (held as the planner holds actions) from the "
                        "Gym's seeded initial states, roll the predictor from every start and print the probe's "
                        "bias and RMS error by rollout step, overall and over the episode's quarters.")
    k.add_argument("--checkpoint", required=True)
    k.add_argument("--target", default="linear", help="linear, A, B, C, FILE.npy or constant:X")
    k.add_argument("--seeds", default="0-9", help="episode seeds (default 0-9)")
    k.add_argument("--observable", default="ke", choices=sorted(OBSERVABLES))
    k.set_defaults(func=run_probe_check)


def run_evaluate(args) -> int:
    point = operating_point(args)
    regulating = point is not None and point.fixed
    for flag in ("noise", "missing"):
        if not 0 <= getattr(args, flag) < 100:
            raise ValueError(f"--{flag} must be a percentage in [0, 100)")
    ev = Evaluation(
        controller=args.controller, checkpoint=args.checkpoint, point=point,
        target=resolve_target(args.target or ("constant:2.5" if regulating else "linear")),
        seeds=tuple(parse_seeds(args.seeds)), corruption=Corruption(noise=args.noise / 100, missing=args.missing / 100),
        zero_initial=args.zero_initial, mppi=MPPIConfig(n_samples=args.samples), mppi_seed=args.mppi_seed,
        precision=args.precision, observable=args.observable,
        optimal=OptimalConfig(iterations=args.optimal_iterations), optimum=args.optimum)
    res = run_evaluation(ev, args.out, force=args.force, plots=not args.no_plots)
    print(json.dumps({"results": res["results"], **res["summary"]}, indent=2))
    return 0


def run_compare(args) -> int:
    print(json.dumps(report.compare(report.load_results(args.a), report.load_results(args.b)), indent=2))
    return 0


def run_probe_fit(args) -> int:
    from pdejepa.data.dataset import TrajectoryDataset
    from pdejepa.plan.observables import get
    from pdejepa.plan.probe import LinearProbe, r2_score
    from pdejepa.plan.probe_data import dataset_rollout_latents

    if args.horizon < 1 or args.max_trajectories < 2:
        raise ValueError(f"probe fit needs --horizon >= 1 and --max-trajectories >= 2, got {args.horizon} "
                         f"and {args.max_trajectories}")
    model, ckpt = load_model(args.checkpoint)
    data = TrajectoryDataset(args.data, in_memory=False)  # only a subset is read
    train = sorted(int(i) for i in data.indices("train"))[: args.max_trajectories]
    test = sorted(int(i) for i in data.indices("val"))
    n_fit = max(1, int(round(0.8 * len(train))))
    if n_fit >= len(train) or not test:
        raise ValueError("the probe needs at least 2 train and 1 val trajectories")
    obs = get(args.observable)
    sets = [dataset_rollout_latents(model, data, idx, obs, args.horizon)
            for idx in (train[:n_fit], train[n_fit:], test)]
    probe = LinearProbe.fit(*sets[0], *sets[1], args.observable, model.checkpoint_id,
                            per_step=not args.shared).with_test_score(*sets[2])
    stem = probe.save(ckpt)
    z_test, y_test = sets[2]
    by_step = [r2_score(probe(z_test.float())[:, h], y_test[:, h]) for h in range(y_test.shape[1])]
    print(json.dumps({"probe": str(stem), "observable": args.observable, "per_step": probe.info.per_step,
                      "ridge": probe.info.ridge, "r2_validation": probe.info.r2_validation,
                      "r2_heldout": probe.info.r2_test, "r2_heldout_by_step": by_step,
                      "trajectories": {"fit": n_fit, "validation": len(train) - n_fit, "heldout": len(test)}},
                     indent=2))
    return 0


def run_probe_check(args) -> int:
    from pdejepa.eval.probe_check import replay_probe_errors, summarise_errors
    from pdejepa.plan.observables import get
    from pdejepa.plan.probe import LinearProbe

    model, ckpt = load_model(args.checkpoint)
    probe = LinearProbe.load(ckpt, args.observable, model.checkpoint_id, model.config.latent_dim)
    horizon = probe.steps or MPPIConfig.horizon
    target, seeds = resolve_target(args.target), parse_seeds(args.seeds)
    errors, truths = replay_probe_errors(model, probe, target, seeds, get(args.observable), horizon)
    print(json.dumps({"probe": str(ckpt), "observable": args.observable, "target": target.name, "seeds": len(seeds),
                      **summarise_errors(errors, truths, model.config.stride)}, indent=2))
    return 0
