"""Exports of a capture's poses: CSV, NPZ, JSON and TRC, each written atomically.

- CSV (:func:`write_pose_csv`): long format, one row per frame and joint, ``frame,joint,x,y,z`` in
  mm; empty cells where a joint is missing. :func:`read_pose_csv` reads it back.
- NPZ (:func:`write_npz`): named arrays (``numpy.load``).
- JSON (:func:`write_json`): plain lists, ``null`` where missing.
- TRC (:func:`write_trc`): the OpenSim/Pose2Sim marker format in **metres**; by default in
  Pose2Sim's Y-up axes, ``trc (X, Y, Z) = world (y, z, x)`` for a z-up world (``y_up=False``
  keeps the world axes). :func:`fusepose.io_formats.read_trc` reads it back.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fusepose._checks import check_last_dims
from fusepose.capture._atomic import atomic_write, atomic_write_text
from fusepose.io_formats import FormatError


def _check(poses: torch.Tensor, names: Sequence[str], frames: torch.Tensor) -> None:
    check_last_dims(poses, "poses", (len(names), 3))
    if poses.ndim != 3 or frames.shape != poses.shape[:1]:
        raise ValueError(f"poses must be (T, J, 3) and frames (T,), got {tuple(poses.shape)} and "
                         f"{tuple(frames.shape)}")


def _num(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ""


def write_pose_csv(path: str | PathLike[str], poses: torch.Tensor, names: Sequence[str],
                   frames: torch.Tensor) -> Path:
    """``poses (T, J, 3)`` mm of joints ``names`` at frame numbers ``frames (T,)`` -> CSV."""
    _check(poses, names, frames)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "joint", "x", "y", "z"])
    for f, pose in zip(frames.tolist(), poses.detach().to(torch.float64).cpu().tolist(), strict=True):
        for name, p in zip(names, pose, strict=True):
            w.writerow([int(f), name, *(_num(v) for v in p)])
    return atomic_write_text(path, buf.getvalue())


def read_pose_csv(path: str | PathLike[str]) -> tuple[torch.Tensor, tuple[str, ...], torch.Tensor]:
    """Read :func:`write_pose_csv` output -> ``(poses (T, J, 3), names, frames (T,))``."""
    path = Path(path)
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    if not rows or rows[0] != ["frame", "joint", "x", "y", "z"]:
        raise FormatError(f"{path}:1:1: expected the header frame,joint,x,y,z")
    frames: list[int] = []
    names: list[str] = []
    values: list[list[float]] = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != 5:
            raise FormatError(f"{path}:{n}:{min(len(row), 5) + 1}: expected 5 columns, got {len(row)}")
        try:
            f = int(row[0])
            xyz = [float(c) if c else math.nan for c in row[2:]]
        except ValueError:
            raise FormatError(f"{path}:{n}:1: not a number in {row}") from None
        if not frames or frames[-1] != f:
            frames.append(f)
        if len(frames) == 1:
            names.append(row[1])
        values.append(xyz)
    J = len(names)
    if J == 0 or len(values) != J * len(frames):
        raise FormatError(f"{path}:{len(rows)}:1: every frame must list the same {J} joints")
    return (torch.tensor(values, dtype=torch.float64).reshape(len(frames), J, 3), tuple(names),
            torch.tensor(frames))


def write_npz(path: str | PathLike[str], arrays: Mapping[str, Any]) -> Path:
    """Named arrays (tensors, numpy arrays, lists of strings) -> ``.npz``."""
    data = {k: (v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v))
            for k, v in arrays.items()}
    return atomic_write(path, lambda f: np.savez(f, **data), binary=True)


def _jsonable(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu()
        if x.dtype == torch.bool or not torch.is_floating_point(x):
            return x.tolist()
        return _jsonable(x.tolist())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def write_json(path: str | PathLike[str], data: Mapping[str, Any]) -> Path:
    """A mapping with tensors/floats inside -> JSON (NaN and inf become ``null``)."""
    return atomic_write_text(path, json.dumps(_jsonable(data), indent=1) + "\n")


def write_trc(path: str | PathLike[str], poses: torch.Tensor, names: Sequence[str],
              frames: torch.Tensor, rate: float, y_up: bool = True) -> Path:
    """``poses (T, J, 3)`` world mm -> a TRC marker file in metres (empty cells where missing).

    Args:
        rate: frames per second (``DataRate``); times are ``frame index / rate`` from 0.
        y_up: write Pose2Sim's Y-up axes (``(y, z, x)`` of a z-up world), else the world axes.
    """
    _check(poses, names, frames)
    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    p = poses.detach().to(torch.float64).cpu() / 1000.0
    if y_up:
        p = p[..., [1, 2, 0]]
    T, J = p.shape[:2]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{T}\t{J}\tm\t{rate:g}\t{int(frames[0]) if T else 0}\t{T}",
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"X{j}\tY{j}\tZ{j}" for j in range(1, J + 1)),
        "",
    ]
    for i, (f, pose) in enumerate(zip(frames.tolist(), p.tolist(), strict=True)):
        cells = [_num(v) for xyz in pose for v in xyz]
        lines.append("\t".join([str(int(f)), repr(i / rate), *cells]))
    return atomic_write_text(path, "\n".join(lines) + "\n")
