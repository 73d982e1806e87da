"""Generate a corpus file safely: resumable, atomic, never clobbering a finished file.

The file is written as ``OUT.partial`` chunk by chunk; each chunk's content depends only on
(config, seed, chunk index), so a rerun after Ctrl-C or a kill continues the partial file
(if its stored config, simulator and version match and its finished chunks check out) and
ends bit-identical to an uninterrupted run; anything else restarts from scratch. Only a
finished, flushed file is renamed onto ``OUT`` (atomically), so ``OUT`` is always either a
valid corpus or absent (or the previous corpus, with ``force``, until the new one is done).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from pdejepa.data import storage
from pdejepa.data.config import DataConfig
from pdejepa.data.plan import draw_chunk, layout
from pdejepa.data.simulate import branching_rollout
from pdejepa.envs.ns2d import DEFAULT_CONFIG, NSConfig


def partial_path(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run with ``n`` intra-op threads (``None``: leave torch's setting). On a shared 2-core
    machine one thread is ~9x faster than two competing with other jobs (measured: 17k vs
    2k native steps/s at B=256), so generation defaults to one."""
    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def generate(config: DataConfig, out: str | Path, force: bool = False, progress: bool = True,
             *, threads: int | None = 1, ns: NSConfig = DEFAULT_CONFIG) -> Path:
    """Write the corpus described by ``config`` to ``out`` and return its path."""
    out = Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out} already exists; pass --force (force=True) to overwrite it")
    with torch_threads(threads):
        return _generate(config, out, progress, ns)


def _generate(config: DataConfig, out: Path, progress: bool, ns: NSConfig) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = partial_path(out)
    lay = layout(config)
    resumed = storage.resume(partial, config, lay, ns) if partial.exists() else None
    f, done = resumed or (storage.create(partial, config, lay, ns), 0)
    try:
        already = lay.chunks[done - 1][1] if done else 0
        with tqdm(total=config.n_trajectories, initial=already, unit="traj", desc=f"generating {out.name}",
                  disable=not progress, smoothing=0.1) as bar:
            for c in range(done, len(lay.chunks)):
                plan = draw_chunk(config, c, lay, ns)
                local_parent = np.where(plan.parent >= 0, plan.parent - plan.start, -1)
                frames = branching_rollout(plan.fields0, plan.actions, local_parent, plan.branch_step, ns)
                storage.write_chunk(f, c, plan, frames)
                bar.update(len(plan.actions))
        f.attrs["complete"] = True
        f.flush()
    finally:
        f.close()
    with open(partial, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(partial, out)
    return out
