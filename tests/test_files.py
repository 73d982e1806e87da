"""The one rule for writing files: old or new content, never half; strict JSON; plain
permissions; one writer at a time (a real second process is refused)."""

import json
import os
import stat
import subprocess
import sys

import pytest

from pdejepa import files


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with files.atomic_write(path) as tmp:
            tmp.write_text("half of the new")
            raise RuntimeError("killed mid-write")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["out.txt"]
    files.write_text(path, "new")
    assert path.read_text() == "new" and os.listdir(tmp_path) == ["out.txt"]


def test_files_get_the_permissions_of_a_plain_open(tmp_path):
    old = os.umask(0o022)
    try:
        files.write_text(tmp_path / "a.txt", "x")
        with open(tmp_path / "b.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    mode = lambda name: stat.S_IMODE((tmp_path / name).stat().st_mode)  # noqa: E731
    assert mode("a.txt") == mode("b.txt") == 0o644


def test_json_is_strict(tmp_path):
    files.write_json(tmp_path / "r.json", {"ci": float("nan"), "x": [1.5, float("inf")], "n": 3})
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text, parse_constant=lambda c: pytest.fail(c)) == {"ci": None, "x": [1.5, None], "n": 3}


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    out = tmp_path / "result"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pdejepa.files import exclusive\n"
                               "with exclusive(sys.argv[1], 'output'):\n print('held', flush=True); time.sleep(60)",
                               str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(files.Busy, match=f"output {out} is in use by process {holder.pid}"):
            with files.exclusive(out, "output"):
                pytest.fail("entered a held lock")
    finally:
        holder.kill()
        holder.wait()
    with files.exclusive(out, "output"):  # released with its process: no stale lock
        assert not out.exists()


def test_a_refused_block_removes_the_lock_file_it_made_and_keeps_one_it_found(tmp_path):
    out = tmp_path / "result"
    with pytest.raises(ValueError, match="refused"):
        with files.exclusive(out, "output"):
            assert files.lock_path(out).exists()
            raise ValueError("refused")
    assert list(tmp_path.iterdir()) == []  # as it found the folder
    with pytest.raises(ValueError, match="refused"):
        with files.exclusive(tmp_path / "a" / "b" / "result", "output"):
            raise ValueError("refused")
    assert list(tmp_path.iterdir()) == []  # and the folders it made for the lock
    with files.exclusive(out, "output"):  # a run that succeeds keeps its lock file beside its output
        out.write_text("done")
    with pytest.raises(ValueError, match="refused"):
        with files.exclusive(out, "output"):
            raise ValueError("refused")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".result.lock", "result"]


def test_a_lock_file_removed_between_open_and_lock_is_not_taken_for_the_lock(tmp_path, monkeypatch):
    """A writer that opened the lock file of a writer that then failed and removed it must not
    lock the removed file (a third writer would lock a new one beside it): it opens again."""
    out, flock, calls = tmp_path / "result", files.fcntl.flock, []

    def flock_after_a_removal(fd, op):
        if not calls:
            files.lock_path(out).unlink()  # the failed writer's cleanup, just before our lock
        calls.append(fd)
        return flock(fd, op)

    monkeypatch.setattr(files.fcntl, "flock", flock_after_a_removal)
    with files.exclusive(out, "output"):
        assert len(calls) == 2 and files.lock_path(out).exists()
        assert os.fstat(calls[-1]).st_ino == os.stat(files.lock_path(out)).st_ino
