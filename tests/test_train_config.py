"""Numbers are checked where they enter: typed configs from dicts, ``--set`` overrides, the
train command's options and a checkpoint's meta.json, each with a one-line error."""

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import pytest
import torch

import pdejepa
from pdejepa.checkpoint import sealed
from pdejepa.cli import main
from pdejepa.model import MODEL_PRESETS, ModelConfig, WorldModel
from pdejepa.train.cli import apply_overrides
from pdejepa.train.config import TRAIN_PRESETS, TrainConfig
from pdejepa.train.loop import train
from pdejepa.train.masks import MaskConfig

COMMITTED = Path(pdejepa.__file__).parent / "checkpoints" / "cpu"


@dataclass(frozen=True)
class Inner:
    n: int = 1
    x: float = 0.5


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    name: str = "a"
    flag: bool = False
    sizes: tuple[int, ...] = (1, 2)
    pair: tuple[int, float] = (1, 2.0)
    limit: Optional[int] = None
    scale: float | None = 1.0


def test_typed_from_dict_builds_nested_configs_and_names_the_bad_field():
    from pdejepa.typed_config import from_dict

    got = from_dict(Outer, {"inner": {"n": 3, "x": 2}, "name": "b", "flag": True, "sizes": [4, 5, 6],
                            "pair": [7, 8], "limit": 9, "scale": None})
    assert got == Outer(Inner(3, 2.0), "b", True, (4, 5, 6), (7, 8.0), 9, None)
    assert type(got.inner.x) is float and type(got.pair[1]) is float
    assert from_dict(Outer, {}) == Outer()
    bad = {
        '{"inner": 3}': "inner must be an object with Inner fields, got 3",
        '{"inner": {"n": "3"}}': "inner.n must be an integer, got '3'",
        '{"inner": {"n": 2.0}}': "inner.n must be an integer, got 2.0",
        '{"inner": {"n": true}}': "inner.n must be an integer, got True",
        '{"inner": {"x": NaN}}': "inner.x must be a finite number, got nan",
        '{"inner": {"x": -Infinity}}': "inner.x must be a finite number, got -inf",
        '{"inner": {"y": 1}}': "unknown config key inner.y (the Inner fields are n, x)",
        '{"flag": 1}': "flag must be true or false, got 1",
        '{"name": 1}': "name must be a string, got 1",
        '{"sizes": 3}': "sizes must be a list, got 3",
        '{"sizes": [1, "2"]}': "sizes[1] must be an integer, got '2'",
        '{"pair": [1]}': "pair must have 2 entries, got 1",
        '{"limit": 1.5}': "limit must be an integer, got 1.5",
    }
    for text, message in bad.items():
        with pytest.raises(ValueError) as e:
            from_dict(Outer, json.loads(text))
        assert str(e.value) == message, text


def test_configs_round_trip_through_json_and_k1_stays_legal(tmp_path, tiny_corpus):
    for cfg in TRAIN_PRESETS.values():
        assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert ModelConfig.from_dict({**MODEL_PRESETS["tiny"].to_dict(), "history": 1}).history == 1
    k1 = apply_overrides(TRAIN_PRESETS["tiny"], ["model.history=1", "steps=2", "continuation_steps=0",
                                                 "warmup_steps=1", "log_every=1", "val_every=2", "ckpt_every=2"])
    assert WorldModel.load(train(k1, tmp_path / "k1", tiny_corpus, progress=False)).config.history == 1


@pytest.mark.parametrize("override, message", [
    ("steps=-5", "steps must be >= 0, got -5"),
    ("log_every=0", "log_every must be >= 1, got 0"),
    ("batch_size=abc", "batch_size must be an integer, got 'abc'"),
    ("model=3", "model must be an object with ModelConfig fields, got 3"),
    ("lr=NaN", "lr must be a finite number, got nan"),
    ("lr=0", "lr must be > 0, got 0.0"),
    ("pad_prob=1.5", "pad_prob must be <= 1, got 1.5"),
    ("keep_periodic=0", "keep_periodic must be >= 1, got 0"),
    ("model.patch=0", "model: patch must be >= 1, got 0"),
    ('model.patch="3"', "model.patch must be an integer, got '3'"),
    ("model.predictor_hidden=[32,0]", "model: predictor_hidden sizes must be >= 1, got (32, 0)"),
    ("mask.frac_low=0.95", "mask: frac_low 0.95 is above frac_high 0.9"),
    ("mask.p_full=-0.1", "mask: p_full must be >= 0, got -0.1"),
    ('attention="flash"', "attention must be default or math, got 'flash'"),
    ("steps=0", None),  # legal: a continuation-only schedule
    # a floor above the peak ramped the learning rate up 3000x; a warm-up past stage 1 never decayed
    ("min_lr=0.001", "min_lr 0.001 must be <= lr 0.0003: stage 1's cosine decays from lr to min_lr"),
    ("warmup_steps=13", "warmup_steps 13 must be <= steps 12: stage 1 warms up within its steps, then decays"),
    ("model.pad_action=1e300", "model: pad_action 1e+300 must lie in ns2d's action box [0, 4]: the action an "
                               "episode's start is padded with"),  # (a float32 overflow deep in training)
    ("mask.p_rect=1e308", "mask: p_rect must be <= 1000000.0, got 1e+308"),
])
def test_set_overrides_are_type_and_range_checked(override, message):
    if message is None:
        apply_overrides(TRAIN_PRESETS["tiny"], [override])
        return
    with pytest.raises(ValueError) as e:
        apply_overrides(TRAIN_PRESETS["tiny"], [override])
    assert str(e.value) == message


def test_range_checks_hold_for_direct_construction():
    with pytest.raises(ValueError, match="patch must be >= 1"):
        ModelConfig(patch=0)  # not a ZeroDivisionError
    with pytest.raises(ValueError, match="no pattern"):
        MaskConfig(p_rect=0, p_pixels=0, p_rows=0)
    with pytest.raises(ValueError, match="steps \\+ continuation_steps must be >= 1"):
        TrainConfig(steps=0, continuation_steps=0)


@pytest.mark.parametrize("args, message", [
    (["--set", "steps=-5"], "steps must be >= 0, got -5"),
    (["--max-steps", "-1"], "--max-steps must be >= 1, got -1"),
    (["--max-steps", "0"], "--max-steps must be >= 1, got 0"),
    (["--set", "log_every=0"], "log_every must be >= 1, got 0"),
    (["--set", "batch_size=abc"], "batch_size must be an integer, got 'abc'"),
    (["--set", "model=3"], "model must be an object with ModelConfig fields, got 3"),
    (["--device", "bogus"], "--device 'bogus' is not a device: cpu, cuda, cuda:N or auto"),
    (["--device", "cuda"], "--device cuda: no CUDA device is available"),
    (["--device", "meta"], "--device 'meta': training runs on cpu or cuda"),
    (["--threads", "-1"], "--threads must be >= 1, got -1"),
    (["--threads", "0"], "--threads must be >= 1, got 0"),
])
def test_train_options_fail_in_one_line_before_anything_runs(tmp_path, tiny_corpus, capsys, args, message):
    if args[:2] == ["--device", "cuda"] and torch.cuda.is_available():
        pytest.skip("a CUDA device is available here")
    out = tmp_path / "run"
    code = main(["train", "--preset", "tiny", "--data", str(tiny_corpus), "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"pdejepa train: error: {message}") and err.count("\n") == 1, err
    assert not out.exists()


def test_windows_that_would_not_fit_in_memory_are_refused_before_anything_runs(tmp_path, tiny_corpus, capsys,
                                                                               monkeypatch):
    """batch_size and val_windows were bounded alone: 65,536 windows of 194 frames asked numpy for
    42 GiB (a traceback), or, under the free memory, took it from a shared machine."""
    monkeypatch.setattr("pdejepa.limits.available_memory", lambda: 2**30)  # 1 GiB free: half of it is the bound
    out = tmp_path / "big"
    code = main(["train", "--preset", "tiny", "--data", str(tiny_corpus), "--out", str(out), "--no-progress",
                 "--set", "val_windows=16384", "horizon=40"])  # 16,392 windows x 44 frames x 3.5 kB: 2.4 GiB
    err = capsys.readouterr().err
    assert code == 2 and "the windows' frames (batch_size 8 + val_windows 16384, each history 4 + horizon 40 " \
        "frames) asks for about 2.4 GiB, more than half of the 1.0 GiB" in err and err.count("\n") == 1, err
    assert not out.exists()


def _committed_copy_with(tmp_path, edit):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(COMMITTED, ckpt)
    meta = json.loads((ckpt / "meta.json").read_text())
    edit(meta)
    (ckpt / "meta.json").write_text(json.dumps(sealed(meta)))  # resealed: its content is what is checked
    return ckpt


def test_an_edited_meta_that_was_not_resealed_is_refused_before_its_content_is_read(tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(COMMITTED, ckpt)
    meta = json.loads((ckpt / "meta.json").read_text())
    meta["model_config"]["heads"] = 1  # a config that type-checks and would build another model
    (ckpt / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"meta.json does not match its own hash \(meta_sha256\)"):
        WorldModel.load(ckpt)
    del meta["meta_sha256"]
    (ckpt / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="has no meta_sha256"):
        WorldModel.load(ckpt)
    # a null edited into NaN hashes as the null it was (strict JSON writes NaN as null): refused as edited
    text = json.dumps(sealed(json.loads((COMMITTED / "meta.json").read_text())))
    assert '"fused": null' in text
    (ckpt / "meta.json").write_text(text.replace('"fused": null', '"fused": NaN'))
    with pytest.raises(ValueError, match="holds a NaN or infinite number"):
        WorldModel.load(ckpt)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m["model_config"].update(patch="3"), "model_config.patch must be an integer, got '3'"),
    (lambda m: m.update(model_config=None), "model_config must be an object with ModelConfig fields, got None"),
    (lambda m: m.pop("model_config"), "model_config must be an object with ModelConfig fields, got None"),
    (lambda m: m["model_config"].update(colour=1), "unknown config key model_config.colour"),
    (lambda m: m["model_config"].update(heads=3), "model_config: width 64 is not divisible by heads 3"),
])
def test_a_bad_model_config_in_meta_is_a_one_line_error_naming_the_file(tmp_path, edit, message):
    WorldModel.load(COMMITTED)  # the committed checkpoint loads as it is
    ckpt = _committed_copy_with(tmp_path, edit)
    with pytest.raises(ValueError) as e:
        WorldModel.load(ckpt)
    assert str(e.value).startswith(f"{ckpt / 'meta.json'}: {message}") and "\n" not in str(e.value)


def test_name_value_settings_parse_json_values_else_the_word_and_refuse_unknown_names():
    from pdejepa.typed_config import parse_settings, parse_value

    assert [parse_value(v) for v in ("true", "3", "0.25", "1e-3", "newton", "none")] == [True, 3, 0.25, 1e-3,
                                                                                         "newton", "none"]
    assert type(parse_value("3")) is int and type(parse_value("3.0")) is float
    assert parse_settings(" refine=newton, refine_steps=2,,goal_window=false", ("refine", "refine_steps",
                                                                               "goal_window"), "--x") == {
        "refine": "newton", "refine_steps": 2, "goal_window": False}
    for bad in ("refine", "sample=3", "=3"):
        with pytest.raises(ValueError, match=r"--x .*is not NAME=VALUE with NAME one of refine, refine_steps"):
            parse_settings(bad, ("refine", "refine_steps"), "--x")
