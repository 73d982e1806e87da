"""Tuned operating points: ``pdejepa tune``'s best settings of a point, stored beside the
checkpoint they were tuned on (CKPT/tuned/<point>.json) and bound to its id, as a probe is.

``evaluate`` and ``quickstart`` plan a point with its tuned settings where the checkpoint has
them (flags still override; ``--untuned`` keeps the registered ones), and results.json says
where each setting came from.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from pdejepa import files
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import OperatingPoint

TUNED_DIR = "tuned"
# what a tune may set; the cost's terms and weights and the target stay the point's
SOLVER_FIELDS = ("temperature", "sigma", "horizon", "samples", "iterations", "first_iterations", "noise_beta",
                 "sigma_decay", "elites", "refine_steps", "refine", "cost_from", "goal_window")


def tuned_path(checkpoint: Path, controller: str) -> Path:
    return Path(checkpoint) / TUNED_DIR / f"{controller}.json"


def check_tuned_writable(checkpoint: Path) -> None:
    """A one-line error where ``checkpoint``'s tuned points cannot be written (a read-only copy)."""
    folder = checkpoint / TUNED_DIR
    where = folder if folder.is_dir() else checkpoint
    if not os.access(where, os.W_OK):
        raise ValueError(f"cannot write a tuned point into {where} (read-only): tune a copy of the checkpoint, "
                         "or pass --no-write")


def write_tuned(checkpoint: Path, controller: str, checkpoint_id: str, point: OperatingPoint, record: dict) -> Path:
    """Write ``point``'s solver settings as ``controller``'s tuned point of ``checkpoint``."""
    settings = {k: getattr(point, k) for k in SOLVER_FIELDS}
    summary = {k: record[k] for k in ("target", "seeds", "metric", "direction", "study", "wall_seconds_this_run")}
    summary.update(trials=len(record["trials"]), best_value=record["best"]["value"])
    return files.write_json(tuned_path(checkpoint, controller), {
        "kind": "pdejepa tuned point", "controller": controller, "checkpoint_id": checkpoint_id,
        "cost": point.cost, "settings": settings, "tune": summary}, indent=1)


def load_tuned(checkpoint: Path, controller: str, checkpoint_id: str, point: OperatingPoint) -> OperatingPoint | None:
    """``point`` with the checkpoint's tuned settings for ``controller`` (None: none tuned);
    clear errors for a malformed file, another checkpoint's, or another cost's."""
    path = tuned_path(checkpoint, controller)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        if data.get("kind") != "pdejepa tuned point" or set(data["settings"]) != set(SOLVER_FIELDS):
            raise ValueError("not a tuned point of this version")
        tuned = dataclasses.replace(point, **data["settings"])
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{path} is not a readable tuned point ({e}); rerun `pdejepa tune` or delete it") from None
    if data["checkpoint_id"] != checkpoint_id:
        raise ValueError(f"{path} was tuned on checkpoint {data['checkpoint_id']!r}, not {checkpoint_id!r}; "
                         "rerun `pdejepa tune` for this checkpoint")
    if data.get("cost") != point.cost:
        raise ValueError(f"{path} was tuned for the cost {data.get('cost')!r}, not {point.cost!r}")
    return tuned


def checkpoint_id(checkpoint: str | Path) -> str:
    """The model id of a checkpoint directory, from its meta.json."""
    from pdejepa.checkpoint import read_meta

    return read_meta(Path(checkpoint))["model_sha256"]


def readout_horizon(checkpoint: Path, point: OperatingPoint) -> int | None:
    """The horizon the checkpoint's own per-step readouts of ``point``'s cost were fitted for,
    None when none of them is per step (or none is there)."""
    from pdejepa.plan.probe import stored_steps

    steps = {stored_steps(checkpoint, name) for name in point.objective.needs("readout")} - {None}
    return steps.pop() if len(steps) == 1 else None


def saved_horizons(checkpoint: Path, point: OperatingPoint) -> set[int]:
    """The horizons for which the checkpoint holds, beside its own, readouts of every one
    ``point``'s cost reads (``probe-NAME-hH``)."""
    from pdejepa.plan.probe import saved_horizons as saved

    found = [saved(checkpoint, name) for name in point.objective.needs("readout")]
    return set.intersection(*found) if found else set()


def planned_point(point: OperatingPoint, controller: str, checkpoint: str | Path | None, solver,
                  flags: dict, untuned: bool = False) -> tuple[OperatingPoint, dict[str, str]]:
    """The point a latent controller plans, and where each solver setting came from: the
    registered point (its horizon that of the checkpoint's per-step readouts, which read that
    many steps only, unless readouts for its own are saved beside them), its tuned settings for
    ``checkpoint`` (unless ``untuned``), the solver preset ``solver`` (a point -> point map) on
    top, then the command line's ``flags``."""
    source = dict.fromkeys(SOLVER_FIELDS, "registered")
    if checkpoint is not None:
        from pdejepa.model.world_model import resolve_checkpoint

        ckpt = resolve_checkpoint(checkpoint)
        fitted = readout_horizon(ckpt, point) if ckpt.is_dir() else None
        horizon = point.horizon or MPPIConfig.horizon
        if fitted not in (None, horizon) and horizon not in saved_horizons(ckpt, point):
            point, source["horizon"] = dataclasses.replace(point, horizon=fitted), "readout"
        if not untuned and tuned_path(ckpt, controller).is_file():  # (a missing checkpoint is the loader's to name)
            point = load_tuned(ckpt, controller, checkpoint_id(ckpt), point)
            source = dict.fromkeys(SOLVER_FIELDS, "tuned")
    preset = solver(point)
    source.update({k: "solver preset" for k in SOLVER_FIELDS if getattr(preset, k) != getattr(point, k)})
    given = {k: v for k, v in flags.items() if v is not None}
    source.update({k: "flag" for k in given if k in source})
    if "samples" in given and "elites" not in given and preset.elites and preset.elites >= given["samples"]:
        # fewer candidates than the carried elites of the point below: keep their share
        share = preset.elites / (preset.samples or MPPIConfig.n_samples)
        given["elites"] = min(given["samples"] - 1, max(1, round(share * given["samples"])))
        source["elites"] = f"kept its share of --samples ({source['elites']})"
    return dataclasses.replace(preset, **given), source
