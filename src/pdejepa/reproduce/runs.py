"""The reproduction's evaluations, each in DIR/runs/<name>/, reused when already done.

A run is an ordinary :class:`~pdejepa.eval.evaluation.Evaluation` (same results.json as
``pdejepa evaluate``). Beside its results the store writes ``run.json``: the run's configuration
(everything that decides the results: the evaluation's fields, the target's schedule hash, the
checkpoint's and policy's weight hashes instead of their paths) and its wall time. A run whose
results and identical configuration exist is reused, so a killed reproduction continues where
it stopped; one with another configuration is rerun, never mixed. run.json also names the code
that ran it (:func:`code_id`): a run of other code is reused but shown as such in the report,
and rerun with ``rerun_other_code`` (``pdejepa reproduce --rerun-other-code``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from pdejepa import files
from pdejepa.eval import report
from pdejepa.eval.evaluation import Evaluation, run_evaluation
from pdejepa.eval.registry import reads_checkpoint

RUN_META = "run.json"


@functools.lru_cache(maxsize=None)
def code_id() -> str:
    """The sha256 of this package's source (each .py file's path and bytes), which decides a
    run's results beside its configuration."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _weights_id(path: str | None, horizon: int | None = None):
    """What identifies a policy's weights or a checkpoint's weights and the probes a plan of
    ``horizon`` steps can read: its own, and those saved for that horizon (None without one)."""
    if path is None:
        return None
    from pdejepa.checkpoint import read_meta
    from pdejepa.eval.rl import META
    from pdejepa.model.world_model import resolve_checkpoint
    from pdejepa.plan.probe import readout_files

    p = Path(path)
    if (p / META).is_file():
        return files.read_json(p / META)["weights_sha256"]
    ckpt = resolve_checkpoint(p)
    probes = {q.name: files.sha256_file(q) for q in readout_files(ckpt, horizon)}  # they hash their weights
    return {"model": read_meta(ckpt)["model_sha256"], "probes": probes}


def configuration(ev: Evaluation) -> dict:
    """What decides ``ev``'s results, as JSON (paths replaced by what they hold)."""
    out = {f.name: getattr(ev, f.name) for f in dataclasses.fields(ev)
           if f.name not in ("target", "checkpoint", "optimum")}
    out = {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in out.items()}
    out["seeds"] = list(ev.seeds)
    out["target"] = {"name": ev.target.name,
                     "actions_sha256": hashlib.sha256(ev.target.actions.tobytes()).hexdigest()}
    horizon = ev.point.horizon if ev.point is not None else None
    out["weights"] = _weights_id(ev.checkpoint, horizon) if reads_checkpoint(ev.controller, ev.problem) else None
    out["optimum"] = ev.optimum  # the name of a run of the same store (RunStore adds its configuration)
    return files.json_safe(out)


PROVENANCE = ("settings_source",)  # recorded with a run, but what they say is already in its other fields


def deciding(config: dict) -> dict:
    """The part of a stored or planned configuration that decides the results: without the
    provenance fields, and without the weights of a controller that reads no checkpoint (stores
    written before either rule still compare equal)."""
    out = {k: v for k, v in config.items() if k not in PROVENANCE}
    if not reads_checkpoint(out["controller"], out["problem"]):
        out.pop("weights", None)
    if isinstance(out.get("optimum"), dict):  # the optimum run's own configuration
        out["optimum"] = {**out["optimum"], "config": deciding(out["optimum"]["config"])}
    return out


@dataclass
class Run:
    name: str
    results: dict  # results.json as written
    seconds: float  # wall time of the evaluation that wrote it
    reused: bool
    code: str | None = None  # code_id() of the code that ran it (None: a store written before it was recorded)


def _reusable(out: Path, config: dict) -> tuple[dict, dict] | None:
    """The run.json and results of run folder ``out`` when they may stand for ``config``'s: written for
    it (its deciding fields), well-formed, and beside the results.json it records (by its SHA-256;
    in a store written before that was recorded, results of the configuration's controller,
    problem, target and seeds). None otherwise, and the run is rerun: a hand-edited or replaced
    results.json never passes for the configuration's."""
    meta_path, results_path = out / RUN_META, out / report.RESULTS
    if not (meta_path.is_file() and results_path.is_file()):
        return None
    try:
        meta = files.read_json(meta_path)
        res = report.load_results(results_path)
    except (ValueError, OSError):
        return None
    stored = meta.get("config") if isinstance(meta, dict) else None
    if not (isinstance(stored, dict) and {"controller", "problem"} <= stored.keys()
            and deciding(stored) == deciding(config)):
        return None
    seconds, code = meta.get("seconds"), meta.get("code")
    if (isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds)
            or seconds < 0 or not (code is None or isinstance(code, str))):
        return None
    digest = meta.get("results_sha256")
    if digest is not None:
        return (meta, res) if files.sha256_file(results_path) == digest else None
    same = (res.get("controller") == config["controller"] and res.get("problem") == config["problem"]
            and res.get("target") == config["target"]["name"]
            and [e["seed"] for e in res["episodes"]] == config["seeds"])
    return (meta, res) if same else None


class RunStore:
    """DIR/runs: evaluations by name, reused or (re)run, one line each on stderr."""

    def __init__(self, root: Path, progress: bool = True, rerun_other_code: bool = False) -> None:
        self.root = Path(root) / "runs"
        self.progress = progress
        self.rerun_other_code = rerun_other_code
        self.runs: dict[str, Run] = {}
        self.configs: dict[str, dict] = {}
        self._bar = None

    def path(self, name: str) -> Path:
        return self.root / name

    def start(self, total: int) -> None:
        """A progress bar over ``total`` runs, with an ETA."""
        self._bar = tqdm(total=total, desc="reproduce", unit="run", disable=not self.progress)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def get(self, name: str, ev: Evaluation) -> dict:
        """The results of ``ev`` under ``name``: the stored ones when their configuration is
        ``ev``'s, else a fresh evaluation (replacing a run of another configuration)."""
        if name in self.runs:
            return self.runs[name].results
        out, config = self.path(name), configuration(ev)
        if ev.optimum is not None:  # regret is scored against it: its configuration decides these results too
            if ev.optimum not in self.configs:
                raise ValueError(f"run {name} needs the optimum run {ev.optimum} first")
            config["optimum"] = {"run": ev.optimum, "config": self.configs[ev.optimum]}
        self.configs[name] = config
        meta, stored = out / RUN_META, _reusable(out, config)
        reused = stored is not None
        code = stored[0].get("code") if reused else code_id()
        if reused and self.rerun_other_code and code != code_id():
            reused, code = False, code_id()
        if reused:
            results, seconds = stored[1], float(stored[0]["seconds"])
        else:
            meta.unlink(missing_ok=True)  # a half-done rerun must not pass for the old configuration
            tic = time.perf_counter()
            if ev.optimum is not None:  # a run of this store, by name
                ev = dataclasses.replace(ev, optimum=str(self.path(ev.optimum)))
            run_evaluation(ev, out, force=True, plots=False, progress=False)
            seconds = time.perf_counter() - tic
            results = report.load_results(out)
            files.write_json(meta, {"config": config, "seconds": seconds, "code": code,
                                    "results_sha256": files.sha256_file(out / report.RESULTS)})
        self.runs[name] = Run(name, results, seconds, reused, code)
        line = f"{name}: {'reused' if reused else f'{seconds:.0f} s'} ({len(ev.seeds)} episodes)"
        if self._bar is not None:
            self._bar.update(1)
            self._bar.write(line)
        return results
