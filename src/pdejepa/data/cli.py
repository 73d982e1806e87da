"""``pdejepa data generate|audit|describe``: make the offline corpus and inspect it."""

from __future__ import annotations

from pdejepa import files
from pdejepa.data.config import PRESET_NAMES, preset
from pdejepa.problem import DEFAULT, PROBLEMS, get_problem


def add_parser(sub) -> None:
    p = sub.add_parser("data", help="generate, audit and describe the offline trajectory corpus",
                       description="The offline corpus the world model learns from (see docs/data.md).")
    data = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)

    g = data.add_parser("generate", help="simulate a corpus preset into an HDF5 file (resumable)",
                        description="Simulate a corpus preset into FILE.h5. An interrupted run leaves "
                        "FILE.h5.partial, which a rerun with the same settings continues.")
    g.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT, help=f"the PDE (default {DEFAULT})")
    g.add_argument("--preset", choices=PRESET_NAMES, default="paper", help="corpus preset (default paper)")
    g.add_argument("--out", required=True, help="output .h5 file")
    g.add_argument("--seed", type=int, default=None, help="random seed (default: the preset's, 0)")
    g.add_argument("--force", action="store_true", help="overwrite an existing output file")
    g.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads (default 1; a problem whose arithmetic depends on it records it "
                   "in the corpus and continues a partial file only with the same)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_generate)

    a = data.add_parser("audit", help="nearest-neighbour action RMSE from a schedule to the training traces",
                        description="Action RMSE from a schedule to every training trace: summary, JSON "
                        "and the empirical-CDF figure (audit_<name>.{txt,json,png}). A range random:LO-HI "
                        "of the random pulse family prints and writes (audit_random-LO-HI.json) each "
                        "member's nearest-trace RMSE and family, without figures.")
    a.add_argument("file", help="corpus .h5 file")
    a.add_argument("--schedule", default="A",
                   help="linear, A, B, C, random:K, a range random:LO-HI or a .npy schedule (default A)")
    a.add_argument("--out", default=None, help="output folder (default: the corpus's folder)")
    a.set_defaults(func=_audit)

    d = data.add_parser("describe", help="counts per family, initial condition and split, and a figure",
                        description="Counts per family, initial condition and split (describe.json) and "
                        "the corpus figure (describe.png).")
    d.add_argument("file", help="corpus .h5 file")
    d.add_argument("--out", default=None, help="output folder (default: the corpus's folder)")
    d.set_defaults(func=_describe)


def _generate(args) -> int:
    from pdejepa.data.generate import generate

    cfg = preset(args.preset, args.problem, **({} if args.seed is None else {"seed": args.seed}))
    path = generate(cfg, args.out, force=args.force, progress=not args.quiet, threads=args.threads)
    print(f"wrote {cfg.n_trajectories} trajectories ({cfg.n_train} train / {cfg.n_val} val) to {path}")
    return 0


def _audit(args) -> int:
    from pdejepa.data.dataset import TrajectoryDataset

    with TrajectoryDataset(args.file, in_memory=False) as ds:
        problem = get_problem(ds.config.problem)
    if problem.schedule_audit is None:
        raise ValueError(f"{args.file} is a {problem.name} corpus; data audit compares a problem's named target "
                         f"schedules with its corpus's actions, and {problem.name} has none")
    audit = problem.schedule_audit()
    if audit.expand_schedules(args.schedule) is not None:
        print(files.dumps_json(audit.audit_range(args.file, args.schedule, args.out)))
    else:
        print(audit.summary_text(audit.audit(args.file, args.schedule, args.out)))
    return 0


def _describe(args) -> int:
    from pdejepa.data.describe import describe

    print(files.dumps_json(describe(args.file, args.out)))
    return 0
