"""A run folder belongs to one training run.

:func:`claim_run_folder` is called by the trainer before anything is written:

- an empty or new folder is used as it is;
- a folder holding anything (an earlier run, or files of the user's) is refused with
  :class:`RunFolderError`, unless the run resumes (``--resume``: its checkpoints are this run's)
  or ``overwrite`` is set (the files a run writes are deleted first: ``config.json``,
  ``metrics.csv``, ``eval.json``, ``checkpoints/``, ``tensorboard/``; other files are kept);
- a resumed run must have the checkpoint's config except for the step budget (``optim.steps``),
  the folder (``output_dir``) and the progress bar (:func:`config_differences`);
- :func:`lock_run_folder` holds an exclusive lock (``.fusepose-train.lock``, ``flock``) for the
  whole run: a second run in the same folder is refused while the first is alive. The kernel
  releases the lock when the process ends, however it ends, so a killed run leaves no lock
  that blocks its resume.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fusepose.engine.config import TrainConfig, to_dict

LOCK_NAME = ".fusepose-train.lock"
#: What a run writes into its folder (deleted by ``overwrite``).
RUN_FILES = ("config.json", "metrics.csv", "eval.json", "checkpoints", "tensorboard")
#: Config fields a resumed run may change.
RESUMABLE_CHANGES = frozenset({"optim.steps", "output_dir", "progress"})

try:  # pragma: no cover - every POSIX system has it
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock, the other checks still apply
    fcntl = None


class RunFolderError(ValueError):
    """The run folder holds another run, is in use, or does not match the resumed config."""


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def config_differences(a: TrainConfig | dict, b: TrainConfig | dict) -> list[str]:
    """Dotted names of the fields (``"optim.lr"``) where two configs differ, sorted, leaving
    out :data:`RESUMABLE_CHANGES`."""
    fa = _flat(a if isinstance(a, dict) else to_dict(a))
    fb = _flat(b if isinstance(b, dict) else to_dict(b))
    return sorted(
        k for k in fa.keys() | fb.keys() if k not in RESUMABLE_CHANGES and fa.get(k) != fb.get(k)
    )


def check_resumed_config(cfg: TrainConfig, saved: dict, checkpoint: Path) -> None:
    """Refuse to resume ``checkpoint`` (config ``saved``) with a config that differs in more than
    :data:`RESUMABLE_CHANGES`, naming each field with both values."""
    diff = config_differences(cfg, saved)
    if diff:
        now, then = _flat(to_dict(cfg)), _flat(saved)
        fields = ", ".join(
            f"{k} ({then.get(k)!r} in the checkpoint, {now.get(k)!r} now)" for k in diff
        )
        raise RunFolderError(
            f"--resume: {checkpoint} was trained with another config: {fields}; only "
            "optim.steps may change on resume (start a new run in another folder instead)"
        )


def _contents(folder: Path) -> list[str]:
    if not folder.exists():
        return []
    if not folder.is_dir():
        raise RunFolderError(f"output folder {folder} is a file, not a folder")
    return sorted(p.name for p in folder.iterdir() if p.name != LOCK_NAME)


def claim_run_folder(folder: str | os.PathLike[str], resume: bool, overwrite: bool) -> None:
    """Check that ``folder`` may take this run (module docstring); with ``overwrite``, delete
    an earlier run's files. Call it with the folder locked (:func:`lock_run_folder`)."""
    folder = Path(folder)
    found = _contents(folder)
    if not found or resume:
        return
    if overwrite:
        for name in RUN_FILES:
            path = folder / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()
        return
    ours = [n for n in found if n in RUN_FILES]
    what = "holds an earlier run" if ours else "is not empty"
    listed = ", ".join(found[:5]) + (f" and {len(found) - 5} more" if len(found) > 5 else "")
    raise RunFolderError(
        f"output folder {folder} {what} ({listed}): continue it with --resume auto, replace it "
        "with --overwrite, or choose another --output"
    )


def _acquire(path: Path, folder: Path) -> int:
    """An open descriptor of ``path`` holding its exclusive ``flock``."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
            os.close(fd)
            raise RunFolderError(
                f"output folder {folder} is in use by another run ({holder or 'unknown'}, "
                f"lock {path}): wait for it to end or choose another --output"
            ) from None
        try:  # the holder may have ended and removed the file between our open and flock
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


@contextmanager
def lock_run_folder(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the run folder's exclusive lock for the ``with`` block (creating the folder).

    Raises:
        RunFolderError: another live process holds it.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"output folder {folder} is a file, not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = _acquire(path, folder)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}\n".encode(), 0)
        try:
            yield folder
        finally:
            path.unlink(missing_ok=True)
    finally:
        os.close(fd)
