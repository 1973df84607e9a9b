"""The one atomic write: modes as the umask gives, nothing partial or temporary left on failure."""

import os
import stat

import pytest
import torch

from fusepose.engine.checkpoint import load_checkpoint, save_checkpoint
from fusepose.io.atomic import atomic_write, atomic_write_bytes, atomic_write_text


@pytest.fixture
def umask():
    """Set the process umask for one test, restoring it after."""
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("mask, want", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_mode_is_what_the_umask_gives(tmp_path, umask, mask, want):
    umask(mask)
    assert _mode(atomic_write_text(tmp_path / "a.txt", "x")) == want
    assert _mode(atomic_write_bytes(tmp_path / "b.bin", b"x")) == want
    plain = tmp_path / "plain.txt"
    plain.write_text("x")  # what open() gives, the reference
    assert _mode(plain) == want


def test_replaces_content_and_creates_folders(tmp_path):
    target = tmp_path / "deep" / "er" / "out.csv"
    atomic_write_text(target, "a,b\r\n1,2\n")
    assert target.read_bytes() == b"a,b\r\n1,2\n"  # newlines as given
    atomic_write_text(target, "new")
    assert target.read_text() == "new"


@pytest.mark.parametrize("binary", [False, True])
def test_failed_write_keeps_old_file_and_no_temp(tmp_path, binary):
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def boom(f):
        f.write(b"half" if binary else "half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, boom, binary=binary)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_checkpoints_use_it(tmp_path, umask, monkeypatch):
    umask(0o022)
    path = save_checkpoint({"w": torch.ones(2)}, tmp_path, step=3)
    assert _mode(path) == 0o644
    assert torch.equal(load_checkpoint(path)["w"], torch.ones(2))

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint({"w": torch.zeros(2)}, tmp_path, step=4)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_capture_exports_have_the_normal_mode(tmp_path, umask):
    from fusepose.capture.export import write_json, write_npz, write_pose_csv, write_trc

    umask(0o022)
    poses, names, frames = torch.zeros(2, 3, 3), ["a", "b", "c"], torch.arange(2)
    written = [
        write_pose_csv(tmp_path / "p.csv", poses, names, frames),
        write_npz(tmp_path / "p.npz", {"poses": poses}),
        write_json(tmp_path / "p.json", {"ok": True}),
        write_trc(tmp_path / "p.trc", poses, names, frames, rate=30.0),
    ]
    assert [_mode(p) for p in written] == [0o644] * 4
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written)
