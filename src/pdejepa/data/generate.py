"""Generate a corpus file safely: one writer, resumable, atomic, never clobbering a finished file.

A generation holds the output's lock (``files.exclusive``) from start to end, so a second
writer of the same ``OUT`` is refused before it touches anything. The file is written as
``OUT.partial`` chunk by chunk; each chunk's content depends only on (config, seed, chunk
index) and the process's arithmetic (``numerics.py``), so a rerun after Ctrl-C or a kill
continues the partial file and ends bit-identical to an uninterrupted run. A partial that is
not one of this config is replaced (and the reason printed); one that cannot be continued for
any other reason (open in another process, refused by the OS, computed with other numerics) is
left alone and the run refused. Only a finished, fsynced file is renamed onto ``OUT``
(atomically), so ``OUT`` is always either a valid corpus or absent (or the previous corpus,
with ``force``, until the new one is done).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import h5py
from tqdm import tqdm

from pdejepa import files
from pdejepa.data import storage
from pdejepa.data.config import DataConfig
from pdejepa.data.plan import Layout, layout
from pdejepa.problem import get_problem
from pdejepa.threads import choose_threads, torch_threads


def partial_path(out: str | Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".partial")


def generate(config: DataConfig, out: str | Path, force: bool = False, progress: bool = True,
             *, threads: int | None = 1) -> Path:
    """Write the corpus described by ``config`` (its problem's trajectories, simulated by the
    problem's plant) to ``out`` and return its path. One torch thread by default: on a shared
    2-core machine it was ~9x faster than two competing with other jobs (17k vs 2k native
    steps/s at B=256, the cavity)."""
    out = Path(out).resolve() if Path(out).is_symlink() else Path(out)  # a link is written through, not replaced
    if threads is not None:
        choose_threads(threads)  # 1 .. four per core, or a one-line error
    if out.is_dir():
        raise IsADirectoryError(f"{out} is a directory; give the corpus file's path, e.g. {out / 'corpus.h5'}")
    files.check_not_in_checkpoint(out, "a corpus")
    with files.exclusive(out, "corpus"):
        if out.exists() and not force:
            raise FileExistsError(f"{out} already exists; pass --force (force=True) to overwrite it")
        with torch_threads(threads):
            return _generate(config, out, progress)


def _open_partial(partial: Path, config: DataConfig, lay: Layout, ns,
                  fingerprint: dict) -> tuple[h5py.File, int]:
    """The partial file to write and its finished chunks: the existing one when it can be
    continued, a new one when it is not a partial of this config (said on stderr); any other
    failure raises, leaving it as it is."""
    if partial.exists():
        try:
            return storage.resume(partial, config, lay, ns, fingerprint)
        except storage.NotResumable as why:
            print(f"{partial} cannot be continued ({why}); starting over", file=sys.stderr)
            partial.unlink()
    return storage.create(partial, config, lay, ns, fingerprint), 0


def _generate(config: DataConfig, out: Path, progress: bool) -> Path:
    partial = partial_path(out)
    lay = layout(config)
    plant = get_problem(config.problem).make_plant()
    f, done = _open_partial(partial, config, lay, plant.config, plant.numerics())
    _write_chunks(f, done, config, lay, plant, out.name, progress)
    try:
        f.attrs["labels_crc"] = storage.labels_crc(partial, f)
        f.attrs["complete"] = True
        f.flush()
    finally:
        f.close()
    files.fsync(partial)
    os.replace(partial, out)
    files.fsync(out.parent)  # makes the rename itself durable
    return out


def _write_chunks(f: h5py.File, done: int, config: DataConfig, lay: Layout, plant, name: str, progress: bool) -> None:
    """Simulate and write the chunks after the first ``done``; a write error (a full disk, a file
    that an earlier failed write damaged) is a one-line error naming the file and what to do. The
    file is closed where anything fails."""
    try:
        already = lay.chunks[done - 1][1] if done else 0
        with tqdm(total=config.n_trajectories, initial=already, unit="traj", desc=f"generating {name}",
                  disable=not progress, smoothing=0.1) as bar:
            for c in range(done, len(lay.chunks)):
                plan = plant.draw_chunk(config, c, lay)
                frames, actions = plant.simulate_chunk(plan)
                try:
                    storage.write_chunk(f, c, plan, frames, actions)
                except (RuntimeError, OSError) as e:  # HDF5's write errors
                    raise OSError(f"writing {f.filename} failed ({str(e).splitlines()[0]}); its {c} finished chunks "
                                  "are kept: if the disk is full, free space and rerun to continue"
                                  + (f"; if a rerun fails the same way, delete {f.filename} to start over"
                                     if c == done else "")) from None
                bar.update(len(plan.actions))
    except BaseException:
        f.close()
        raise
