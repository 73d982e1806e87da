"""The corpus generator and reader against independent references: the simulator itself,
the raw HDF5 arrays, and plain re-computations of the spec."""

import dataclasses
import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from pdejepa.data import storage
from pdejepa.data.config import preset
from pdejepa.problems.ns2d import NS2D

FAMILIES = NS2D.families
from pdejepa.data.dataset import TrajectoryDataset, WindowSampler
from pdejepa.data.generate import generate, partial_path
from pdejepa.problems.ns2d.solver import rollout

TINY = preset("tiny")


@pytest.fixture(scope="module")
def tiny(tiny_corpus):
    return tiny_corpus


@pytest.fixture(scope="module")
def raw(tiny):
    with h5py.File(tiny, "r") as f:
        return {k: f[k][:] for k in f}


def test_every_trajectory_is_reproduced_by_the_simulator(raw):
    fields, actions = raw["fields"], raw["actions"]
    assert fields.dtype == np.float32 and fields.shape == (TINY.n_trajectories, 200, 21, 21, 2)
    again = rollout(fields[:, 0].astype(np.float64), actions.astype(np.float64))
    assert np.abs(again - fields).max() <= 1e-5


def test_actions_in_range_and_held_at_the_controller_stride(raw):
    a = raw["actions"]
    assert a.shape == (TINY.n_trajectories, 199) and a.min() >= 0 and a.max() <= 4
    assert np.array_equal(a[:, 0:198:2], a[:, 1:199:2])  # decisions held 2 native steps
    assert (np.abs(np.diff(a[:, ::2], axis=1)) > 0).any()


def test_split_by_trajectory_and_branches_share_their_prefix(raw):
    split, parent, step = raw["split"], raw["parent"], raw["branch_step"]
    assert (split == 1).sum() == TINY.n_val and set(np.unique(split)) == {0, 1}
    branches = np.flatnonzero(parent >= 0)
    assert len(branches) > 0 and (split[branches] == 0).all() and (parent[split == 1] == -1).all()
    assert (parent[parent[branches]] == -1).all()  # a branch's parent is a root
    for b in branches:
        p, n = parent[b], step[b]
        assert 0 < n < 199 and n % TINY.stride == 0
        assert np.array_equal(raw["actions"][b, :n], raw["actions"][p, :n])
        assert np.array_equal(raw["fields"][b, : n + 1], raw["fields"][p, : n + 1])
        assert raw["init_kind"][b] == raw["init_kind"][p]
    # continuations differ from the parent after the split, and siblings from each other
    assert all(not np.array_equal(raw["actions"][b, step[b]:], raw["actions"][parent[b], step[b]:]) for b in branches)
    assert (step[parent < 0] == -1).all()


def test_initial_conditions_are_of_the_three_kinds(raw):
    f0, kind = raw["fields"][:, 0], raw["init_kind"]
    zero, const = f0[kind == 0], f0[kind == 1]
    assert (zero == 0).all()
    assert np.allclose(const, const[:, :1, :1]) and (np.abs(const) <= 5).all()  # spatially constant draws
    near = f0[kind == 2]
    assert len(near) and not np.allclose(near, near[:, :1, :1])


def _brute_force_window(raw, frames_w, stride, length):
    """(traj, start) of a window found by searching the raw frames (independent of the reader)."""
    hits = [(i, s) for i in range(len(raw["fields"])) for s in range(200 - stride * (length - 1))
            if np.array_equal(raw["fields"][i, s : s + stride * (length - 1) + 1 : stride], frames_w)]
    assert len(hits) >= 1
    return hits[0]


@pytest.mark.parametrize("in_memory", [True, False])
def test_windows_align_frames_and_actions(tiny, raw, in_memory):
    history, horizon, stride = 2, 3, 2
    sampler = WindowSampler(TrajectoryDataset(tiny, in_memory=in_memory), "train", history, horizon, stride)
    fields, actions = sampler.sample(6, torch.Generator().manual_seed(3))
    assert fields.shape == (6, 5, 21, 21, 2) and actions.shape == (6, 4)
    assert fields.dtype == actions.dtype == torch.float32
    for b in range(6):
        i, s = _brute_force_window(raw, fields[b].numpy(), stride, 5)
        assert raw["split"][i] == 0 and s % TINY.stride == 0
        for k in range(4):  # action k: the native actions between window frames k and k+1
            native = raw["actions"][i, s + stride * k : s + stride * (k + 1)]
            assert actions[b, k].item() == pytest.approx(native.mean(), abs=1e-7)


@pytest.mark.parametrize("in_memory", [True, False])
def test_windows_and_fields_refuse_indices_outside_the_corpus(tiny, in_memory):
    """A negative or past-the-end trajectory or start wraps (in memory) or reads nothing (from the
    file): either way not the window asked for, so each is refused alike."""
    data = TrajectoryDataset(tiny, in_memory=in_memory)
    sampler = WindowSampler(data, "train", 2, 3, 2)
    last = (sampler.n_starts - 1) * TINY.stride
    assert sampler.windows([sampler.trajectories[0]], [last])[0].shape == (1, 5, 21, 21, 2)  # the last that fits
    for start in (-TINY.stride, last + TINY.stride, 1):
        with pytest.raises(ValueError, match="window starts must be multiples of"):
            sampler.windows([sampler.trajectories[0]], [start])
    for bad in ([-1], [data.n]):
        with pytest.raises(ValueError, match="trajectory indices must lie in"):
            data.fields(bad)
        with pytest.raises(ValueError, match="is not one of the corpus's"):
            sampler.windows(bad, [0])
    # a boolean mask read trajectories 0 and 1 (True, False as indices), a float was truncated
    with pytest.raises(ValueError, match=r"trajectory indices must be integers, got bool .*np.flatnonzero"):
        data.fields(data.split == 0)
    with pytest.raises(ValueError, match="trajectory indices must be integers, got float64"):
        data.fields([1.9])
    with pytest.raises(ValueError, match="window starts must be integers"):
        sampler.windows([sampler.trajectories[0]], [0.5])
    assert data.fields(np.flatnonzero(data.split == 1)).shape[0] == (data.split == 1).sum()


def test_sampling_is_deterministic_uniform_and_storage_independent(tiny, raw):
    lazy = WindowSampler(TrajectoryDataset(tiny, in_memory=False), "val", 1, 2, 4)
    loaded = WindowSampler(TrajectoryDataset(tiny, in_memory=True), "val", 1, 2, 4)
    split_loaded = WindowSampler(TrajectoryDataset(tiny, in_memory=False), "val", 1, 2, 4, in_memory=True)
    outs = [s.sample(400, torch.Generator().manual_seed(7)) for s in (lazy, loaded, split_loaded)]
    for f, a in outs[1:]:
        assert torch.equal(f, outs[0][0]) and torch.equal(a, outs[0][1])
    # every aligned start 0, 2, ..., 190 of both validation trajectories is reachable, nothing else
    val = np.flatnonzero(raw["split"] == 1)
    keys = {raw["fields"][i, s].tobytes(): (i, s) for i in val for s in range(0, 192, 2)}
    seen = {keys[x.tobytes()] for x in outs[0][0][:, 0].numpy()}
    assert seen <= set(keys.values()) and len(seen) > 0.8 * len(keys)
    again, other = (lazy.sample(400, torch.Generator().manual_seed(s))[0] for s in (7, 8))
    assert torch.equal(again, outs[0][0]) and not torch.equal(other, again)


def test_reader_metadata(tiny, raw):
    ds = TrajectoryDataset(tiny, in_memory=False)
    assert ds.n == TINY.n_trajectories and ds.config == TINY and not ds.in_memory
    assert np.array_equal(ds.indices("val"), np.flatnonzero(raw["split"] == 1))
    assert np.array_equal(ds.fields([5, 1, 5, 2, 3, 4]), raw["fields"][[5, 1, 5, 2, 3, 4]])
    assert TrajectoryDataset(tiny).in_memory  # fits the default budget
    assert not TrajectoryDataset(tiny, memory_budget=1000).in_memory
    with pytest.raises(ValueError, match="split must be"):
        ds.indices("test")
    with pytest.raises(ValueError, match="no train window"):
        WindowSampler(ds, "train", 100, 100, 2)


class Interrupt(KeyboardInterrupt):
    pass


def _interrupt_after(monkeypatch, n_chunks):
    real, calls = storage.write_chunk, []

    def write_then_maybe_stop(*args):
        real(*args)
        calls.append(args[1])
        if len(calls) == n_chunks:
            raise Interrupt
    monkeypatch.setattr(storage, "write_chunk", write_then_maybe_stop)
    return calls


def _same_file(a, b):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert set(fa) == set(fb) and dict(fa.attrs) == dict(fb.attrs)
        for k in fa:
            assert np.array_equal(fa[k][:], fb[k][:]), k


def test_resume_after_interruption_is_bit_identical(tmp_path, tiny, monkeypatch):
    out = tmp_path / "c.h5"
    _interrupt_after(monkeypatch, 1)
    with pytest.raises(Interrupt):
        generate(TINY, out, progress=False)
    assert not out.exists() and partial_path(out).exists()
    monkeypatch.undo()
    calls = _interrupt_after(monkeypatch, 99)
    generate(TINY, out, progress=False)
    assert calls == [1, 2]  # chunk 0 was kept, not redone
    assert out.exists() and not partial_path(out).exists()
    _same_file(out, tiny)


def test_foreign_or_corrupt_partial_restarts_cleanly(tmp_path, tiny, monkeypatch):
    out = tmp_path / "c.h5"
    _interrupt_after(monkeypatch, 1)
    with pytest.raises(Interrupt):
        generate(dataclasses.replace(TINY, seed=1), out, progress=False)
    monkeypatch.undo()
    generate(TINY, out, progress=False)  # another seed's partial: start over
    _same_file(out, tiny)
    out.unlink()
    partial_path(out).write_bytes(b"not an hdf5 file")
    generate(TINY, out, progress=False)
    _same_file(out, tiny)


def test_never_overwrites_without_force(tmp_path, tiny):
    out = tmp_path / "c.h5"
    out.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="--force"):
        generate(TINY, out, progress=False)
    assert out.read_bytes() == b"precious"
    generate(TINY, out, force=True, progress=False)
    _same_file(out, tiny)


def test_bad_files_give_clear_errors(tmp_path, tiny):
    truncated = tmp_path / "truncated.h5"
    data = tiny.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated.h5.*not a readable HDF5"):
        TrajectoryDataset(truncated)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(ValueError, match="foreign.h5 is not a pdejepa trajectory corpus"):
        TrajectoryDataset(foreign)
    missing = tmp_path / "missing.h5"
    shutil.copy(tiny, missing)
    with h5py.File(missing, "r+") as f:
        del f["parent"]
    with pytest.raises(ValueError, match="missing.h5 lacks the dataset.*parent"):
        TrajectoryDataset(missing)
    incomplete = tmp_path / "incomplete.h5"
    shutil.copy(tiny, incomplete)
    with h5py.File(incomplete, "r+") as f:
        f.attrs["complete"] = False
    with pytest.raises(ValueError, match="incomplete corpus"):
        TrajectoryDataset(incomplete)
    with pytest.raises(FileNotFoundError):
        TrajectoryDataset(tmp_path / "absent.h5")


def test_family_names_are_stored(raw, tiny):
    with h5py.File(tiny, "r") as f:
        assert tuple(json.loads(f.attrs["family_names"])) == FAMILIES
    assert raw["family"].max() < len(FAMILIES)
