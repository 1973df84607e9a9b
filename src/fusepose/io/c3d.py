"""C3D marker files (the biomechanics labs' format: Vicon, Qualisys, Visual3D, OpenSim, Pose2Sim),
written through the ``c3d`` package.

What :func:`write_c3d` writes, for readers to rely on:

- ``POINT``: one point per marker, float storage (``POINT:SCALE`` -1), ``POINT:UNITS`` ``mm``,
  ``POINT:RATE`` the frame rate, ``POINT:LABELS`` the marker names; no analog channels.
- Axes: the world frame of the camera calibration, as they are (a z-up world stays z-up;
  ``POINT:X_SCREEN`` ``+X`` and ``POINT:Y_SCREEN`` ``+Z`` tell a viewer so).
- Frames: C3D holds one row per frame at a constant rate, so rows run from the first frame
  number to the last; a frame number the capture does not have is a row of invalid points.
  The header's first frame is 1 at the capture's first frame (as Pose2Sim numbers its TRC
  files), so a frame's time is ``(row) / rate`` from the first. Frame numbers spanning more
  than :data:`SPARSE_ROWS` times the frames given (numbers that count something else) give one
  row a frame instead, with a warning.
- A missing marker is C3D's invalid point (residual -1, position 0), which readers such as
  ``ezc3d`` and OpenSim return as missing (NaN).

The ``c3d`` package (MIT, numpy only) writes the binary layout; fusepose chooses only what is
above. Written atomically (:func:`fusepose.io.atomic.atomic_write`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.io.atomic import atomic_write

__all__ = ["SPARSE_ROWS", "write_c3d"]

#: Frame numbers spanning more than this many times the frames given are not filled row by row
#: (they count something else, such as milliseconds): one row a frame given, with a warning.
SPARSE_ROWS = 10


def write_c3d(
    path: str | PathLike[str],
    points: torch.Tensor,
    labels: Sequence[str],
    frames: torch.Tensor,
    rate: float,
) -> Path:
    """``points (T, M, 3)`` world mm (NaN where missing) at ``frames (T,)`` (increasing frame
    numbers) -> a C3D file (module docstring); returns ``path``."""
    import c3d

    if points.ndim != 3 or points.shape[-1] != 3 or points.shape[1] != len(labels):
        raise ValueError(
            f"points must be (T, {len(labels)}, 3) for {len(labels)} labels, got "
            f"{tuple(points.shape)}"
        )
    if frames.shape != points.shape[:1]:
        raise ValueError(f"frames must be ({points.shape[0]},), got {tuple(frames.shape)}")
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be > 0, got {rate}")
    f = frames.detach().cpu().to(torch.long).numpy()
    if len(f) > 1 and not bool((np.diff(f) > 0).all()):
        raise ValueError("frames must increase")
    p = points.detach().cpu().to(torch.float64).numpy()
    rows = int(f[-1] - f[0] + 1) if len(f) else 0
    at = f - f[0] if len(f) else f
    if rows > SPARSE_ROWS * max(len(f), 1):  # frame numbers far apart (times, not counts)
        warnings.warn(
            f"{path}: the frame numbers {int(f[0])}..{int(f[-1])} hold {len(f)} frames; the C3D "
            "gets one row a frame given, not one a frame number",
            stacklevel=2,
        )
        rows, at = len(f), np.arange(len(f))
    table = np.zeros((rows, len(labels), 5), dtype=np.float32)
    table[..., 3] = -1.0  # every point invalid until given
    if len(f):
        seen = np.isfinite(p).all(-1)
        table[at, :, :3] = np.where(seen[..., None], p, 0.0)
        table[at, :, 3] = np.where(seen, 0.0, -1.0)
    writer = c3d.Writer(point_rate=float(rate), analog_rate=0.0, point_scale=-1.0)
    no_analog = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(row, no_analog) for row in table])
    writer.set_point_labels(list(labels))
    writer.set_start_frame(1)
    writer.set_screen_axis("+X", "+Z")
    with warnings.catch_warnings():  # the package's note that the file holds no analog data
        warnings.filterwarnings("ignore", "No analog data", UserWarning)
        return atomic_write(path, writer.write, binary=True)
