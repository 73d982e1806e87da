"""Checkpoints: weights in safetensors, everything else in JSON; written atomically, never unpickled.

A checkpoint is a directory holding ``model.safetensors`` (the weights), ``meta.json``
(format tag, configs, step, the weights' SHA-256, and its own: ``meta_sha256``, of the rest of
it, so that an edited config is caught as an edited weight is) and optionally
``train_state.safetensors`` (optimizer moments and RNG states, for bit-exact resume; its SHA-256
is in meta.json too). It
is written into a temporary sibling and renamed into place, so an interrupted save never
leaves a half-written checkpoint under the final name: a kill between the two renames leaves
the previous one as ``.NAME.old`` (which a training run recovers from).
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from pdejepa import files, typed_config
from pdejepa.files import dumps_json, read_json, sha256_file, write_json

COMMITTED = Path(__file__).resolve().parent / "checkpoints"  # the models and RL policies shipped with the package
FORMAT = "pdejepa-checkpoint"
FORMAT_VERSION = 1
MODEL_FILE, META_FILE, STATE_FILE = "model.safetensors", "meta.json", "train_state.safetensors"


def save_checkpoint(path: Path, weights: dict[str, torch.Tensor], meta: dict,
                    train_state: dict[str, torch.Tensor] | None = None, damaged_ok: bool = False) -> Path:
    """Write a checkpoint directory atomically, replacing an older checkpoint of the same name
    (never another folder: a user's, another command's; ``damaged_ok``: :func:`check_replaceable`'s);
    a link is written through, not replaced."""
    path = Path(path).resolve() if Path(path).is_symlink() else Path(path)
    check_replaceable(path, damaged_ok)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = files.plain_folder(Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")))
    try:
        files.save_tensors({k: v.detach().contiguous().cpu() for k, v in weights.items()}, tmp / MODEL_FILE)
        meta = {**meta, "format": FORMAT, "format_version": FORMAT_VERSION,
                "model_sha256": sha256_file(tmp / MODEL_FILE)}
        if train_state is not None:
            files.save_tensors({k: v.detach().contiguous().cpu() for k, v in train_state.items()}, tmp / STATE_FILE)
            meta["train_state_sha256"] = sha256_file(tmp / STATE_FILE)
        write_json(tmp / META_FILE, sealed(meta), sort_keys=True)
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.old")
            if old.is_symlink() or old.is_file():
                old.unlink()
            elif old.exists():
                shutil.rmtree(old)
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return path


def check_replaceable(path: Path, damaged_ok: bool = False) -> None:
    """Refuse to replace ``path`` unless it is absent, an empty folder, or an older checkpoint of
    this format holding nothing of its own (a probe fitted into it, a tuned point, a user's note):
    replacing deletes the folder. ``damaged_ok``: also a folder of a checkpoint's files alone whose
    meta.json is unreadable (a training run's own ``latest``, which its resume found broken)."""
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return
    try:
        ours = path.is_dir() and read_json(path / META_FILE).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        ours = damaged_ok and path.is_dir() and {p.name for p in path.iterdir()} <= {MODEL_FILE, META_FILE, STATE_FILE}
    if not ours:
        raise ValueError(f"{path} exists and is not a pdejepa checkpoint (no {META_FILE} of this format): "
                         "a checkpoint replaces only an older checkpoint; choose another path")
    extra = sorted(p.name for p in path.iterdir() if p.name not in (MODEL_FILE, META_FILE, STATE_FILE))
    if extra:
        raise ValueError(f"checkpoint {path} holds files of its own ({', '.join(extra[:4])}"
                         f"{', ...' if len(extra) > 4 else ''}), which a new checkpoint there would delete: "
                         "move them out (or copy the checkpoint elsewhere) first")


def meta_digest(meta: dict) -> str:
    """The SHA-256 of a checkpoint's meta.json content but its own hash (canonical JSON)."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    return hashlib.sha256(dumps_json(body, indent=None, sort_keys=True).encode()).hexdigest()


def _finite(value) -> bool:
    """Whether a JSON value holds no NaN or infinite number (which strict JSON writes as null)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


def sealed(meta: dict) -> dict:
    """``meta`` with its own hash, as save_checkpoint writes it."""
    return {**meta, "meta_sha256": meta_digest(meta)}


def read_meta(path: Path, config_type: type | None = None) -> dict:
    """meta.json of a checkpoint directory, validated (clear errors for foreign directories and,
    given the model's ``config_type``, for a model_config that does not type-check)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    meta_path = path / META_FILE
    if not path.is_dir() or not meta_path.is_file():
        raise ValueError(f"{path} is not a pdejepa checkpoint directory (no {META_FILE})")
    meta = read_json(meta_path)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a pdejepa checkpoint (format tag missing or foreign)")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format version {meta.get('format_version')} is not supported")
    if not _finite(meta):  # (written as null: a NaN or Infinity there was edited in, and hashes as null)
        raise ValueError(f"{meta_path} holds a NaN or infinite number: it was edited or is corrupt")
    if "meta_sha256" not in meta:
        raise ValueError(f"{meta_path} has no meta_sha256 (written by an older pdejepa?): it cannot be verified")
    if meta_digest(meta) != meta["meta_sha256"]:
        raise ValueError(f"{meta_path} does not match its own hash (meta_sha256): it was edited or is corrupt")
    if config_type is not None:
        try:
            typed_config.from_dict(config_type, meta.get("model_config"), "model_config.")
        except ValueError as e:
            raise ValueError(f"{meta_path}: {e}") from None
    return meta


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    try:
        return load_file(path)
    except (SafetensorError, OSError, ValueError) as e:
        raise ValueError(f"{path} is corrupt or not a safetensors file: {e}") from e


def _verified(path: Path, meta: dict, key: str) -> Path:
    if key not in meta:
        raise ValueError(f"{path.parent / META_FILE} has no {key} (written by an older pdejepa?): "
                         f"{path.name} cannot be verified")
    if sha256_file(path) != meta[key]:
        raise ValueError(f"{path} does not match the hash in {META_FILE}: the checkpoint is corrupt")
    return path


def load_checkpoint(path: Path, with_train_state: bool = False, config_type: type | None = None):
    """(weights, meta[, train_state]) of a checkpoint directory; verifies the files' hashes (and,
    given ``config_type``, its model config's types)."""
    path = Path(path)
    meta = read_meta(path, config_type)
    model_path = path / MODEL_FILE
    if not model_path.is_file():
        raise ValueError(f"{path} has no {MODEL_FILE}")
    weights = load_tensors(_verified(model_path, meta, "model_sha256"))
    if not with_train_state:
        return weights, meta
    state_path = path / STATE_FILE
    if not state_path.is_file():
        raise ValueError(f"{path} holds no training state ({STATE_FILE}); it cannot be resumed")
    return weights, meta, load_tensors(_verified(state_path, meta, "train_state_sha256"))
