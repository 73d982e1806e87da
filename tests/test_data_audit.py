"""The corpus keeps the evaluation targets out (checked on the full paper and small action
sets, which need no simulation), the layout matches the paper's split, and the audit,
describe and the real CLI agree with plain re-computations."""

import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from pdejepa import files
from pdejepa.cli import main
from pdejepa.problems.ns2d.audit import audit
from pdejepa.data.config import preset
from pdejepa.problems.ns2d import NS2D

FAMILIES, INIT_KINDS = NS2D.families, NS2D.init_kinds
from pdejepa.data.describe import describe
from pdejepa.threads import torch_threads
from pdejepa.data.plan import layout
from pdejepa.problems.ns2d.corpus import draw_chunk

T = (np.arange(199) + 1) * 1e-3


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Drawing near-target initial states rolls the linear target out once (B=1), which is
    far faster on one thread of this shared machine, as generation itself runs."""
    with torch_threads(1):
        yield


def _gauss(t, mu, s):
    return np.exp(-0.5 * ((t - mu) / s) ** 2)


# the paper's appendix, written out independently of pdejepa.problems.ns2d.targets
PULSE_A = 2.4 + 1.10 * _gauss(T, 0.040, 0.012) - 1.00 * _gauss(T, 0.095, 0.015) + 1.20 * _gauss(T, 0.155, 0.010)
LINEAR = 4.0 - 10.0 * T


def _train_actions(cfg):
    lay = layout(cfg)
    acts = np.concatenate([draw_chunk(cfg, c, lay).actions for c in range(len(lay.chunks))])
    return acts[lay.split == 0], lay


def _nn(schedule, traces):
    return np.sqrt(((traces - schedule) ** 2).mean(axis=1)).min()


@pytest.mark.parametrize("name", ["paper", "small"])
def test_targets_stay_out_of_the_training_traces(name):
    train, lay = _train_actions(preset(name))
    assert _nn(PULSE_A, train) >= 0.3
    assert _nn(LINEAR, train) >= 0.3  # no copy of the Gym's 4 - 10 t ramp
    assert train.min() >= 0 and train.max() <= 4


def test_paper_layout_is_the_papers_split():
    cfg = preset("paper")
    lay = layout(cfg)
    assert (lay.split == 0).sum() == 6306 and (lay.split == 1).sum() == 624 and len(lay.split) == 6930
    branches = np.flatnonzero(lay.parent >= 0)
    assert (lay.split[branches] == 0).all() and len(branches) == 3 * cfg.n_groups
    chunk_of = np.zeros(len(lay.split), int)
    for c, (lo, hi) in enumerate(lay.chunks):
        assert 0 < hi - lo <= cfg.chunk_size
        chunk_of[lo:hi] = c
    assert (chunk_of[branches] == chunk_of[lay.parent[branches]]).all()
    assert lay.chunks[0][0] == 0 and lay.chunks[-1][1] == 6930


def test_exclusion_rule_redraws_near_target_schedules():
    cfg = dataclasses.replace(preset("small"), n_trajectories=300, n_val=20, exclusion_rmse=0.7,
                              exclusion_targets=("A",))
    lay = layout(cfg)
    plans = [draw_chunk(cfg, c, lay) for c in range(len(lay.chunks))]
    acts = np.concatenate([p.actions for p in plans])
    assert np.sqrt(((acts - PULSE_A) ** 2).mean(axis=1)).min() >= 0.7
    assert sum(p.redraws.sum() for p in plans) > 0


@pytest.mark.parametrize("stride", [1, 3])
def test_actions_are_held_for_the_configured_stride(stride):
    cfg = dataclasses.replace(preset("tiny"), stride=stride)
    a = draw_chunk(cfg, 0).actions
    blocks = [a[:, j : j + stride] for j in range(0, 199, stride)]
    assert all((b == b[:, :1]).all() for b in blocks)
    if stride == 1:
        assert (np.diff(a, axis=1) != 0).any()


def test_chunks_depend_only_on_config_seed_and_index():
    cfg = preset("tiny")
    a, b = draw_chunk(cfg, 1), draw_chunk(cfg, 1)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.fields0, b.fields0)
    other = draw_chunk(dataclasses.replace(cfg, seed=1), 1)
    assert not np.array_equal(a.actions[:1], other.actions[:1])


def test_config_validation():
    with pytest.raises(ValueError, match="family_weights"):
        preset("tiny", family_weights={"constant": 1.0})
    with pytest.raises(ValueError, match="unknown data preset"):
        preset("huge")
    cfg = preset("small")
    assert type(cfg).from_json(cfg.to_json()) == cfg


def test_cli_generate_audit_describe(tmp_path, capsys):
    """The real CLI's entry point, in-process (each subprocess costs seconds of start-up here;
    test_data_generate.py runs ``data generate`` as whole processes)."""
    out = tmp_path / "tiny.h5"
    assert main(["data", "generate", "--preset", "tiny", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["data", "generate", "--preset", "tiny", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err

    assert main(["data", "audit", str(out), "--schedule", "A", "--out", str(tmp_path / "a")]) == 0
    stdout = capsys.readouterr().out
    summary = json.loads((tmp_path / "a" / "audit_A.json").read_text())
    with h5py.File(out, "r") as f:
        train = f["actions"][:][f["split"][:] == 0].astype(np.float64)
        family, init_kind, split, parent = (f[k][:] for k in ("family", "init_kind", "split", "parent"))
    d = np.sqrt(((train - PULSE_A) ** 2).mean(axis=1))
    assert summary["nn_rmse"] == pytest.approx(d.min(), abs=1e-9) and summary["n_train_traces"] == len(train)
    assert f"{d.min():.3f}" in stdout
    assert (tmp_path / "a" / "audit_A.png").stat().st_size > 10_000

    assert main(["data", "describe", str(out), "--out", str(tmp_path / "d")]) == 0
    counts = json.loads(capsys.readouterr().out)
    assert counts["train"] == (split == 0).sum() and counts["branches"] == (parent >= 0).sum()
    for i, name in enumerate(FAMILIES):
        assert sum(counts["family"][name].values()) == (family == i).sum()
    assert [counts["init_kind"][k] for k in INIT_KINDS] == [(init_kind == i).sum() for i in range(3)]
    assert (tmp_path / "d" / "describe.png").stat().st_size > 10_000

    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert main(["data", "audit", str(tmp_path / "junk.h5")]) == 2
    assert "junk.h5 is not a readable HDF5 file" in capsys.readouterr().err


def test_audit_refusals_are_one_line_errors(tiny_corpus, tmp_path, capsys):
    no_train = tmp_path / "no_train.h5"
    shutil.copy(tiny_corpus, no_train)
    with h5py.File(no_train, "r+") as f:
        f["split"][:] = 1
    assert main(["data", "audit", str(no_train), "--out", str(tmp_path)]) == 2
    assert "no_train.h5 is corrupt: its split is not the one its stored config lays out" in capsys.readouterr().err
    for schedule in ("Z", str(tmp_path / "absent.npy")):
        assert main(["data", "audit", str(tiny_corpus), "--schedule", schedule, "--out", str(tmp_path)]) == 2
        assert f"target must be one of ('linear', 'A', 'B', 'C') or an existing .npy file, got '{schedule}'" \
            in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_train.h5"]


def test_describe_and_audit_write_every_file_atomically(tiny_corpus, tmp_path, monkeypatch):
    """Through ``pdejepa.files``: each file appears whole, under its name, or not at all."""
    written, real = [], files.atomic_write

    def recording(path):
        written.append(Path(path).name)
        return real(path)
    monkeypatch.setattr(files, "atomic_write", recording)
    describe(tiny_corpus, tmp_path)
    audit(tiny_corpus, "B", tmp_path)
    on_disk = sorted(p.name for p in tmp_path.iterdir())
    assert sorted(written) == on_disk == ["audit_B.json", "audit_B.png", "audit_B.txt", "describe.json", "describe.png"]
    assert json.loads((tmp_path / "audit_B.json").read_text())["schedule"] == "B"
