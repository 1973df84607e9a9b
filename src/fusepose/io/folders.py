"""Output folders written as one transaction, and the refusal of folders fusepose did not write.

A set of outputs (a capture's exports, a demo report) is one unit: :func:`folder_transaction`
yields an empty staging folder next to the destination, the caller writes every file there, and
on success the staging folder takes the destination's place by a rename (an atomic exchange of
the two folders where Linux offers ``renameat2(RENAME_EXCHANGE)``, else two renames). A failure or a
kill before that point leaves the destination as it was: never new CSVs beside old JSON. Each
committed folder holds a marker file (:data:`MARKER`, JSON) listing the files of its set; the
next commit replaces that set as a whole and keeps every other entry of the folder (the user's
files, hard-linked into the new folder). Staging folders are named
``.<name>.fusepose-<pid>-<random>``; one whose process is gone (a killed run) is removed by the
next transaction on the same destination. Folders get the mode ``mkdir`` gives under the umask
(an existing destination keeps its own), files the mode of :mod:`fusepose.io.atomic`.

:func:`check_output_folder` is what a command calls first, before any work: a destination that
exists, is not empty and holds no marker (a folder of the user's) is refused unless
``overwrite``; a destination that is a file is always refused.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from fusepose.io.atomic import atomic_write_text

MARKER = ".fusepose-output"


class OutputFolderError(ValueError):
    """An output folder that fusepose must not write into (a file, or a folder of the user's)."""


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _listed(folder: Path) -> set[str]:
    """Names of the previous set (the marker's list), empty without a readable marker."""
    try:
        files = json.loads((folder / MARKER).read_text(encoding="utf-8")).get("files", [])
    except (OSError, ValueError, AttributeError):
        return set()
    return {f for f in files if isinstance(f, str) and "/" not in f and f not in ("", ".", "..")}


def check_output_folder(
    folder: str | os.PathLike[str], overwrite: bool = False, option: str = "--out"
) -> Path:
    """Refuse ``folder`` when it is a file, or a non-empty folder without :data:`MARKER` (unless
    ``overwrite``); ``option`` names the command-line option in the message."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputFolderError(f"{option} {folder}: is a file, not a folder")
    if folder.is_dir() and not (folder / MARKER).is_file() and not overwrite:
        found = sorted(p.name for p in folder.iterdir())
        if found:
            listed = ", ".join(found[:5]) + (
                f" and {len(found) - 5} more" if len(found) > 5 else ""
            )
            raise OutputFolderError(
                f"{option} {folder}: the folder is not empty and fusepose did not write it "
                f"({listed}); give an empty or new folder, or --overwrite to write into it"
            )
    return folder


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - another user's live process
        return True
    return True


def remove_stale_staging(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the staging folders of ``folder`` left by processes that are gone; returns them."""
    folder = Path(folder)
    removed = []
    prefix = f".{folder.name}.fusepose-"
    if not folder.parent.is_dir():
        return removed
    for p in folder.parent.iterdir():
        if not p.name.startswith(prefix) or not p.is_dir():
            continue
        pid = p.name[len(prefix) :].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where the system cannot."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    return False  # pragma: no cover - e.g. a file system without the flag


def _keep_foreign(old: Path, new: Path) -> None:
    """Hard-link (else copy) the entries of ``old`` outside its previous set into ``new``."""
    previous = _listed(old) | {MARKER}
    for entry in old.iterdir():
        if entry.name in previous or (new / entry.name).exists():
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.copytree(entry, new / entry.name, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, new / entry.name)


def _link_or_copy(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    if os.path.islink(src):
        os.symlink(os.readlink(src), dst)
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


@contextmanager
def folder_transaction(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a staging folder; on a normal exit its files become ``folder``'s set at once.

    On an exception the staging folder is removed and ``folder`` is left as it was.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputFolderError(f"{folder}: is a file, not a folder")
    folder.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(folder)
    stage = Path(
        tempfile.mkdtemp(prefix=f".{folder.name}.fusepose-{os.getpid()}-", dir=folder.parent)
    )
    try:
        yield stage
        names = sorted(p.name for p in stage.iterdir())
        atomic_write_text(stage / MARKER, json.dumps({"files": names}, indent=1) + "\n")
        mode = (folder.stat().st_mode & 0o7777) if folder.is_dir() else 0o777 & ~_umask()
        os.chmod(stage, mode)
        if folder.is_dir():
            _keep_foreign(folder, stage)
            if not _exchange(stage, folder):  # pragma: no cover - fallback: two renames
                old = Path(
                    tempfile.mkdtemp(
                        prefix=f".{folder.name}.fusepose-{os.getpid()}-", dir=folder.parent
                    )
                )
                os.rmdir(old)
                os.rename(folder, old)
                os.rename(stage, folder)
                stage = old
        else:
            os.rename(stage, folder)
    finally:
        shutil.rmtree(stage, ignore_errors=True)  # after an exchange: the previous set


def relocate(
    paths: Mapping[str, Path], stage: Path, folder: str | os.PathLike[str]
) -> dict[str, Path]:
    """Paths written inside ``stage`` -> the same paths inside ``folder`` (after the commit)."""
    return {k: Path(folder) / Path(p).relative_to(stage) for k, p in paths.items()}
