"""The corpus's HDF5 layout: creating, resuming, writing chunks and validating a file.

One file, datasets indexed by trajectory: ``fields`` (N, 200, 21, 21, 2) float32 and
``actions`` (N, 199) float32, chunked one trajectory per chunk and LZF-compressed (with the
byte shuffle: 1.44x smaller, ~2.4x faster to write than gzip level 1); ``family``,
``init_kind``, ``split``, ``parent``, ``branch_step``, ``redraws`` (N,) ints; ``chunk_crc``
(one CRC32 per generation chunk, checked when a partial file is resumed). Attributes: the
``DataConfig`` and ``NSConfig`` as JSON, the package version, the family / initial-condition
/ split names, ``chunks_done`` and ``complete``.
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from pathlib import Path

import h5py
import numpy as np

import pdejepa
from pdejepa.data.config import FAMILIES, INIT_KINDS, SPLITS, DataConfig
from pdejepa.data.plan import ChunkPlan, Layout
from pdejepa.envs.ns2d import NSConfig

FORMAT = "pdejepa-trajectories"
FORMAT_VERSION = 1
PER_TRAJECTORY = ("family", "init_kind", "split", "parent", "branch_step", "redraws")


def _identity(cfg: DataConfig, ns: NSConfig) -> dict[str, str | int]:
    """The attributes a resumable partial file must carry to be continued."""
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "config": cfg.to_json(),
            "simulator": json.dumps(dataclasses.asdict(ns), sort_keys=True),
            "version": pdejepa.__version__}


def _crc(frames: np.ndarray, actions: np.ndarray) -> int:
    return zlib.crc32(actions.tobytes(), zlib.crc32(frames.tobytes()))


def create(path: Path, cfg: DataConfig, lay: Layout, ns: NSConfig) -> h5py.File:
    n = cfg.n_trajectories
    f = h5py.File(path, "w")
    f.create_dataset("fields", (n, ns.n_frames) + ns.field_shape, np.float32,
                     chunks=(1, ns.n_frames) + ns.field_shape, compression="lzf", shuffle=True)
    f.create_dataset("actions", (n, ns.n_steps), np.float32, chunks=(1, ns.n_steps),
                     compression="lzf", shuffle=True)
    for name, dtype in zip(PER_TRAJECTORY, (np.int8, np.int8, np.int8, np.int64, np.int64, np.int32)):
        f.create_dataset(name, (n,), dtype)
    f["split"][:] = lay.split
    f["parent"][:] = lay.parent
    f.create_dataset("chunk_crc", (len(lay.chunks),), np.uint32)
    f.attrs.update(_identity(cfg, ns))
    f.attrs.update(family_names=json.dumps(FAMILIES), init_kind_names=json.dumps(INIT_KINDS),
                   split_names=json.dumps(SPLITS), chunks_done=0, complete=False)
    f.flush()
    return f


def resume(path: Path, cfg: DataConfig, lay: Layout, ns: NSConfig) -> tuple[h5py.File, int] | None:
    """Reopen a partial file written for exactly this config, simulator and package version,
    with its finished chunks' CRCs intact; ``None`` when it cannot be continued."""
    try:
        f = h5py.File(path, "r+")
    except OSError:
        return None
    try:
        ident = _identity(cfg, ns)
        done = int(f.attrs.get("chunks_done", -1))
        if any(f.attrs.get(k) != v for k, v in ident.items()) or not 0 <= done <= len(lay.chunks):
            raise ValueError("foreign partial file")
        for c in range(done):
            lo, hi = lay.chunks[c]
            if _crc(f["fields"][lo:hi], f["actions"][lo:hi]) != f["chunk_crc"][c]:
                raise ValueError("corrupt chunk")
        return f, done
    except (ValueError, KeyError, OSError):
        f.close()
        return None


def write_chunk(f: h5py.File, chunk: int, plan: ChunkPlan, frames: np.ndarray) -> None:
    """Write one chunk, then (after its data is flushed) count it as done."""
    lo, hi = plan.start, plan.start + len(plan.actions)
    actions = plan.actions.astype(np.float32)
    f["fields"][lo:hi] = frames
    f["actions"][lo:hi] = actions
    for name in PER_TRAJECTORY:
        if name not in ("split", "parent"):
            f[name][lo:hi] = getattr(plan, name)
    f["chunk_crc"][chunk] = _crc(frames, actions)
    f.flush()
    f.attrs["chunks_done"] = chunk + 1
    f.flush()


def open_corpus(path: str | Path) -> h5py.File:
    """Open a finished corpus read-only, or raise a ``ValueError`` that names the file and
    says what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no corpus file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"{path} is not a readable HDF5 file (truncated or corrupt?): {e}") from e
    try:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path} is not a pdejepa trajectory corpus (no format={FORMAT!r} attribute)")
        if f.attrs.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path} has corpus format version {f.attrs.get('format_version')}, "
                             f"this package reads {FORMAT_VERSION}")
        if not f.attrs.get("complete", False):
            raise ValueError(f"{path} is an incomplete corpus (its generation did not finish)")
        missing = [k for k in ("fields", "actions") + PER_TRAJECTORY if k not in f]
        if missing:
            raise ValueError(f"{path} lacks the dataset(s) {', '.join(missing)}")
        n, ns = f["actions"].shape[0], NSConfig(**json.loads(f.attrs["simulator"]))
        expected = {"fields": (n, ns.n_frames) + ns.field_shape, "actions": (n, ns.n_steps)}
        expected.update({k: (n,) for k in PER_TRAJECTORY})
        bad = [f"{k} {f[k].shape} (expected {s})" for k, s in expected.items() if f[k].shape != s]
        if bad:
            raise ValueError(f"{path} has inconsistent dataset shapes: {'; '.join(bad)}")
    except ValueError:
        f.close()
        raise
    except (KeyError, TypeError) as e:
        f.close()
        raise ValueError(f"{path} has malformed attributes: {e}") from e
    return f
