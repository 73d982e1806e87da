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
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

from pdejepa import files
from pdejepa.problem import DEFAULT
from pdejepa.checkpoint import COMMITTED, read_meta
from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
from pdejepa.reproduce.report import shown
from pdejepa.reproduce.runs import RunStore, code_id, configuration
from pdejepa.reproduce.sections import SECTIONS, Row, Section, Settings, table

REPORT, CSV = "REPORT.md", "paper_vs_ours.csv"
CSV_HEADER = ["section", "quantity", "paper", "ours", "ours_minus_paper", "at_least_as_good"]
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


def side_by_side(rows: list[list[str]]) -> Section:
    """The side-by-side table of ``rows``, as the CSV holds them (so that a partial reproduction
    shows the numbers it kept beside those it ran)."""
    sec = Section("side-by-side", "11. Side by side: every number the paper reports")
    body = []
    for section, quantity, paper, ours, diff, verdict in rows:
        body.append([section, quantity, f"{float(paper):.5g}", f"{float(ours):.5g}" if ours else "n/a",
                     f"{float(diff):+.4g}" if diff else "", {"True": "yes", "False": "no"}.get(verdict, "—")])
    sec.lines += table(["section", "quantity", "paper", "ours", "ours − paper", "at least as good"], body)
    wins = sum(r[5] == "True" for r in rows)
    losses = sum(r[5] == "False" for r in rows)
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
    new = [[r.section, r.quantity, r.paper, "" if r.ours is None else r.ours,
            "" if r.ours is None else r.ours - r.paper,
            "" if r.at_least_as_good is None else r.at_least_as_good] for r in rows]
    kept = []
    if sections is not None and path.is_file():
        kept = [r for r in read_csv(path) if r[0] not in sections]
    order = {k: i for i, k in enumerate(SECTIONS)}
    body = sorted(kept + new, key=lambda r: order.get(r[0], len(order)))  # stable: a section's rows keep their order
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    w.writerows(body)
    files.write_text(path, buf.getvalue())


def read_csv(path: Path) -> list[list[str]]:
    """The rows of a side-by-side CSV, refused when it is not one."""
    with path.open(newline="") as f:
        old = list(csv.reader(f))
    if not old or old[0] != CSV_HEADER:
        raise ValueError(f"{path}: not a side-by-side CSV of pdejepa reproduce (header {old[:1]}); "
                         "move it away or rerun every section")
    return [r for r in old[1:] if r]


def _same_path(written: str | None, path: str | Path) -> bool:
    """Whether a path a report wrote (relative to the folder it was run from, or absolute) is
    ``path``: the same text, or the same file from here."""
    return written is not None and (written == str(path) or Path(written).resolve() == Path(path).resolve())


@dataclass
class Earlier:
    """What a partial reproduction (``--only``) keeps of the report it replaces: the text of each
    section it does not run (by key), the runs table's rows and the header's date and code."""

    sections: dict[str, str] = field(default_factory=dict)
    runs: list[list[str]] = field(default_factory=list)
    date: str = ""
    code: str = ""

    @classmethod
    def read(cls, path: Path, keys: list[str], checkpoint: str, quick: bool, out: Path = Path("out/reproduce"),
             model_id: str | None = None, precision: str = "auto") -> "Earlier":
        """``path``'s sections other than ``keys``; refused when they are of another reproduction
        than this one (another checkpoint path or weights, scale ``quick``, run store ``out`` or
        planner precision), which would mix two in one report."""
        if not path.is_file():
            return cls()
        blocks = re.split(r"(?m)^(?=## )", path.read_text())
        head = dict(re.findall(r"(?m)^- (date|code): (\S+)", blocks[0]))
        kept = cls(date=head.get("date", ""), code=head.get("code", ""))
        ran_by = {"weights": re.search(r"(?m)^- checkpoint: .*\(id ([0-9a-f]+)\)", blocks[0]),
                  "precision": re.search(r"(?m)^- planner precision: ([a-z0-9]+);", blocks[0])}
        for block in blocks[1:]:
            key = re.search(r"(?m)^Rerun: `pdejepa reproduce --only (\S+) ", block)
            if key and key.group(1) in SECTIONS and key.group(1) not in keys:
                line = block[key.start():block.index("\n", key.start())]
                given = dict(re.findall(r" --(checkpoint|out) (\S+?)(?=[ `])", line))
                if (not _same_path(given.get("checkpoint"), checkpoint) or not _same_path(given.get("out"), out)
                        or ("--quick" in line) != quick):
                    raise ValueError(f"--only: {path} holds sections of another reproduction ({line}); rerun every "
                                     "section, or write this one elsewhere (--report)")
                kept.sections[key.group(1)] = block
            elif block.startswith("## Runs\n"):
                rows = [[c.strip() for c in ln.strip().strip("|").split("|")]
                        for ln in block.splitlines() if ln.startswith("| ")][1:]  # past the header row
                if any(len(r) < 5 or not re.fullmatch(r"[0-9]+", r[2]) for r in rows):
                    raise ValueError(f"--report {path}: its runs table is not a reproduce report's; choose another path")
                kept.runs = [kept.run_row(r) for r in rows]
        mine = {"weights": model_id, "precision": precision}
        other = [f"{k} {m.group(1)}, not {mine[k]}" for k, m in ran_by.items()
                 if kept.sections and mine[k] is not None and (m is None or m.group(1) != mine[k])]
        if other:
            raise ValueError(f"--only: {path} was made with other {'; '.join(other)}; rerun every section, or write "
                             "this one elsewhere (--report)")
        return kept

    def run_row(self, cells: list[str]) -> list[str]:
        """A runs-table row as kept: run, episodes, wall time, "kept", precision, and its code's id
        ("this" there meant the earlier invocation's; "unrecorded" where it named none)."""
        code = cells[5] if len(cells) > 5 else ""
        return [*cells[:3], "kept", cells[4], (self.code if code == "this" else code) or "unrecorded"]


def model_id(checkpoint: str) -> str:
    """The first 16 hex digits of a checkpoint's weights' id, as the report's header shows it."""
    from pdejepa.model.world_model import resolve_checkpoint

    return read_meta(resolve_checkpoint(checkpoint))["model_sha256"][:16]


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


def report_text(args, settings: Settings, sections: list[Section], store: RunStore, seconds: float,
                earlier: Earlier) -> str:
    """The report: ``sections`` as they ran, in the sections' order with those ``earlier`` kept
    (``--only``), and one runs table of both."""
    from pdejepa.eval.registry import load_model

    model, _ = load_model(settings.checkpoint)
    checkpoint = shown(Path(settings.checkpoint))
    flags = "".join([" --quick" if settings.quick else "", f" --data {settings.data}" if settings.data else "",
                     f" --policies {shown(args.policies)}" if args.policies is not None else "",
                     " --retrain-rl" if args.retrain_rl else "",
                     f" --precision {settings.precision}" if settings.precision != "auto" else "",
                     f" --threads {args.threads}" if args.threads is not None else ""])  # all that decides results
    to = f" --report {args.report}" if args.report is not None else ""  # the whole report's, not a section's
    here = report_path(args).resolve().parent  # figure links are relative to the report
    this = code_id()
    kept_names = {name for name, _ in planned_runs(settings, list(earlier.sections))} - set(store.runs)
    kept_runs = [[*row[:5], "this" if row[5] == this[:12] else row[5]] for row in earlier.runs if row[0] in kept_names]
    wall = sum(r.seconds for r in store.runs.values()) + sum(float(r[2]) for r in kept_runs)
    head = [f"# pdejepa reproduce{' (quick)' if settings.quick else ''}", "",
            f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"- machine: {machine()}",
            f"- code: {this[:12]} (the sha256 of the package's source; the runs table's `code`)",
            f"- checkpoint: `{checkpoint}` (id {model.checkpoint_id[:16]}), RL policies `{shown(settings.policies)}`",
            f"- planner precision: {settings.precision}; wall time of this invocation {seconds / 60:.1f} min; "
            f"the runs' own wall times (below, reused ones from the invocation that ran them) sum to "
            f"{wall / 60:.1f} min",
            f"- rerun: `pdejepa reproduce --checkpoint {checkpoint} --out {args.out}{flags}{to}`", ""]
    if earlier.sections:
        ran = ", ".join(sec.key for sec in sections if sec.key in SECTIONS)
        head[-1:-1] = [f"- this invocation ran {ran} (`--only`); {', '.join(earlier.sections)} are kept, with "
                       f"their runs, from the report it replaced (dated {earlier.date or 'unrecorded'})"]
    if settings.quick:
        head += [SMOKE_TEST, ""]
    ran = {sec.key: sec for sec in sections}
    body = []
    for key in [*SECTIONS, "side-by-side"]:
        if key in earlier.sections:
            body += earlier.sections[key].removesuffix("\n").split("\n")
            continue
        if key not in ran:
            continue
        sec = ran[key]
        count = episodes_heading(settings, sec.key, store) if sec.key in SECTIONS else ""
        body += [f"## {sec.title}{count}", ""]
        if sec.key in SECTIONS:
            body += [f"Rerun: `pdejepa reproduce --only {sec.key} --checkpoint {checkpoint} --out "
                     f"{args.out}{flags}`", ""]
        body += sec.lines + [""]
        body += [f"![{Path(f).stem}]({Path(os.path.relpath((args.out / f).resolve(), here)).as_posix()})"
                 for f in sec.figures] + [""]
    runs = [[n, str(len(r.results["episodes"])), f"{r.seconds:.0f}", "reused" if r.reused else "ran",
             str(r.results.get("precision")), "this" if r.code == this else (r.code or "unrecorded")[:12]]
            for n, r in store.runs.items()] + kept_runs
    body += ["## Runs", ""] + table(["run", "episodes", "wall time (s)", "this invocation", "precision", "code"], runs)
    other = sum(r[5] != "this" for r in runs)
    if other:
        body += ["", f"{other} of the {len(runs)} runs were made by other code than this invocation's (the sha256 "
                 f"of the package's source, {this[:12]}; `code`); `--rerun-other-code` reruns them."]
    return "\n".join(head + body) + "\n"


def run_reproduce(args) -> int:
    tic = time.perf_counter()
    keys = selected(args.only)
    if args.data is not None:  # the corpus the checkpoint's audit reads: of the checkpoint's problem
        if not args.data.is_file():
            raise FileNotFoundError(f"--data {args.data}: no such corpus")
        from pdejepa.data.dataset import TrajectoryDataset
        from pdejepa.model.config import ModelConfig
        from pdejepa.model.world_model import resolve_checkpoint

        held = TrajectoryDataset(args.data, in_memory=False).config.problem
        trained = ModelConfig.from_dict(read_meta(resolve_checkpoint(args.checkpoint))["model_config"]).problem
        if held != trained:
            raise ValueError(f"--data {args.data} is a {held} corpus; the checkpoint's audit reads a {trained} one")
    if args.report is not None:
        check_report(args.report)
    earlier = Earlier() if args.only is None else \
        Earlier.read(report_path(args), keys, shown(Path(args.checkpoint)), args.quick, args.out,
                     model_id(args.checkpoint), args.precision)  # before any run
    own = args.out / REPORT
    if own.is_file() and own.resolve() != report_path(args).resolve():  # DIR's runs, figures and CSV are its report's
        try:
            Earlier.read(own, [], shown(Path(args.checkpoint)), args.quick, args.out, model_id(args.checkpoint),
                         args.precision)
        except ValueError as e:
            raise ValueError(f"--out {args.out} holds {REPORT} of another reproduction, whose runs, figures and {CSV} "
                             f"this one would replace: write it into another --out ({e})") from None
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
        write_csv(args.out / CSV, rows, None if args.only is None else keys)
        shown_rows = [r for r in read_csv(args.out / CSV) if r[0] in keys or r[0] in earlier.sections]
        if shown_rows:  # a section of the paper is in the report
            sections.append(side_by_side(shown_rows))
        files.write_text(report_path(args), report_text(args, settings, sections, store, time.perf_counter() - tic,
                                                        earlier))
    print(f"{report_path(args)}: {len(sections)} sections, {len(rows)} numbers beside the paper's, "
          f"{len(plan)} runs ({sum(not r.reused for r in store.runs.values())} ran now)")
    return 0
