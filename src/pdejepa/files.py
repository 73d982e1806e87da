"""How pdejepa writes files: one rule for every file, and one writer at a time.

Every file the project writes goes through :func:`atomic_write` (or a helper built on it): the
content goes to a temporary sibling, is flushed and fsynced, and is renamed onto the final
name, so a crash or a kill leaves either the old file or the new one, never a half-written
one. JSON is strict (a non-finite float is written as ``null``, never as ``NaN``).
:func:`exclusive` takes an advisory lock that a second writer of the same output is refused
by, before it touches anything.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path


class Busy(RuntimeError):
    """Another process holds the lock on an output."""


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def atomic_write(path: str | Path):
    """Yield the path of a temporary sibling of ``path`` to write; on success it is fsynced and
    renamed onto ``path``, on an exception it is removed and ``path`` is left as it was."""
    path = Path(path)
    check_writable_file(path)
    make_folder(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
    os.fchmod(fd, 0o666 & ~_umask())  # the permissions a plain open() would give (mkstemp's are 0600)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        fsync(tmp)
        os.replace(tmp, path)
        fsync(path.parent)  # the rename itself survives a power cut
    finally:
        tmp.unlink(missing_ok=True)


def fsync(path: str | Path) -> None:
    """Flush a file's or a folder's (its entries') content to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def save_tensors(tensors: dict, path: str | Path) -> Path:
    """safetensors' ``save_file`` with the permissions a plain open() gives (it writes 0600)."""
    from safetensors import SafetensorError
    from safetensors.torch import save_file

    try:
        save_file(tensors, str(path))
    except SafetensorError as e:  # (its I/O errors, a full disk among them, come as this)
        raise OSError(f"cannot write {path}: {str(e).splitlines()[0]}") from None
    os.chmod(path, 0o666 & ~_umask())
    return Path(path)


def plain_folder(path: Path) -> Path:
    """``path`` (a folder made by mkdtemp, owner-only) given the permissions mkdir gives."""
    path.chmod(0o777 & ~_umask())
    return path


def write_text(path: str | Path, text: str) -> Path:
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def json_safe(obj):
    """``obj`` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def dumps_json(obj, indent: int | None = 2, sort_keys: bool = False) -> str:
    """Strict JSON (an undefined number is ``null``), as every file and printed summary is written."""
    return json.dumps(json_safe(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def write_json(path: str | Path, obj, indent: int | None = 2, sort_keys: bool = False) -> Path:
    return write_text(path, dumps_json(obj, indent, sort_keys) + "\n")


def read_json(path: str | Path):
    """The JSON value in ``path``; a ValueError naming the file when it is not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """``fig.savefig`` through :func:`atomic_write` (the temporary name keeps the suffix, which
    matplotlib reads the format from)."""
    with atomic_write(check_figure_path(path)) as tmp:
        fig.savefig(tmp, format=Path(path).suffix.lower()[1:], **kwargs)
    return Path(path)


FIGURE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")  # matplotlib's Agg


def check_figure_path(path: str | Path) -> Path:
    """``path``, if its suffix names a format matplotlib writes (checked before the figure is
    computed); else a one-line error."""
    if Path(path).suffix.lower()[1:] not in FIGURE_FORMATS:
        raise ValueError(f"{path}: a figure's file name must end in its format, one of "
                         f"{', '.join('.' + f for f in FIGURE_FORMATS)}")
    check_writable_file(path)
    return Path(path)


def check_new_figure(path: str | Path, force: bool) -> Path:
    """:func:`check_figure_path`, and a one-line error where a file stands at ``path`` unless
    ``force``: a figure command replaces what is there (another command's figure, a user's file)
    only when asked to."""
    path = check_figure_path(path)
    if path.exists() and not force:
        raise ValueError(f"{path} exists; pass --force to replace it")
    return path


def lock_path(output: str | Path) -> Path:
    """The lock file of an output (a file or a directory, existing or not): a hidden sibling,
    so two writers agree on it whether or not the output exists yet."""
    output = Path(output).resolve()  # a link and its target are one output, and share one lock
    return output.with_name(f".{output.name}.lock")


def make_folder(path: str | Path) -> Path:
    """``mkdir -p path``, with a one-line error naming the file that stands where a folder must. A
    link to a folder not made yet makes that folder (the lock already follows links)."""
    path = Path(path)
    try:
        (path.resolve() if path.is_symlink() else path).mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in (path, *path.parents) if p.exists() and not p.is_dir()), path)
        raise ValueError(f"cannot make the folder {path}: {blocker} is a file, not a folder") from None
    except OSError as e:
        raise ValueError(f"cannot make the folder {path}: {e.strerror}") from None
    return path


def check_writable_file(path: str | Path) -> None:
    """A one-line error where ``path`` (a file about to be written) is a folder."""
    if Path(path).is_dir():
        raise ValueError(f"{path} is a folder, where a file is to be written: move it away or write elsewhere")


# the files that say what a folder holds, by what wrote it
OUTPUT_KINDS = {"training run": ("metrics.jsonl", "latest", "config.json"),
                "checkpoint": ("meta.json", "model.safetensors"), "evaluation": ("results.json",),
                "tune": ("tune.json", "study.db", "trials"), "RL policy": ("policy.json",),
                "quickstart": ("table.json",)}


def check_output_kind(out: str | Path, kind: str, option: str = "--out") -> None:
    """A one-line error where folder ``out`` holds another command's output than ``kind``'s (an
    evaluation written into a training run, a run trained into a checkpoint): ``--force`` replaces
    an output of its own kind, never another's."""
    out = Path(out)
    if not out.is_dir():
        return
    for other, markers in OUTPUT_KINDS.items():
        found = [m for m in markers if (out / m).exists()]
        if other != kind and found:
            raise ValueError(f"{option} {out} holds {other} output ({', '.join(found)}), not {kind} output: "
                             "choose another folder")


def check_not_in_checkpoint(path: str | Path, what: str) -> None:
    """A one-line error where file ``path`` lies in a checkpoint's or an RL policy's folder: a file
    there blocks the checkpoint's replacement and resumes, and one named like theirs replaces it."""
    folder = Path(path).resolve().parent
    for kind in ("checkpoint", "RL policy"):
        found = [m for m in OUTPUT_KINDS[kind] if (folder / m).exists()]
        if found:
            raise ValueError(f"{path} lies in the {kind} {folder} ({', '.join(found)}): write {what} elsewhere")


def corpus_report_folder(corpus: str | Path, out_dir: str | Path | None) -> Path:
    """Where ``data describe`` and ``data audit`` write a corpus's reports: ``out_dir``, default the
    corpus's folder; refused when it holds another command's output (a checkpoint, a run)."""
    out = Path(out_dir) if out_dir is not None else Path(corpus).resolve().parent
    check_output_kind(out, "corpus report")
    return out


@contextlib.contextmanager
def exclusive(output: str | Path, what: str):
    """Hold the advisory lock of ``output`` for the block; raise :class:`Busy` at once (before
    anything is written) when another process holds it. The lock dies with its process, so a
    killed writer never leaves a stale lock behind; a block that fails removes the lock file it
    made, so a refused command leaves the folder as it found it."""
    path = lock_path(output)
    new_folders = [p for p in (path.parent, *path.parent.parents) if not p.exists()]  # deepest first
    make_folder(path.parent)
    fd, made = _locked(path, what, output)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        try:
            yield
        except BaseException:
            if made:  # still held: a writer that opened this file meanwhile is refused, one after it makes its own
                path.unlink(missing_ok=True)
                for folder in new_folders:  # the folders made for the lock, where nothing else came to be
                    with contextlib.suppress(OSError):
                        folder.rmdir()
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def checkpoint_writer(checkpoint: str | Path, what: str):
    """Hold the lock of ``checkpoint`` (one writer of its readouts or tuned points at a time) and,
    where it lies in a training run (``RUN/latest``), the run's: a run that trains meanwhile
    replaces that checkpoint, and what was written into it would be bound to a model gone."""
    checkpoint = Path(checkpoint)
    run = checkpoint.resolve().parent
    in_run = any((run / m).exists() for m in OUTPUT_KINDS["training run"] if m != "latest")
    with exclusive(run, "training run") if in_run else contextlib.nullcontext(), exclusive(checkpoint, what):
        yield


def _locked(path: Path, what: str, output) -> tuple[int, bool]:
    """The descriptor of lock file ``path``, locked, and whether this call made the file. A file
    that a failed writer removed between our open and our lock is not the lock any more: retried."""
    for _ in range(10):
        try:
            try:
                fd, made = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644), True
            except FileExistsError:
                fd, made = os.open(path, os.O_RDWR), False
        except FileNotFoundError:  # removed between the two opens
            continue
        except OSError as e:
            raise ValueError(f"cannot write {what} {output}: its lock {path}: {e.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise Busy(f"{what} {output} is in use by process {holder}; wait for it to finish "
                       f"(or write elsewhere)") from None
        try:
            current = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            return fd, made
        os.close(fd)
    raise Busy(f"{what} {output}: its lock {path} keeps changing; another writer is starting or stopping")
