"""The corpus's HDF5 layout: creating, resuming, writing chunks, and reading and validating a file.

One file, datasets indexed by trajectory: ``fields`` (N, T+1, *state_shape) float32 (the
cavity's: (N, 200, 21, 21, 2)) and ``actions`` (N, T) float32, chunked one trajectory per chunk and LZF-compressed (with the
byte shuffle: 1.44x smaller, ~2.4x faster to write than gzip level 1); ``family``,
``init_kind``, ``split``, ``parent``, ``branch_step``, ``redraws`` (N,) ints; ``chunk_crc``
(one CRC32 per generation chunk). Every dataset carries HDF5's fletcher32 filter, last in the
pipeline, so each stored (compressed) chunk is checked whenever it is read: a flipped bit is a
read error, which :func:`read` and :func:`read_rows` turn into a ``ValueError`` naming the file
and the trajectory, never garbage values. Attributes: the ``DataConfig`` and the problem's simulator config
(the cavity's ``NSConfig``) as JSON, the package version, the generating process's ``numerics`` (see ``numerics.py``), the
family / initial-condition / split names, ``chunks_done`` and ``complete``.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import itertools
import json
import zlib
from pathlib import Path

import h5py
import numpy as np

import pdejepa
from pdejepa import typed_config
from pdejepa.data import numerics
from pdejepa.data.config import SPLITS, DataConfig
from pdejepa.data.plan import ChunkPlan, Layout, layout
from pdejepa.files import Busy
from pdejepa.problem import DEFAULT, get_problem

FORMAT = "pdejepa-trajectories"
FORMAT_VERSION = 2  # 2: fletcher32 checksums on every dataset
PER_TRAJECTORY = ("family", "init_kind", "split", "parent", "branch_step", "redraws")
BLOCK = 64  # trajectories read at once when reading whole datasets (45 MB of fields)


class NotResumable(ValueError):
    """A partial file that is not one of this config (its message says why): start over."""


def simulator_config_type(cfg: DataConfig) -> type:
    """The dataclass of the simulator config a corpus of ``cfg``'s problem stores beside it."""
    return get_problem(cfg.problem).plant().SimulatorConfig


def _shapes(cfg: DataConfig) -> tuple[tuple[int, ...], int]:
    """(one trajectory's frames (T+1, *state_shape), its native steps T)."""
    p = get_problem(cfg.problem)
    return (p.n_steps + 1,) + p.state_shape, p.n_steps


def _identity(cfg: DataConfig, ns) -> dict[str, str | int]:
    """The attributes a partial file must carry to be continued by this config."""
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "config": cfg.to_json(),
            "simulator": json.dumps(dataclasses.asdict(ns), sort_keys=True),
            "version": pdejepa.__version__}


def crc(arrays) -> int:
    """CRC32 of the arrays' bytes, one after the other (a generation chunk: its frames, then
    its actions; either may come in blocks)."""
    crc = 0
    for a in arrays:
        crc = zlib.crc32(np.ascontiguousarray(a), crc)
    return crc


def create(path: Path, cfg: DataConfig, lay: Layout, ns, fingerprint: dict) -> h5py.File:
    """A new partial file (``path`` must not exist: an existing file is never truncated)."""
    n = cfg.n_trajectories
    frames, n_steps = _shapes(cfg)
    problem = get_problem(cfg.problem)
    f = h5py.File(path, "x")
    f.create_dataset("fields", (n,) + frames, np.float32,
                     chunks=(1,) + frames, compression="lzf", shuffle=True, fletcher32=True)
    f.create_dataset("actions", (n, n_steps), np.float32, chunks=(1, n_steps),
                     compression="lzf", shuffle=True, fletcher32=True)
    for name, dtype in zip(PER_TRAJECTORY, (np.int8, np.int8, np.int8, np.int64, np.int64, np.int32)):
        f.create_dataset(name, (n,), dtype, fletcher32=True)
    f["split"][:] = lay.split
    f["parent"][:] = lay.parent
    f.create_dataset("chunk_crc", (len(lay.chunks),), np.uint32, fletcher32=True)
    f.attrs.update(_identity(cfg, ns))
    f.attrs.update(numerics=json.dumps({**fingerprint, **numerics.settings()}, sort_keys=True),
                   family_names=json.dumps(problem.families), init_kind_names=json.dumps(problem.init_kinds),
                   split_names=json.dumps(SPLITS), chunks_done=0, complete=False)
    f.flush()
    return f


def resume(path: Path, cfg: DataConfig, lay: Layout, ns, fingerprint: dict) -> tuple[h5py.File, int]:
    """Reopen the partial file ``path`` to continue it; return it and its finished chunks.

    Raise :class:`NotResumable` when it is not a partial of exactly this config, simulator and
    package version with intact finished chunks (not HDF5, truncated, foreign, corrupt): the
    caller starts over. Anything else raises and leaves it byte for byte as it was (it is only
    read until it is known to be resumable): another process has it open (``Busy``), the OS
    refuses it (``OSError``), or it was computed with other numerics than this process's
    (``ValueError``: continuing it would mix two arithmetics in one file).
    """
    with _open(path, "r") as f:
        bad = [k for k, v in _identity(cfg, ns).items() if f.attrs.get(k) != v]
        if bad:
            raise NotResumable(f"written with another {', '.join(bad)}")
        done = int(f.attrs.get("chunks_done", -1))
        if not 0 <= done <= len(lay.chunks):
            raise NotResumable(f"chunks_done={done} does not fit its {len(lay.chunks)} chunks")
        _same_numerics(path, f, fingerprint)
        try:
            check_chunks(path, f, lay.chunks[:done])
        except (ValueError, KeyError) as e:
            raise NotResumable(str(e)) from e
    return _open(path, "r+"), done


def _open(path: Path, mode: str) -> h5py.File:
    try:
        return h5py.File(path, mode)
    except OSError as e:
        if e.errno is None:  # HDF5's own complaint about the content: no signature, truncated
            raise NotResumable(f"not a readable HDF5 file ({e})") from e
        if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise Busy(f"{path} is open in another process (HDF5 file lock); close it and rerun") from e
        raise


def _same_numerics(path: Path, f: h5py.File, fingerprint: dict) -> None:
    """Refuse to continue a partial file computed with another arithmetic than this process's."""
    try:
        stored = json.loads(f.attrs["numerics"])
    except (KeyError, ValueError) as e:
        raise NotResumable(f"no readable numerics attribute ({e})") from e
    diff = numerics.differences(stored, fingerprint)
    if diff:
        used = ", ".join(f"{k}={stored.get(k)}" if stored.get(k) is not None else f"{k} unset"
                         for k in numerics.THREAD_VARIABLES)
        raise ValueError(
            f"{path} was computed with other numerics than this process's ({'; '.join(diff)}); continuing it "
            f"would mix two arithmetics in one file. Continue it under the settings it was started with "
            f"({used}, {stored.get('cpus')} CPUs, --threads {stored.get('torch_threads')}), or delete it to start over")


def write_chunk(f: h5py.File, chunk: int, plan: ChunkPlan, frames: np.ndarray, actions: np.ndarray) -> None:
    """Write one chunk (its frames and executed actions), then (after its data is flushed)
    count it as done."""
    lo, hi = plan.start, plan.start + len(plan.actions)
    actions = actions.astype(np.float32)
    f["fields"][lo:hi] = frames
    f["actions"][lo:hi] = actions
    for name in PER_TRAJECTORY:
        if name not in ("split", "parent"):
            f[name][lo:hi] = getattr(plan, name)
    f["chunk_crc"][chunk] = crc((frames, actions))
    f.flush()
    f.attrs["chunks_done"] = chunk + 1
    f.flush()


def read(path: Path, dset: h5py.Dataset, key, row: int):
    """``dset[key]``, a selection within trajectory ``row``; a failed read (a chunk whose
    checksum does not match, or an I/O error) is a ``ValueError`` naming the file."""
    try:
        return dset[key]
    except OSError as e:
        name = dset.name.lstrip("/")
        what = f"{name} of {'generation chunk' if name == 'chunk_crc' else 'trajectory'} {row}"
        raise ValueError(f"{path} is corrupt: {what} cannot be read ({e}: a stored chunk fails its "
                         f"checksum, or the disk failed); regenerate the file") from e


def read_rows(path: Path, dset: h5py.Dataset, lo: int, hi: int) -> np.ndarray:
    """Trajectories ``lo``..``hi-1`` of ``dset``, read ``BLOCK`` at a time; a block that fails
    is read again row by row, so the error names the first corrupt trajectory."""
    out = np.empty((hi - lo,) + dset.shape[1:], dset.dtype)
    for a in range(lo, hi, BLOCK):
        b = min(a + BLOCK, hi)
        try:
            dset.read_direct(out, np.s_[a:b], np.s_[a - lo:b - lo])
        except OSError:
            for r in range(a, b):
                read(path, dset, r, r)
            raise
    return out


def check_loaded(path: Path, f: h5py.File, chunks, fields: np.ndarray, actions: np.ndarray) -> None:
    """Compare each generation chunk of the loaded ``fields`` and ``actions`` with its stored CRC32
    (no second read of the file)."""
    crcs = read_rows(path, f["chunk_crc"], 0, len(chunks))
    for c, (lo, hi) in enumerate(chunks):
        if crc((fields[lo:hi], actions[lo:hi])) != crcs[c]:
            raise ValueError(f"{path} is corrupt: trajectories {lo}..{hi - 1} (generation chunk {c}) "
                             f"do not match their CRC32 (the file was changed after generation); regenerate it")


def check_chunks(path: Path, f: h5py.File, chunks) -> None:
    """Compare each generation chunk ``(lo, hi)`` with its stored CRC32 (reading it, and so
    checking its HDF5 chunks' checksums on the way)."""
    crcs = read_rows(path, f["chunk_crc"], 0, len(chunks))
    for c, (lo, hi) in enumerate(chunks):
        blocks = (read_rows(path, f["fields"], a, min(a + BLOCK, hi)) for a in range(lo, hi, BLOCK))
        if crc(itertools.chain(blocks, [read_rows(path, f["actions"], lo, hi)])) != crcs[c]:
            raise ValueError(f"{path} is corrupt: trajectories {lo}..{hi - 1} (generation chunk {c}) "
                             f"do not match their CRC32; regenerate the file")


def labels_crc(path: Path, f: h5py.File) -> int:
    """CRC32 of the per-trajectory labels (family, initial kind, split, ...), each read through its
    checksums: stored as the ``labels_crc`` attribute when a generation finishes, and checked when
    the corpus is opened (files written before it carry none)."""
    return crc(read_rows(path, f[name], 0, f[name].shape[0]) for name in PER_TRAJECTORY)


def verify(path: str | Path) -> dict[str, int | str]:
    """Read all of corpus ``path``: every HDF5 chunk (checked against its fletcher32 checksum)
    and every generation chunk (against its CRC32). Return what was checked, or raise a
    ``ValueError`` naming what is corrupt."""
    path = Path(path)
    f, cfg, _ = open_corpus(path)
    with f:
        chunks = layout(cfg).chunks
        if chunks[-1][1] != f["actions"].shape[0] or f["chunk_crc"].shape != (len(chunks),):
            raise ValueError(f"{path} does not have the layout of its stored config")
        check_chunks(path, f, chunks)
        for name in PER_TRAJECTORY:
            read_rows(path, f[name], 0, f[name].shape[0])
        return {"hdf5_chunks": sum(f[k].id.get_num_chunks() for k in f), "generation_chunks": len(chunks),
                "checks": "fletcher32 per HDF5 chunk, CRC32 per generation chunk"
                + (", CRC32 of the labels" if "labels_crc" in f.attrs else "")}


def fingerprint(path: str | Path) -> str:
    """SHA-256 of a corpus's stored configs and per-chunk CRCs: what the file holds, not where it
    lies (a moved copy has the same one), read in milliseconds without loading the corpus."""
    path = Path(path)
    f, _, _ = open_corpus(path)
    with f:
        configs = "\0".join(str(f.attrs[k]) for k in ("config", "simulator"))
        configs += f"\0{f.attrs['labels_crc']}" if "labels_crc" in f.attrs else ""
        crcs = read(path, f["chunk_crc"], slice(None), 0)
    h = hashlib.sha256(configs.encode())
    h.update(np.asarray(crcs, dtype="<u4").tobytes())
    return h.hexdigest()


def _regenerate_hint(f: h5py.File, path: Path) -> str:
    """How to make this file again: the command for a preset, the call for a custom config."""
    try:
        cfg, _ = _configs(f, path)
    except ValueError as e:
        return f"regenerate it (its stored config is unreadable: {e})"
    if cfg.preset == "custom":
        return "regenerate it with pdejepa.data.generate.generate(DataConfig.from_json(<its config attribute>), ...)"
    problem = "" if cfg.problem == DEFAULT else f" --problem {cfg.problem}"
    return f"regenerate it with `pdejepa data generate{problem} --preset {cfg.preset} --seed {cfg.seed} --out {path} --force`"


def _configs(f: h5py.File, path: Path) -> tuple[DataConfig, object]:
    out = []
    for name, parse in (("config", DataConfig.from_json),
                        ("simulator", lambda s: typed_config.from_dict(simulator_config_type(out[0]), json.loads(s)))):
        if name not in f.attrs:
            raise ValueError(f"{path} has no {name!r} attribute (not written by pdejepa data generate?)")
        try:
            out.append(parse(f.attrs[name]))
        except (ValueError, TypeError, KeyError) as e:
            raise ValueError(f"{path} has a malformed {name!r} attribute: {type(e).__name__}: {e}") from e
    return out[0], out[1]


def _check_label_names(path: Path, f: h5py.File, cfg: DataConfig) -> None:
    """Refuse a corpus whose family or initial-state labels this package would misread: named in
    another order than its problem's (a file of another version), or outside the names (edited)."""
    problem = get_problem(cfg.problem)
    for dset, attr, names in (("family", "family_names", problem.families),
                              ("init_kind", "init_kind_names", problem.init_kinds)):
        stored = f.attrs.get(attr)
        if stored is not None and json.loads(stored) != list(names):
            raise ValueError(f"{path} names its {dset} labels {json.loads(stored)}, this package {list(names)}: "
                             f"they would be misread; regenerate it")
        values = read_rows(path, f[dset], 0, f[dset].shape[0])
        if len(values) and not (0 <= values.min() and values.max() < len(names)):
            raise ValueError(f"{path} is corrupt: its {dset} labels hold {values.min()}..{values.max()}, its "
                             f"problem names {len(names)} (the file was changed after generation); regenerate it")


def open_corpus(path: str | Path) -> tuple[h5py.File, DataConfig, object]:
    """Open a finished corpus read-only and return it with its stored configs (the corpus's
    and its problem's simulator's), or raise a
    ``ValueError`` that names the file and says what is wrong with it."""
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
        version = f.attrs.get("format_version")
        if version != FORMAT_VERSION:
            raise ValueError(f"{path} has corpus format version {version}, this package reads {FORMAT_VERSION} "
                             f"(format 2 added checksums on every chunk): {_regenerate_hint(f, path)}, "
                             f"which gives the same values bit for bit under the same numerics (docs/data.md)")
        if not f.attrs.get("complete", False):
            raise ValueError(f"{path} is an incomplete corpus (its generation did not finish)")
        missing = [k for k in ("fields", "actions", "chunk_crc") + PER_TRAJECTORY if k not in f]
        if missing:
            raise ValueError(f"{path} lacks the dataset(s) {', '.join(missing)}")
        cfg, ns = _configs(f, path)
        n = f["actions"].shape[0]
        frames, n_steps = _shapes(cfg)
        expected = {"fields": (n,) + frames, "actions": (n, n_steps)}
        expected.update({k: (n,) for k in PER_TRAJECTORY})
        bad = [f"{k} {f[k].shape} (expected {s})" for k, s in expected.items() if f[k].shape != s]
        if bad:
            raise ValueError(f"{path} has inconsistent dataset shapes: {'; '.join(bad)}")
        for k in ("fields", "actions"):  # a chunk never written reads as zeros, unchecked
            if f[k].id.get_num_chunks() != n:
                raise ValueError(f"{path} is corrupt: {k} holds {f[k].id.get_num_chunks()} of its {n} trajectories")
        lay = layout(cfg)  # the split and the branch parents follow from the config alone
        for k in ("split", "parent"):
            if not np.array_equal(read_rows(path, f[k], 0, n), getattr(lay, k)):
                raise ValueError(f"{path} is corrupt: its {k} is not the one its stored config lays out "
                                 "(the file was changed after generation); regenerate it")
        if "labels_crc" in f.attrs and labels_crc(path, f) != f.attrs["labels_crc"]:
            raise ValueError(f"{path} is corrupt: its per-trajectory labels ({', '.join(PER_TRAJECTORY)}) do not "
                             "match their CRC32 (the file was changed after generation); regenerate it")
        _check_label_names(path, f, cfg)
    except ValueError:
        f.close()
        raise
    except (KeyError, TypeError) as e:
        f.close()
        raise ValueError(f"{path} has malformed attributes: {e}") from e
    return f, cfg, ns
