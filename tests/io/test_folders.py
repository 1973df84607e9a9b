"""Output folders as one transaction: all new or all old, the user's files kept, no leftovers."""

from __future__ import annotations

import json
import os
import stat

import pytest

from fusepose.io.atomic import atomic_write_text
from fusepose.io.folders import (
    MARKER,
    OutputFolderError,
    check_output_folder,
    folder_transaction,
    relocate,
)


def _write(folder, names):
    with folder_transaction(folder) as stage:
        paths = {n: atomic_write_text(stage / n, f"new {n}") for n in names}
    return relocate(paths, stage, folder)


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_commit_replaces_the_previous_set_and_keeps_the_users_files(tmp_path):
    out = tmp_path / "out"
    paths = _write(out, ["a.csv", "b.json"])
    assert paths == {"a.csv": out / "a.csv", "b.json": out / "b.json"}
    assert json.loads((out / MARKER).read_text()) == {"files": ["a.csv", "b.json"]}
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "x").write_text("mine too")
    _write(out, ["a.csv"])  # b.json belonged to the previous set: gone
    assert _names(out) == [MARKER, "a.csv", "notes.txt", "sub"]
    assert (out / "notes.txt").read_text() == "mine" and (
        out / "sub" / "x"
    ).read_text() == "mine too"
    assert _names(tmp_path) == ["out"]


def test_a_failure_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    _write(out, ["a.csv", "b.json"])
    before = {n: (out / n).read_bytes() for n in _names(out)}
    with pytest.raises(RuntimeError, match="disk"):
        with folder_transaction(out) as stage:
            atomic_write_text(stage / "a.csv", "half of a new set")
            raise RuntimeError("disk full")
    assert {n: (out / n).read_bytes() for n in _names(out)} == before
    assert _names(tmp_path) == ["out"]


def test_modes_follow_the_umask_and_an_existing_folder_keeps_its_own(tmp_path):
    old = os.umask(0o027)
    try:
        _write(tmp_path / "new", ["a.csv"])
        assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == 0o750
        assert stat.S_IMODE((tmp_path / "new" / "a.csv").stat().st_mode) == 0o640
        (tmp_path / "new").chmod(0o700)
        _write(tmp_path / "new", ["a.csv"])
        assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == 0o700
    finally:
        os.umask(old)


def test_stale_staging_of_a_dead_process_is_removed_a_live_ones_kept(tmp_path):
    dead = tmp_path / ".out.fusepose-999999999-x"
    live = tmp_path / f".out.fusepose-{os.getpid()}-y"
    dead.mkdir()
    live.mkdir()
    _write(tmp_path / "out", ["a.csv"])
    assert _names(tmp_path) == [live.name, "out"]


def test_check_refuses_files_and_foreign_folders(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputFolderError, match="is a file"):
        check_output_folder(tmp_path / "f", overwrite=True)
    (tmp_path / "d").mkdir()
    check_output_folder(tmp_path / "d")  # empty: fine
    (tmp_path / "d" / "mine.txt").write_text("x")
    with pytest.raises(OutputFolderError, match=r"mine\.txt.*--overwrite"):
        check_output_folder(tmp_path / "d")
    check_output_folder(tmp_path / "d", overwrite=True)
    _write(tmp_path / "e", ["a.csv"])
    check_output_folder(tmp_path / "e")  # written by fusepose
    with pytest.raises(OutputFolderError, match="is a file"):
        with folder_transaction(tmp_path / "f"):
            pass
