"""Reading a corpus: whole trajectories, and training windows at a stride.

``TrajectoryDataset`` validates the file and keeps the small arrays (actions, labels) in
memory; the fields are read on demand, or all loaded when asked or when they fit a memory
budget (the ``paper`` corpus is ~4.9 GB of float32). Every read goes through
``storage.read``/``read_rows``, so a stored chunk that fails its checksum is a ``ValueError``
naming the file and the trajectory, never garbage frames. ``WindowSampler`` draws the windows
the world model trains on: ``history + horizon`` frames ``stride`` native steps apart, with
the action between each pair of consecutive window frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pdejepa.data import storage
from pdejepa.data.actions import latent_step_actions
from pdejepa.data.config import SPLITS

DEFAULT_MEMORY_BUDGET = 8 * 2**30  # bytes of float32 fields loaded when in_memory is None


def integer_indices(values, what: str) -> np.ndarray:
    """``values`` as int64 indices (1D), refused unless they are integers: a boolean mask would
    read trajectories 0 and 1, a float be truncated."""
    idx = np.asarray(values)
    if idx.size and idx.dtype.kind not in "iu":
        raise ValueError(f"{what} must be integers, got {idx.dtype} values"
                         + (" (a boolean mask: pass np.flatnonzero(mask))" if idx.dtype.kind == "b" else ""))
    return idx.astype(np.int64).reshape(-1)


class TrajectoryDataset:
    """A validated corpus file. ``n``; per trajectory ``split``, ``family``, ``init_kind``,
    ``parent``, ``branch_step``, ``redraws`` (N,) and ``actions`` (N, T) as NumPy; ``config``, the stored
    :class:`DataConfig`; ``fields(indices)`` the float32 frames (n, T+1, ny, nx, 2)."""

    def __init__(self, path: str | Path, in_memory: bool | None = None, *,
                 memory_budget: int = DEFAULT_MEMORY_BUDGET) -> None:
        self.path = Path(path)
        self._file, self.config, _ = storage.open_corpus(self.path)
        f = self._file
        try:
            n = f["actions"].shape[0]
            self.split, self.family, self.init_kind, self.parent, self.branch_step, self.redraws = (
                storage.read_rows(self.path, f[k], 0, n)
                for k in ("split", "family", "init_kind", "parent", "branch_step", "redraws"))
            self.actions = storage.read_rows(self.path, f["actions"], 0, n)
            dset = f["fields"]
            nbytes = int(np.prod(dset.shape)) * dset.dtype.itemsize
            self.in_memory = nbytes <= memory_budget if in_memory is None else bool(in_memory)
            self._chunks = storage.layout(self.config).chunks
            self._chunk_starts = np.array([lo for lo, _ in self._chunks])
            self._crcs = storage.read_rows(self.path, f["chunk_crc"], 0, len(self._chunks))
            self._verified: set[int] = set()  # generation chunks checked against their CRC32
            if self.in_memory:  # every reader checks what it reads against the generation CRCs
                self._fields = storage.read_rows(self.path, dset, 0, n)
                storage.check_loaded(self.path, f, self._chunks, self._fields, self.actions)
            else:
                self._fields = dset
        except BaseException:
            f.close()
            raise
        if self.in_memory:
            f.close()

    @property
    def n(self) -> int:
        return len(self.split)

    @property
    def n_frames(self) -> int:
        return self._fields.shape[1]

    def indices(self, split: str) -> np.ndarray:
        """Trajectory indices of ``split`` ("train" or "val"), increasing."""
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        return np.flatnonzero(self.split == SPLITS.index(split))

    def fields(self, indices) -> np.ndarray:
        """Float32 frames (n, T+1, ny, nx, 2) of the trajectories ``indices``, in that order."""
        idx = integer_indices(indices, "trajectory indices")
        if len(idx) and not (0 <= idx.min() and idx.max() < self.n):
            raise ValueError(f"trajectory indices must lie in 0..{self.n - 1}, got {idx.min()}..{idx.max()}")
        if self.in_memory:
            return self._fields[idx]
        self._verify(np.unique(idx))
        # read runs of consecutive distinct indices as slices: h5py's list indexing is ~10x slower
        order = np.unique(idx)
        block = np.empty((len(order),) + self._fields.shape[1:], np.float32)
        runs = np.split(np.arange(len(order)), np.flatnonzero(np.diff(order) != 1) + 1)
        for run in filter(len, runs):
            block[run[0]:run[-1] + 1] = storage.read_rows(self.path, self._fields, order[run[0]], order[run[-1]] + 1)
        return block[np.searchsorted(order, idx)]

    def window_frames(self, traj: np.ndarray, starts: np.ndarray, stride: int, length: int) -> np.ndarray:
        """Frames ``starts + stride * j`` (j < length) of trajectories ``traj``: (n, length, ny,
        nx, 2); from the file, only those frames are read."""
        if self.in_memory:
            return self._fields[traj[:, None], starts[:, None] + stride * np.arange(length)]
        self._verify(np.unique(traj))
        stop = stride * (length - 1) + 1
        return np.stack([storage.read(self.path, self._fields, (int(i), slice(s, s + stop, stride)), int(i))
                         for i, s in zip(traj, starts)])

    def _verify(self, rows: np.ndarray) -> None:
        """Check, once each, the generation chunks holding ``rows`` against their CRC32: a file
        changed after generation (through h5py, with valid HDF5 checksums) is refused when read."""
        for c in sorted(set(np.searchsorted(self._chunk_starts, rows, side="right") - 1) - self._verified):
            lo, hi = self._chunks[c]
            frames = storage.read_rows(self.path, self._fields, lo, hi)
            if storage.crc((frames, self.actions[lo:hi])) != self._crcs[c]:
                raise ValueError(f"{self.path} is corrupt: trajectories {lo}..{hi - 1} (generation chunk {c}) do "
                                 "not match their CRC32 (the file was changed after generation); regenerate it")
            self._verified.add(int(c))

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TrajectoryDataset":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class WindowSampler:
    """Uniform training windows of one split.

    A window is ``L = history + horizon`` frames of one trajectory, frame j being native frame
    ``start + stride*j``, and its ``L - 1`` actions, action j the mean of the native actions
    between window frames j and j+1 (:func:`~pdejepa.data.actions.latent_step_actions`, the
    rule the probes use too; the held action when ``stride`` is the corpus's controller
    stride, since starts are multiples of it). A sample picks trajectories
    uniformly from the split, then a start uniformly among the valid aligned starts.
    ``in_memory=True`` loads this split's fields when the dataset reads its file lazily (e.g.
    the small validation split); otherwise windows come from wherever the dataset keeps them
    (read frame by frame from the file when it is not in memory).
    """

    def __init__(self, dataset: TrajectoryDataset | str | Path, split: str, history: int, horizon: int,
                 stride: int, in_memory: bool | None = None) -> None:
        self.dataset = dataset if isinstance(dataset, TrajectoryDataset) else TrajectoryDataset(dataset, in_memory)
        if history < 1 or horizon < 1 or stride < 1:
            raise ValueError(f"history, horizon and stride must be >= 1, got {history}, {horizon}, {stride}")
        self.history, self.horizon, self.stride = history, horizon, stride
        self.length = history + horizon
        self.trajectories = self.dataset.indices(split)
        span = stride * (self.length - 1)
        align = self.dataset.config.stride
        self.n_starts = (self.dataset.n_frames - 1 - span) // align + 1 if span < self.dataset.n_frames else 0
        if self.n_starts < 1 or len(self.trajectories) == 0:
            raise ValueError(f"no {split} window of {history} history + {horizon} horizon latents ({span + 1} frames "
                             f"at stride {stride}) fits {len(self.trajectories)} trajectories of "
                             f"{self.dataset.n_frames} frames: choose a shorter horizon or history, or a "
                             "smaller stride")
        self._align = align
        self._local = self.dataset.fields(self.trajectories) if in_memory and not self.dataset.in_memory else None

    def _window_fields(self, traj: np.ndarray, starts: np.ndarray) -> np.ndarray:
        if self._local is None:
            return self.dataset.window_frames(traj, starts, self.stride, self.length)
        rows = np.searchsorted(self.trajectories, traj)
        return self._local[rows[:, None], starts[:, None] + self.stride * np.arange(self.length)]

    def _window_actions(self, traj: np.ndarray, starts: np.ndarray) -> np.ndarray:
        steps = starts[:, None] + np.arange(self.stride * (self.length - 1))
        native = self.dataset.actions[traj[:, None], steps].astype(np.float64)
        return latent_step_actions(native, self.stride)

    def windows(self, traj, starts) -> tuple[torch.Tensor, torch.Tensor]:
        """The windows of trajectories ``traj`` (of this split where it is held in memory) at native
        start frames ``starts`` (multiples of the corpus's stride whose window ends inside the
        trajectory)."""
        traj, starts = integer_indices(traj, "window trajectories"), integer_indices(starts, "window starts")
        if traj.shape != starts.shape:
            raise ValueError(f"windows takes one start per trajectory, got {len(traj)} trajectories, {len(starts)} starts")
        known = np.isin(traj, self.trajectories) if self._local is not None else (0 <= traj) & (traj < self.dataset.n)
        if not known.all():
            raise ValueError(f"trajectory {traj[~known][0]} is not one of the "
                             + (f"{len(self.trajectories)} this sampler holds" if self._local is not None
                                else f"corpus's {self.dataset.n}"))
        if ((starts < 0) | (starts % self._align != 0) | (starts // self._align >= self.n_starts)).any():
            raise ValueError(f"window starts must be multiples of {self._align} in 0.."
                             f"{(self.n_starts - 1) * self._align} (a window spans {self.stride * (self.length - 1) + 1} "
                             f"frames of {self.dataset.n_frames}), got {starts.min()}..{starts.max()}")
        fields = torch.from_numpy(np.ascontiguousarray(self._window_fields(traj, starts), np.float32))
        actions = torch.from_numpy(self._window_actions(traj, starts).astype(np.float32))
        return fields, actions

    def sample(self, batch_size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """(fields (B, L, ny, nx, 2), actions (B, L-1)) float32; deterministic given ``generator``."""
        pick = torch.randint(len(self.trajectories), (batch_size,), generator=generator).numpy()
        start = torch.randint(self.n_starts, (batch_size,), generator=generator).numpy() * self._align
        return self.windows(self.trajectories[pick], start)
