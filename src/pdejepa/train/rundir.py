"""A training run's directory: one writer at a time, what a rerun resumes from, and pruning.

A run directory holds ``metrics.jsonl``, ``config.json``, ``tb/`` and the checkpoints
``latest``, ``best`` and ``step_NNNNNNN``. The training process holds its lock
(:func:`pdejepa.files.exclusive`), so a second run into the same directory is refused before
it touches anything. A rerun resumes from the newest intact checkpoint (both hashes verified)
among ``latest``, ``best``, ``step_*`` and the ``.NAME.old`` that a save killed between its
two renames leaves; a directory with a run's history (metrics records, checkpoints) but no
intact checkpoint is refused, never restarted over. What a killed write leaves behind
(``.NAME.*.tmp*``) is removed at start.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from pdejepa.checkpoint import check_replaceable, load_checkpoint, read_meta
from pdejepa.model.config import ModelConfig

OWN_FILES = ("latest", "best", "step_*", "metrics.jsonl", "config.json")  # what a training run writes


def periodic(run_dir: Path) -> dict[int, Path]:
    """The ``step_NNNNNNN`` checkpoint directories by step."""
    found = {}
    for p in run_dir.glob("step_*"):
        if p.is_dir() and p.name[5:].isdigit():
            found[int(p.name[5:])] = p
    return found


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoint directories: latest, best, step_* (newest first), each followed by
    its .NAME.old."""
    names = ["latest", "best"] + [p.name for _, p in sorted(periodic(run_dir).items(), reverse=True)]
    names += sorted({p.name[1:-len(".old")] for p in run_dir.glob(".*.old")} - set(names))
    return [run_dir / n for name in names for n in (name, f".{name}.old") if (run_dir / n).is_dir()]


def history(run_dir: Path) -> list[str]:
    """What of a training run lies in ``run_dir``: metrics records and checkpoint directories."""
    metrics = run_dir / "metrics.jsonl"
    found = ["metrics.jsonl"] if metrics.is_file() and metrics.read_text().strip() else []
    return found + [p.name for p in checkpoints(run_dir)]


def resume_point(run_dir: Path):
    """``(path, weights, meta, train_state)`` of the newest intact checkpoint; None for a
    directory without a run; ValueError for a run's history without an intact checkpoint."""
    broken, dated = {}, []
    for path in checkpoints(run_dir):
        try:
            step = read_meta(path, ModelConfig).get("step")
            if not isinstance(step, int) or isinstance(step, bool):
                raise ValueError(f"{path}/meta.json has no step")
            dated.append((step, path))
        except ValueError as e:
            broken[path.name] = str(e)
    for _, path in sorted(dated, key=lambda sp: -sp[0]):  # newest first; stable: latest wins a tie
        try:
            return (path, *load_checkpoint(path, with_train_state=True, config_type=ModelConfig))
        except ValueError as e:
            broken[path.name] = str(e)
    left = history(run_dir)
    if left:
        why = "".join(f"; {name}: {e}" for name, e in broken.items())
        raise ValueError(f"{run_dir} holds a training run ({', '.join(left)}) but no intact checkpoint to "
                         f"resume from{why}. Nothing was changed: move it away or train into another --out")
    return None


def remove_temporaries(run_dir: Path) -> None:
    """Remove what killed writes of a training run left: ``.latest.*.tmp``, ``.metrics.jsonl.*.tmp.jsonl`` ..."""
    for name in OWN_FILES:
        for p in run_dir.glob(f".{name}.*.tmp*"):
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()


def prune_periodic(run_dir: Path, keep: int, current: int) -> None:
    """Keep the checkpoint of step ``current`` and the newest ``keep - 1`` older ones. A newer
    one (left by a timeline that was resumed from an earlier step) is replaced when training
    gets there, never counted. One that holds files of its own (a probe fitted into it, a tuned
    point) or is not intact is kept: pruning deletes the folder."""
    older = sorted((s, p) for s, p in periodic(run_dir).items() if s < current)
    for _, p in older[: max(0, len(older) - (keep - 1))]:
        try:
            check_replaceable(p)
        except ValueError:
            continue
        shutil.rmtree(p)
