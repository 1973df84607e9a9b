"""The one atomic file write of the package: a reader sees the old file or the complete new one.

Every output fusepose writes (exports, reports, checkpoints, configs) goes through
:func:`atomic_write`: the content is written to a temporary file in the destination folder,
flushed and fsynced, given the mode a plain ``open(path, "w")`` would create (``0o666`` less the
process umask: 0644 under umask 022, where :func:`tempfile.mkstemp` alone gives 0600), then
renamed over the destination with :func:`os.replace`, and the folder is fsynced so the rename is
durable. If anything fails the temporary file is removed: no partial and no ``.tmp`` file stays.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from os import PathLike
from pathlib import Path
from typing import IO


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems without directory fsync
        pass
    finally:
        os.close(fd)


def atomic_write(
    path: str | PathLike[str], write: Callable[[IO], object], binary: bool = False
) -> Path:
    """Call ``write(file)`` on a temporary sibling of ``path``, then rename it onto ``path``.

    Text files are UTF-8 with newlines written as given. Returns ``path`` as a :class:`Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        kwargs = {} if binary else {"encoding": "utf-8", "newline": ""}
        with os.fdopen(fd, "wb" if binary else "w", **kwargs) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_text(path: str | PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(text))


def atomic_write_bytes(path: str | PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data), binary=True)
