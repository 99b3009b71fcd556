"""Atomic writes: the new content on success; on failure the old file intact and no temp file left; permissions."""

from __future__ import annotations

import os
import stat

import pytest

from kinetext.atomic import atomic_path, atomic_write_bytes, atomic_write_text


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_write_bytes_and_text_replace_the_file(tmp_path):
    target = tmp_path / "deep" / "er" / "f.bin"
    assert atomic_write_bytes(target, b"\x00\x01old") == target
    assert target.read_bytes() == b"\x00\x01old"
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    text = tmp_path / "t.json"
    atomic_write_text(text, "héllo\nwörld\n", fsync=True)
    assert text.read_bytes() == "héllo\nwörld\n".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep", "t.json"]
    assert sorted(p.name for p in (tmp_path / "deep" / "er").iterdir()) == ["f.bin"]


def test_atomic_path_gives_a_temp_file_beside_the_target_with_its_suffix(tmp_path):
    target = tmp_path / "clip.mp4"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".clip.mp4.") and tmp.suffix == ".mp4"
        assert tmp.exists() and tmp.stat().st_size == 0 and not target.exists()
        tmp.write_bytes(b"video")
    assert target.read_bytes() == b"video"
    with atomic_path(target, suffix=".tmp", fsync=True) as tmp:
        assert tmp.suffix == ".tmp"
        tmp.write_bytes(b"again")
    assert target.read_bytes() == b"again"
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_failure_keeps_the_old_file_and_removes_the_temp(tmp_path, error):
    target = tmp_path / "m.npy"
    target.write_bytes(b"old content")
    with pytest.raises(error), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise error("interrupted")
    assert target.read_bytes() == b"old content"
    assert [p.name for p in tmp_path.iterdir()] == ["m.npy"]


def test_failure_without_an_old_file_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic_write_bytes(tmp_path / "a.txt", "not bytes")  # type: ignore[arg-type]  # fails inside the write
    with pytest.raises(ValueError), atomic_path(tmp_path / "b.png"):
        raise ValueError("writer failed")
    assert list(tmp_path.iterdir()) == []


def test_a_writer_that_removes_the_temp_file_still_fails_cleanly(tmp_path):
    with pytest.raises(FileNotFoundError), atomic_path(tmp_path / "c.bin") as tmp:
        tmp.unlink()
    assert list(tmp_path.iterdir()) == []


def test_permissions(tmp_path):
    a = atomic_write_bytes(tmp_path / "a", b"x")
    assert _mode(a) == 0o644  # readable by all, like an ordinary file (mkstemp alone would give 0o600)
    b = atomic_write_text(tmp_path / "b", "x", mode=0o640)
    assert _mode(b) == 0o640
    c = atomic_write_bytes(tmp_path / "c", b"x", mode=None)
    assert _mode(c) == 0o600  # mode=None keeps mkstemp's owner-only mode
    a.chmod(0o600)
    atomic_write_bytes(a, b"y")  # replacing a file gives the new file the requested mode, not the old one's
    assert _mode(a) == 0o644 and a.read_bytes() == b"y"
