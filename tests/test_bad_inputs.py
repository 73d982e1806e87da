"""Bad input, tried as a hostile user would: every case is a one-line error (exit code 2, no
traceback) that names the problem, and nothing already written is changed. The table is the
contract; each row is a real command line run in-process."""

import contextlib
import io
import json
import shutil

import h5py
import pytest
import torch
from safetensors.torch import save_file

from pdejepa.checkpoint import sealed
from pdejepa.cli import main
from pdejepa.files import sha256_file


def run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:  # argparse's own usage errors
            code = e.code
    return code, err.getvalue()


@pytest.fixture(scope="module")
def world(tmp_path_factory, tiny_corpus, tiny_checkpoint):
    """The tiny checkpoint with its KE probe, and the broken copies of files that the cases use."""
    root = tmp_path_factory.mktemp("bad")
    ckpt = tiny_checkpoint

    def variant(name, edit):
        d = root / name
        shutil.copytree(ckpt, d)
        edit(d)
        return d

    def meta_edit(seal=True, **changes):
        def edit(d):  # sealed: resealed as a checkpoint would be, so that its content is what is checked
            meta = json.loads((d / "meta.json").read_text())
            for key, value in changes.items():
                if key == "patch":
                    meta["model_config"]["patch"] = value
                else:
                    meta[key] = value
            (d / "meta.json").write_text(json.dumps(sealed(meta) if seal else meta))
        return edit

    def probe_edit(extra_key=False, weights=None, truncate=False):
        def edit(d):
            info = json.loads((d / "probe-ke.json").read_text())
            if weights is not None:
                save_file(weights, str(d / "probe-ke.safetensors"))
                info["weights_sha256"] = sha256_file(d / "probe-ke.safetensors")
            if truncate:
                blob = (d / "probe-ke.safetensors").read_bytes()
                (d / "probe-ke.safetensors").write_bytes(blob[: len(blob) // 3])
            if extra_key:
                info["colour"] = "blue"
            (d / "probe-ke.json").write_text(json.dumps(info))
        return edit

    d = 16  # the tiny preset's latent size
    paths = {
        "corpus": tiny_corpus, "ckpt": ckpt,
        "patch_str": variant("patch-str", meta_edit(patch="3")),
        "config_null": variant("config-null", meta_edit(model_config=None)),
        "meta_edited": variant("meta-edited", meta_edit(seal=False, step=10**6)),
        "probe_extra": variant("probe-extra", probe_edit(extra_key=True)),
        "probe_truncated": variant("probe-truncated", probe_edit(truncate=True)),
        "probe_shape": variant("probe-shape", probe_edit(weights={"weight": torch.zeros(5, d + 1),
                                                                 "bias": torch.zeros(5)})),
    }
    no_config = root / "no-config.h5"
    shutil.copy(tiny_corpus, no_config)
    with h5py.File(no_config, "r+") as f:
        del f.attrs["config"]
    paths["no_config"] = no_config
    empty_train = root / "empty-train.h5"
    shutil.copy(tiny_corpus, empty_train)
    with h5py.File(empty_train, "r+") as f:
        f["split"][:] = 1
    paths["empty_train"] = empty_train
    (root / "list.json").write_text("[1, 2, 3]")
    (root / "no-episodes.json").write_text(json.dumps({"controller": "x", "target": "linear"}))
    (root / "text.npy").write_text("1.0 2.0 3.0\n")
    (root / "a-dir").mkdir()
    earlier = root / "earlier"
    assert run("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", earlier, "--no-plots")[0] == 0
    paths.update(root=root, earlier=earlier)
    return paths


# (command line with {placeholders} from the fixture, a fragment the message must contain)
CASES = [
    ("evaluate --controller latent-tracking --checkpoint {patch_str} --seeds 0 --out {root}/x",
     "meta.json: model_config.patch must be an integer, got '3'"),
    ("evaluate --controller latent-tracking --checkpoint {config_null} --seeds 0 --out {root}/x", "model_config"),
    ("evaluate --controller latent-tracking --checkpoint {meta_edited} --seeds 0 --out {root}/x",
     "meta.json does not match its own hash (meta_sha256): it was edited or is corrupt"),
    ("data describe {no_config}", "has no 'config' attribute"),
    ("evaluate --controller ke-tracking --checkpoint {probe_extra} --seeds 0 --out {root}/x",
     "not a pdejepa probe description"),
    ("evaluate --controller ke-tracking --checkpoint {probe_truncated} --seeds 0 --out {root}/x",
     "is not the file probe-ke.json describes"),
    ("evaluate --controller ke-tracking --checkpoint {probe_shape} --seeds 0 --out {root}/x",
     "holds no per-step probe of 16-dimensional latents"),
    ("compare {earlier} {root}/list.json", "not the results of a pdejepa evaluation"),
    ("compare {earlier} {root}/no-episodes.json", "not the results of a pdejepa evaluation"),
    ("compare {earlier} {root}/a-dir", "no results at"),
    ("train --preset tiny --data {corpus} --out {root}/t --set batch_size=abc", "batch_size must be an integer"),
    ("train --preset tiny --data {corpus} --out {root}/t --set model=3", "model must be an object with ModelConfig fields"),
    ("train --preset tiny --data {corpus} --out {root}/t --set log_every=0", "log_every must be >= 1, got 0"),
    ("train --preset tiny --data {corpus} --out {root}/t --set steps=-5", "steps must be >= 0, got -5"),
    ("train --preset tiny --data {corpus} --out {root}/t --set lr=NaN", "lr must be a finite number, got nan"),
    ("train --preset tiny --data {corpus} --out {root}/t --set steps=0 continuation_steps=0", "must be >= 1"),
    ("train --preset tiny --data {corpus} --out {root}/t --max-steps -1", "--max-steps must be >= 1, got -1"),
    ("train --preset tiny --data {corpus} --out {root}/t --device cuda", "no CUDA device is available"),
    ("train --preset tiny --data {corpus} --out {root}/t --device bogus", "'bogus' is not a device"),
    ("train --preset tiny --data {corpus} --out {root}/t --threads -1", "--threads must be >= 1"),
    ("train --preset tiny --data {root}/text.npy --out {root}/t", "text.npy is not a readable HDF5 file"),
    ("data generate --preset tiny --out {root}/a-dir --force", "a-dir is a directory"),
    ("data generate --preset tiny --out {root}/g.h5 --seed -1", "seed must be >= 0"),
    ("data audit {empty_train} --schedule A", "its split is not the one its stored config lays out"),
    ("data audit {corpus} --schedule Q", "target must be one of"),
    ("data describe {root}/list.json", "not a readable HDF5 file"),
    ("evaluate --controller constant-2.5 --target {root}/text.npy --seeds 0 --out {root}/x", "not a NumPy .npy array"),
    ("evaluate --controller constant-2.5 --target constant:abc --seeds 0 --out {root}/x", "constant:X needs a lid speed"),
    ("evaluate --controller constant-2.5 --seeds 0,0,0 --out {root}/x", "each episode must be counted once"),
    ("evaluate --controller constant-2.5 --seeds 0-1000000000 --out {root}/x", "more than 1000"),
    ("evaluate --controller optimal --optimal-iterations 0 --seeds 0 --out {root}/x", "--optimal-iterations must be an integer in 1..100000"),
    ("evaluate --controller ke-reward --checkpoint {ckpt} --cost ke:nan --seeds 0 --out {root}/x",
     "must be a finite number >= 0"),
    ("evaluate --controller ke-reward --checkpoint {ckpt} --cost ke:1@9 --seeds 0 --out {root}/x", "1..5"),
    ("evaluate --controller latent-regulate --checkpoint {ckpt} --setpoint 0.2 --seeds 0 --out {root}/x",
     "goal of one observable"),
    ("evaluate --controller latent-mppi --checkpoint {ckpt} --cost velocity:1 --seeds 0 --out {root}/x",
     "unknown cost term 'velocity'"),
    ("evaluate --controller constant-2.5 --seeds 0 --noise 150 --out {root}/x", "--noise must be a percentage"),
    ("evaluate --controller constant-2.5 --seeds 0 --samples -1 --out {root}/x", "--samples must be an integer in 1.."),
    ("evaluate --controller constant-2.5 --seeds 0 --out {earlier}", "pass --force"),
    ("evaluate --controller latent-tracking --checkpoint {root}/nowhere --seeds 0 --out {root}/x", "no checkpoint"),
    ("probe fit --checkpoint {ckpt} --data {root}/nowhere.h5", "no corpus file"),
    ("probe fit --checkpoint {ckpt} --data {corpus} --horizon 0", "--horizon must be an integer in 1.."),
    ("probe fit --checkpoint {ckpt} --data {corpus} --max-trajectories -5", "--max-trajectories must be an integer in 3.."),
    ("probe check --checkpoint {ckpt} --seeds 0,0", "each episode must be counted once"),
    ("simulate --constant nan --seeds 0", "--constant must be in [0, 4]"),
    ("simulate --constant 4.0000001 --seeds 0", "--constant must be in [0, 4] for ns2d, got 4.0000001"),
    ("simulate --seeds 3-1", "no seeds"),
    # simulate runs baselines: a controller that needs a checkpoint, a policy or a cost is evaluate's
    ("simulate --controller field-tracking --seeds 0", "run it with `pdejepa evaluate --problem ns2d --controller "
     "field-tracking`"),
    ("simulate --controller rl --seeds 0", "run it with `pdejepa evaluate --problem ns2d --controller rl`"),
    ("simulate --problem transport1d --controller latent-mppi --seeds 0",
     "run it with `pdejepa evaluate --problem transport1d --controller latent-mppi`"),
    # hiding every point of the grid leaves --fill nothing to fill from (100 nodes; the cavity's 441 points)
    ("evaluate --problem transport1d --controller constant-0 --missing 99.5 --fill --seeds 0 --out {root}/x",
     "--missing 99.5 hides every one of the 100 points of transport1d's grid"),
    ("evaluate --controller constant-2.5 --missing 99.9 --fill --seeds 0 --out {root}/x",
     "--missing 99.9 hides every one of the 441 points of ns2d's grid"),
    ("probe figure --checkpoint {ckpt} --seed -1 --out {root}/x/f.png", "--seed must be"),
    ("rl train --problem transport1d --algo ppo --timesteps 8 --seed -1 --out {root}/x", "--seed must be"),
]


@pytest.mark.parametrize("line, fragment", CASES, ids=[c[0].split(" --out")[0][:60] for c in CASES])
def test_bad_input_is_a_one_line_error(world, line, fragment):
    if "--device cuda" in line and torch.cuda.is_available():
        pytest.skip("a CUDA device is available here")
    earlier = (world["earlier"] / "results.json").read_bytes()
    probe = (world["ckpt"] / "probe-ke.json").read_bytes()
    code, err = run(*line.format(**{k: str(v) for k, v in world.items()}).split())
    lines = err.strip().splitlines()
    assert code == 2 and "Traceback" not in err, err
    assert fragment in err, err
    if not err.startswith("usage:"):
        assert len(lines) == 1 and lines[0].startswith("pdejepa "), err
    assert not (world["root"] / "x").exists() and not (world["root"] / "t").exists()
    assert (world["earlier"] / "results.json").read_bytes() == earlier  # nothing written is changed
    assert (world["ckpt"] / "probe-ke.json").read_bytes() == probe
