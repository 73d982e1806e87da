"""``pdejepa reproduce``: every table and figure of the paper in one command, ours beside the paper's.

Writes DIR/REPORT.md (each section's tables and figures, each number with its 95% t interval,
the command that reruns it, a header with the machine, torch version, date, checkpoint id and
each run's wall time), DIR/figures/*.png, DIR/runs/<name>/results.json (the evaluate format) and
DIR/paper_vs_ours.csv. Runs already done with the same configuration are reused.
"""

from __future__ import annotations

import csv
import datetime
import io
import os
import platform
import time
from pathlib import Path

from pdejepa import files
from pdejepa.problem import DEFAULT
from pdejepa.checkpoint import COMMITTED
from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
from pdejepa.reproduce.report import shown
from pdejepa.reproduce.runs import RunStore, code_id, configuration
from pdejepa.reproduce.sections import SECTIONS, Row, Section, Settings, table

REPORT, CSV = "REPORT.md", "paper_vs_ours.csv"
PAPER_CORPUS = Path("data/paper.h5")  # the audit's corpus unless --data (`pdejepa data generate --preset paper`)
POLICIES = COMMITTED / "rl"
QUICK_RL_STEPS = {"ppo": 256, "sac": 64}  # --quick: exercises RL training end to end, trains nothing useful
FULL_RL_STEPS = {"ppo": 200_000, "sac": 10_000}  # the Gym's 2e5 for PPO; SAC cut to fit a 2-core machine


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="every table and figure of the paper, ours beside the paper's",
                       description="Run every evaluation of the paper's sections (reusing those already done "
                       "with the same configuration) and write DIR/REPORT.md, DIR/figures, DIR/runs and "
                       "DIR/paper_vs_ours.csv.")
    p.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="world model (default: the committed cpu one)")
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output directory (default out/reproduce)")
    p.add_argument("--report", type=Path, default=None,
                   help="where the report goes (default DIR/REPORT.md); its figure links are made relative to it")
    p.add_argument("--quick", action="store_true",
                   help="2 seeds, 64 MPPI samples, a 3-step optimiser, briefly trained RL policies: every "
                   "section end to end in minutes (any checkpoint, the tiny one included)")
    p.add_argument("--only", default=None, metavar="SECTION,...", help=f"some of: {', '.join(SECTIONS)}")
    p.add_argument("--data", type=Path, default=None,
                   help="the training corpus, for the action-space audit (default data/paper.h5, generated when "
                   "absent; --quick: a tiny corpus in DIR)")
    p.add_argument("--policies", type=Path, default=None,
                   help=f"directory of the RL policies {{ppo,sac}}-{{zero,gym-seeded}} (default {POLICIES})")
    p.add_argument("--retrain-rl", action="store_true",
                   help="train the PPO and SAC policies anew into DIR/rl first (PPO 2e5 timesteps, SAC 1e4)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                   help="the latent planners' precision (default auto; results.json records it)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: the idle cores at start-up); the simulator's pressure "
                   "solve rounds differently under another thread count")
    p.add_argument("--rerun-other-code", action="store_true",
                   help="rerun the stored runs that other code made (the report's runs table names each run's "
                   "code; by default they are reused)")
    p.set_defaults(func=run_reproduce)


def selected(only: str | None) -> list[str]:
    if only is None:
        return list(SECTIONS)
    keys = [k.strip() for k in only.split(",") if k.strip()]
    unknown = [k for k in keys if k not in SECTIONS]
    if unknown or not keys:
        raise ValueError(f"--only: unknown sections {unknown or only!r}; expected some of {', '.join(SECTIONS)}")
    return [k for k in SECTIONS if k in keys]


def planned_runs(settings: Settings, keys: list[str]) -> list:
    """(name, evaluation) of the chosen sections, each once, with the optimum runs they score
    regret against first (taken from any section)."""
    every = {}
    for key in SECTIONS:
        for name, ev in SECTIONS[key][0](settings):
            if name in every and configuration(every[name]) != configuration(ev):
                raise AssertionError(f"two sections plan run {name} differently")
            every[name] = ev
    chosen = {name: every[name] for key in keys for name, _ in SECTIONS[key][0](settings)}
    needed = {ev.optimum for ev in chosen.values() if ev.optimum is not None}
    first = [(n, every[n]) for n in sorted(needed)]
    return first + [(n, ev) for n, ev in chosen.items() if n not in needed]


def train_policies(out: Path, steps: dict[str, int]) -> Path:
    """PPO and SAC under both protocols into ``out`` (kept when already there)."""
    from pdejepa.eval.rl import INITIALS, META, train_policy

    for algo, n in steps.items():
        for initial in INITIALS:
            d = out / f"{algo}-{initial}"
            if not (d / META).is_file() or files.read_json(d / META)["timesteps"] != n:
                if (d / META).is_file():
                    for f in d.iterdir():
                        f.unlink()
                train_policy(algo, n, 0, d, problem=DEFAULT, initial=initial)
    return out


def corpus(path: Path, preset_name: str) -> Path:
    """The audit's training corpus at ``path``, generated from ``preset_name`` when absent
    (the paper preset: ~2 minutes and 3.1 GiB on a 2-core CPU)."""
    if not path.is_file():
        import sys

        from pdejepa.data.config import preset
        from pdejepa.data.generate import generate

        print(f"generating the {preset_name} corpus for the action-space audit: {path}", file=sys.stderr)
        generate(preset(preset_name), path, progress=False)
    return path


def machine() -> str:
    import torch

    from pdejepa.eval.latent import cpu_has_amx_bf16

    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{cpu}, {cores} cores{' with AMX-BF16' if cpu_has_amx_bf16() else ''}; Python "
            f"{platform.python_version()}, torch {torch.__version__}, torch threads {torch.get_num_threads()}")


def side_by_side(rows: list[Row]) -> Section:
    sec = Section("side-by-side", "11. Side by side: every number the paper reports")
    body = []
    for r in rows:
        verdict = {True: "yes", False: "no", None: "—"}[r.at_least_as_good]
        ours = "n/a" if r.ours is None else f"{r.ours:.5g}"
        diff = "" if r.ours is None else f"{r.ours - r.paper:+.4g}"
        body.append([r.section, r.quantity, f"{r.paper:.5g}", ours, diff, verdict])
    sec.lines += table(["section", "quantity", "paper", "ours", "ours − paper", "at least as good"], body)
    wins = sum(r.at_least_as_good is True for r in rows)
    losses = sum(r.at_least_as_good is False for r in rows)
    sec.lines += ["", f"At least as good as the paper on {wins} numbers, worse on {losses}, "
                  f"{len(rows) - wins - losses} without a direction."]
    return sec


SMOKE_TEST = ("**A smoke test (`--quick`): 2 episodes per run, 64 MPPI candidates, a 3-step optimiser and "
              "briefly trained RL policies. It checks that every section runs end to end; its numbers mean "
              "nothing beside the paper's, and the side-by-side count below is no comparison.**")


def episodes_heading(settings: Settings, key: str, store: RunStore) -> str:
    """What a section's heading adds: how many episodes its runs had (as they actually ran)."""
    counts = sorted({len(store.runs[name].results["episodes"]) for name, _ in SECTIONS[key][0](settings)
                     if name in store.runs})
    if not counts:
        return ""
    return f" — runs of {counts[0]} episodes" if len(counts) == 1 else \
        f" — runs of {', '.join(map(str, counts[:-1]))} and {counts[-1]} episodes"


def write_csv(path: Path, rows: list[Row], sections: list[str] | None = None) -> None:
    """The side-by-side CSV of ``rows``. ``sections``: those a partial reproduction (``--only``)
    ran; an existing CSV keeps its rows of the others (in the sections' order), so that
    reproducing one section does not drop the rest of a full run's table."""
    header = ["section", "quantity", "paper", "ours", "ours_minus_paper", "at_least_as_good"]
    new = [[r.section, r.quantity, r.paper, "" if r.ours is None else r.ours,
            "" if r.ours is None else r.ours - r.paper,
            "" if r.at_least_as_good is None else r.at_least_as_good] for r in rows]
    kept = []
    if sections is not None and path.is_file():
        with path.open(newline="") as f:
            old = list(csv.reader(f))
        if not old or old[0] != header:
            raise ValueError(f"{path}: not a side-by-side CSV of pdejepa reproduce (header {old[:1]}); "
                             "move it away or rerun every section")
        kept = [r for r in old[1:] if r and r[0] not in sections]
    order = {k: i for i, k in enumerate(SECTIONS)}
    body = sorted(kept + new, key=lambda r: order.get(r[0], len(order)))  # stable: a section's rows keep their order
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(body)
    files.write_text(path, buf.getvalue())


def check_report(path: Path) -> None:
    """Refuse, before any run, a --report that cannot be written or would replace another file."""
    if path.is_dir() or not path.parent.is_dir():
        why = "a directory, not a file" if path.is_dir() else f"no folder {path.parent}"
        raise ValueError(f"--report {path}: {why}")
    if path.exists():
        with open(path, "rb") as f:
            first = f.readline()
        if not first.startswith(b"# pdejepa reproduce"):
            raise FileExistsError(f"--report {path} exists and is not a pdejepa reproduce report; choose another path")


def report_path(args) -> Path:
    return args.report if args.report is not None else args.out / REPORT


def report_text(args, settings: Settings, sections: list[Section], store: RunStore, seconds: float) -> str:
    from pdejepa.eval.registry import load_model

    model, _ = load_model(settings.checkpoint)
    checkpoint = shown(Path(settings.checkpoint))
    flags = (" --quick" if settings.quick else "") + (f" --data {settings.data}" if settings.data else "")
    to = f" --report {args.report}" if args.report is not None else ""  # the whole report's, not a section's
    here = report_path(args).resolve().parent  # figure links are relative to the report
    head = [f"# pdejepa reproduce{' (quick)' if settings.quick else ''}", "",
            f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"- machine: {machine()}",
            f"- checkpoint: `{checkpoint}` (id {model.checkpoint_id[:16]}), RL policies `{shown(settings.policies)}`",
            f"- planner precision: {settings.precision}; wall time of this invocation {seconds / 60:.1f} min; "
            f"the runs' own wall times (below, reused ones from the invocation that ran them) sum to "
            f"{sum(r.seconds for r in store.runs.values()) / 60:.1f} min",
            f"- rerun: `pdejepa reproduce --checkpoint {checkpoint} --out {args.out}{flags}{to}`", ""]
    if settings.quick:
        head += [SMOKE_TEST, ""]
    body = []
    for sec in sections:
        count = episodes_heading(settings, sec.key, store) if sec.key in SECTIONS else ""
        body += [f"## {sec.title}{count}", ""]
        if sec.key in SECTIONS:
            body += [f"Rerun: `pdejepa reproduce --only {sec.key} --checkpoint {checkpoint} --out "
                     f"{args.out}{flags}`", ""]
        body += sec.lines + [""]
        body += [f"![{Path(f).stem}]({Path(os.path.relpath((args.out / f).resolve(), here)).as_posix()})"
                 for f in sec.figures] + [""]
    this = code_id()
    runs = [[n, str(len(r.results["episodes"])), f"{r.seconds:.0f}", "reused" if r.reused else "ran",
             str(r.results.get("precision")), "this" if r.code == this else (r.code or "unrecorded")[:12]]
            for n, r in store.runs.items()]
    body += ["## Runs", ""] + table(["run", "episodes", "wall time (s)", "this invocation", "precision", "code"], runs)
    other = sum(r.code != this for r in store.runs.values())
    if other:
        body += ["", f"{other} of the {len(runs)} runs were made by other code than this invocation's (the sha256 "
                 f"of the package's source, {this[:12]}; `code`); `--rerun-other-code` reruns them."]
    return "\n".join(head + body) + "\n"


def run_reproduce(args) -> int:
    tic = time.perf_counter()
    keys = selected(args.only)
    if args.data is not None and not args.data.is_file():
        raise FileNotFoundError(f"--data {args.data}: no such corpus")
    if args.report is not None:
        check_report(args.report)
    files.make_folder(args.out)
    with files.exclusive(args.out, "reproduction"):
        data = args.data
        if data is None and "aperiodic" in keys:
            data = corpus(args.out / "corpus-tiny.h5" if args.quick else PAPER_CORPUS, "tiny" if args.quick else "paper")
        policies = args.policies
        if args.retrain_rl or (args.quick and policies is None):
            policies = train_policies(args.out / "rl", QUICK_RL_STEPS if args.quick else FULL_RL_STEPS)
        settings = Settings(checkpoint=args.checkpoint, policies=policies or POLICIES, data=data, quick=args.quick,
                            precision=args.precision)
        if "native" in keys:  # before hours of other runs
            from pdejepa.eval.rl import INITIALS, META, stable_baselines3_module

            stable_baselines3_module()
            missing = [f"{a}-{i}" for a in ("ppo", "sac") for i in INITIALS if not (settings.policies / f"{a}-{i}" / META).is_file()]
            if missing:
                raise FileNotFoundError(f"no RL policies {', '.join(missing)} in {settings.policies}: pass --policies DIR, "
                                        "or --retrain-rl to train them")
        plan = planned_runs(settings, keys)
        fig_dir = args.out / "figures"
        fig_dir.mkdir(exist_ok=True)
        store = RunStore(args.out, rerun_other_code=args.rerun_other_code)
        store.start(len(plan))
        try:
            results = {name: store.get(name, ev) for name, ev in plan}
        finally:
            store.close()
        sections = [SECTIONS[k][1](settings, results, fig_dir) for k in keys]
        rows = [r for s in sections for r in s.rows]
        if rows:  # a section of the paper ran
            sections.append(side_by_side(rows))
        write_csv(args.out / CSV, rows, None if args.only is None else keys)
        files.write_text(report_path(args), report_text(args, settings, sections, store, time.perf_counter() - tic))
    print(f"{report_path(args)}: {len(sections)} sections, {len(rows)} numbers beside the paper's, "
          f"{len(plan)} runs ({sum(not r.reused for r in store.runs.values())} ran now)")
    return 0
