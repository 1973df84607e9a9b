"""Checkpoints written atomically and verified by a checksum.

File layout: a header line ``FUSEPOSE-CKPT 1 <payload bytes> <sha256 hex>\\n`` then the
``torch.save`` payload. :func:`save_checkpoint` writes a temporary file in the same folder,
fsyncs it and ``os.replace``-s it onto ``ckpt-<step>.pt`` (readers see the old file or the new
one, never a half-written one); older checkpoints beyond ``keep`` are removed only after the new
one is in place. :func:`load_checkpoint` refuses a truncated or corrupted file with
:class:`CheckpointError` naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
from pathlib import Path
from typing import Any

import torch

MAGIC = b"FUSEPOSE-CKPT 1 "
_NAME = re.compile(r"^ckpt-(\d+)\.pt$")


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, truncated, corrupted or not a fusepose checkpoint."""


def checkpoint_path(folder: str | Path, step: int) -> Path:
    """``folder/ckpt-<step, 8 digits>.pt``."""
    return Path(folder) / f"ckpt-{step:08d}.pt"


def list_checkpoints(folder: str | Path) -> list[Path]:
    """Checkpoints in ``folder``, oldest step first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def save_checkpoint(state: dict[str, Any], folder: str | Path, step: int, keep: int = 2) -> Path:
    """Write ``state`` atomically as ``ckpt-<step>.pt`` and prune all but the newest ``keep``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    payload = buffer.getvalue()
    header = MAGIC + f"{len(payload)} {hashlib.sha256(payload).hexdigest()}\n".encode()
    final = checkpoint_path(folder, step)
    tmp = folder / f".{final.name}.tmp-{os.getpid()}"
    with open(tmp, "wb") as fh:
        fh.write(header)
        fh.write(payload)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    try:  # make the rename durable
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:  # pragma: no cover - platforms without directory fsync
        pass
    for old in list_checkpoints(folder)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
    return final


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and verify a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: the file is missing, has no fusepose header, is shorter or longer than
            its header says (truncated), or its checksum does not match (corrupted).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    data = path.read_bytes()
    end = data.find(b"\n")
    if not data.startswith(MAGIC) or end < 0:
        raise CheckpointError(f"checkpoint {path} is not a fusepose checkpoint (bad header)")
    try:
        size_text, digest = data[len(MAGIC):end].decode().split()
        size = int(size_text)
    except ValueError:
        raise CheckpointError(f"checkpoint {path} has a corrupted header") from None
    payload = data[end + 1:]
    if len(payload) != size:
        raise CheckpointError(
            f"checkpoint {path} is truncated or padded: {len(payload)} payload bytes, header says {size}"
        )
    if hashlib.sha256(payload).hexdigest() != digest:
        raise CheckpointError(f"checkpoint {path} is corrupted: its SHA-256 does not match the header")
    return torch.load(io.BytesIO(payload), map_location=map_location, weights_only=False)


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The newest ``ckpt-*.pt`` in ``folder`` (not verified), or None."""
    found = list_checkpoints(folder)
    return found[-1] if found else None
