"""Reading a corpus never returns garbage: a flipped byte in a stored chunk, a chunk never
written, an old format or a malformed attribute is a one-line error naming the file, checked
against the raw HDF5 bytes and arrays (h5py), not against the reader itself."""

import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from pdejepa.cli import main
from pdejepa.data import storage
from pdejepa.data.config import DataConfig, preset
from pdejepa.data.plan import layout
from pdejepa.data.dataset import TrajectoryDataset, WindowSampler
from pdejepa.data.generate import generate, partial_path


def _flip_byte(path, dataset, trajectory):
    """Flip one bit in the middle of the stored (compressed) chunk of ``trajectory``."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info_by_coord((trajectory,) + (0,) * (f[dataset].ndim - 1))
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        byte = fh.read(1)[0]
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes([byte ^ 0x10]))


def _copy(tiny, tmp_path, name):
    out = tmp_path / name
    shutil.copy(tiny, out)
    return out


def test_a_flipped_byte_in_fields_is_refused_wherever_it_is_read(tiny_corpus, tmp_path, capsys):
    bad = _copy(tiny_corpus, tmp_path, "flipped.h5")
    _flip_byte(bad, "fields", 5)
    with h5py.File(tiny_corpus, "r") as f:
        chunks = layout(DataConfig.from_json(f.attrs["config"])).chunks
        other = next(i for i in range(f["split"].shape[0])  # a trajectory of another generation chunk than 5's
                     if not any(lo <= i < hi and lo <= 5 < hi for lo, hi in chunks))
        same = next(i for i in range(f["split"].shape[0]) if i != 5 and any(lo <= i < hi and lo <= 5 < hi
                                                                             for lo, hi in chunks))
        intact, split_of_5 = f["fields"][other], ("train", "val")[f["split"][5]]

    assert main(["data", "describe", str(bad), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "flipped.h5 is corrupt: fields of trajectory 5" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d" / "describe.json").exists()
    with pytest.raises(ValueError, match="flipped.h5 is corrupt: fields of trajectory 5"):
        TrajectoryDataset(bad, in_memory=True)

    lazy = TrajectoryDataset(bad, in_memory=False)  # actions and labels are intact
    assert np.array_equal(lazy.fields([other])[0], intact)  # its generation chunk is intact
    with pytest.raises(ValueError, match="fields of trajectory 5"):
        lazy.fields([same])  # read with its generation chunk, which holds 5
    sampler = WindowSampler(lazy, "train", 2, 3, 2)
    assert torch.equal(sampler.windows([other], [0])[0][0, 0], torch.from_numpy(intact[0]))
    with pytest.raises(ValueError, match="fields of trajectory 5"):
        sampler.windows([5], [10])
    with pytest.raises(ValueError, match="fields of trajectory 5"):
        WindowSampler(lazy, split_of_5, 2, 3, 2, in_memory=True)  # loads that split's fields


def test_a_flipped_byte_in_actions_is_refused_on_opening(tiny_corpus, tmp_path, capsys):
    bad = _copy(tiny_corpus, tmp_path, "flipped.h5")
    _flip_byte(bad, "actions", 2)
    with pytest.raises(ValueError, match="flipped.h5 is corrupt: actions of trajectory 2"):
        TrajectoryDataset(bad, in_memory=False)
    assert main(["data", "audit", str(bad), "--out", str(tmp_path)]) == 2
    assert "actions of trajectory 2" in capsys.readouterr().err


def test_describe_reads_and_checks_the_whole_file(tiny_corpus, tmp_path, capsys):
    assert main(["data", "describe", str(tiny_corpus), "--out", str(tmp_path)]) == 0
    verified = json.loads(capsys.readouterr().out)["verified"]
    with h5py.File(tiny_corpus, "r") as f:
        assert all(f[k].fletcher32 for k in f)
        n_chunks = sum(f[k].id.get_num_chunks() for k in f)
        n_generation = len(f["chunk_crc"])
    assert verified["hdf5_chunks"] == n_chunks and verified["generation_chunks"] == n_generation == 3
    assert json.loads((tmp_path / "describe.json").read_text())["verified"] == verified
    # the same values under a valid checksum but another CRC32: only the whole-file check sees it
    bad = _copy(tiny_corpus, tmp_path, "crc.h5")
    with h5py.File(bad, "r+") as f:
        f["chunk_crc"][1] ^= 1
    assert main(["data", "describe", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "crc.h5 is corrupt: trajectories 6..9 (generation chunk 1) do not match their CRC32" in err


def test_a_chunk_never_written_is_not_read_as_zeros(tmp_path, monkeypatch):
    """A file marked complete whose later chunks never reached the disk."""
    out = tmp_path / "c.h5"
    real = storage.write_chunk

    def write_one_then_stop(f, chunk, *rest):
        real(f, chunk, *rest)
        raise KeyboardInterrupt
    monkeypatch.setattr(storage, "write_chunk", write_one_then_stop)
    with pytest.raises(KeyboardInterrupt):
        generate(preset("tiny"), out, progress=False)
    with h5py.File(partial_path(out), "r+") as f:
        f.attrs["complete"] = True
    with pytest.raises(ValueError, match="c.h5.partial is corrupt: fields holds 6 of its 14 trajectories"):
        TrajectoryDataset(partial_path(out))


def test_an_old_format_file_is_refused_with_the_command_that_remakes_it(tiny_corpus, tmp_path):
    old = _copy(tiny_corpus, tmp_path, "old.h5")
    with h5py.File(old, "r+") as f:
        f.attrs["format_version"] = 1
    with pytest.raises(ValueError, match=r"old.h5 has corpus format version 1, this package reads 2") as e:
        TrajectoryDataset(old)
    assert f"pdejepa data generate --preset tiny --seed 0 --out {old} --force" in str(e.value)


@pytest.mark.parametrize("attr, value, message", [
    ("config", None, "has no 'config' attribute"),
    ("simulator", None, "has no 'simulator' attribute"),
    ("config", "{not json", "has a malformed 'config' attribute: JSONDecodeError"),
    ("simulator", "[1, 2", "has a malformed 'simulator' attribute: JSONDecodeError"),
    ("config", json.dumps({"seed": 0}), "has a malformed 'config' attribute: ValueError: the stored config lacks the field"),
    ("simulator", json.dumps({"dt": 1.0}), "has a malformed 'simulator' attribute: ValueError"),
])
def test_missing_or_malformed_configs_are_one_line_errors(tiny_corpus, tmp_path, capsys, attr, value, message):
    bad = _copy(tiny_corpus, tmp_path, "bad.h5")
    with h5py.File(bad, "r+") as f:
        if value is None:
            del f.attrs[attr]
        else:
            f.attrs[attr] = value
    for command in ("describe", "audit"):
        assert main(["data", command, str(bad), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert f"bad.h5 {message}" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("label", ["family", "init_kind", "branch_step", "redraws"])  # (split, parent: the layout)
def test_an_edited_trajectory_label_is_refused_by_every_reader(tiny_corpus, tmp_path, label):
    """Labels rewritten through h5py (valid HDF5 checksums) read as another corpus's families or
    splits: the labels' CRC32, stored when the generation finished, refuses them."""
    bad = _copy(tiny_corpus, tmp_path, f"{label}.h5")
    with h5py.File(bad, "r+") as f:
        assert "labels_crc" in f.attrs
        f[label][0] = f[label][0] + 1
    for read in (storage.verify, storage.fingerprint, TrajectoryDataset):
        with pytest.raises(ValueError, match="per-trajectory labels .* do not match their CRC32"):
            read(bad)
    storage.verify(tiny_corpus)  # the intact corpus


def test_labels_outside_their_names_or_names_of_another_order_are_refused(tiny_corpus, tmp_path):
    """A file written before the labels' CRC (or with it removed) read a family 99 as nothing:
    describe's counts then summed to fewer trajectories than the corpus has; a file whose
    families are named in another order would be read by this package's order."""
    import json

    out_of_range = _copy(tiny_corpus, tmp_path, "range.h5")
    with h5py.File(out_of_range, "r+") as f:
        del f.attrs["labels_crc"]
        f["family"][0] = 99
    with pytest.raises(ValueError, match=r"its family labels hold \d+\.\.99, its problem names \d+"):
        storage.verify(out_of_range)
    reordered = _copy(tiny_corpus, tmp_path, "order.h5")
    with h5py.File(reordered, "r+") as f:
        names = json.loads(f.attrs["family_names"])
        f.attrs["family_names"] = json.dumps(names[::-1])
    with pytest.raises(ValueError, match="names its family labels .* they would be misread"):
        TrajectoryDataset(reordered)
