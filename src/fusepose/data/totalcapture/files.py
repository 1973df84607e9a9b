"""Readers of the Total Capture files, each converting units and axes once, at the boundary.

**World axes.** Total Capture's Vicon world is y up, in inches (positions) or metres (camera
translations). fusepose's world is z up, in millimetres. The map is the rotation of +90 degrees
about x, ``(x, y, z)_fusepose = (x, -z, y)_vicon`` (:data:`WORLD_FROM_VICON`, a proper rotation:
handedness is kept), applied to positions, joint orientations (``q -> q_A (x) q``), the IMU
reference frames (``q_ref -> q_A (x) q_ref``) and cameras (``R -> R A^T``). Quantities local to a
segment or a sensor (``.sensors`` readings, ``calib_imu_bone``) are unchanged.

Files (see DATASETS.md for where they come from):

- ``*.sensors`` (:func:`read_sensors`): line 1 ``<n_sensors> <n_frames>``; per frame a line with
  the **1-based** frame index, then ``n_sensors`` lines ``<Name> <values>``: 7 values for
  ``_Xsens.sensors`` (``qw qx qy qz`` scalar first, acceleration xyz in m/s^2 in the sensor frame),
  13 for ``_Xsens_AuxFields.sensors`` (then gyroscope and magnetometer xyz).
- ``*_calib_imu_ref.txt`` / ``*_calib_imu_bone.txt`` (:func:`read_imu_offsets`): a line with the
  sensor count, then ``<Name> x y z w`` per sensor (scalar last).
- ``gt_skel_gbl_pos.txt`` / ``gt_skel_gbl_ori.txt`` (:func:`read_gt_positions`,
  :func:`read_gt_orientations`): a header of tab-separated joint names, then one line per frame
  of tab-separated cells ``x y z`` (inches) or ``x y z w`` (each joint's frame, local to world);
  lines end with a tab; no frame column.
- ``calibration.cal`` (:func:`read_cameras`): :func:`fusepose.io.rigs.read_totalcapture_rig`, then
  the axis map.

Malformed content raises :class:`~fusepose.io.errors.FormatError` naming ``file:line``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.geometry.cameras import Camera
from fusepose.io.errors import FormatError
from fusepose.io.rigs import read_totalcapture_rig
from fusepose.io.text import is_number
from fusepose.rotations import quat_canonical, quat_mul

__all__ = [
    "INCH_MM",
    "SENSOR_NAMES",
    "VICON_JOINTS",
    "WORLD_FROM_VICON",
    "SensorStream",
    "read_sensors",
    "read_imu_offsets",
    "read_gt_positions",
    "read_gt_orientations",
    "read_cameras",
    "vicon_to_world",
    "world_to_vicon",
    "rotation_to_world",
]

INCH_MM = 25.4

#: The 13 Xsens sensors in the order of the ``.sensors`` files.
SENSOR_NAMES = (
    "Head",
    "Sternum",
    "Pelvis",
    "L_UpArm",
    "R_UpArm",
    "L_LowArm",
    "R_LowArm",
    "L_UpLeg",
    "R_UpLeg",
    "L_LowLeg",
    "R_LowLeg",
    "L_Foot",
    "R_Foot",
)

_KNOWN_SENSORS = {n.lower() for n in SENSOR_NAMES}

#: The 21 Vicon joints of the ground-truth files, in their column order.
VICON_JOINTS = (
    "Hips",
    "Spine",
    "Spine1",
    "Spine2",
    "Spine3",
    "Neck",
    "Head",
    "RightShoulder",
    "RightArm",
    "RightForeArm",
    "RightHand",
    "LeftShoulder",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
)

_S = math.sqrt(0.5)
#: xyzw rotation from Vicon axes (y up) to fusepose's world (z up): +90 degrees about x.
WORLD_FROM_VICON = (_S, 0.0, 0.0, _S)
_A = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))


def vicon_to_world(points: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` Vicon axes (y up) -> fusepose world axes (z up); units unchanged."""
    return torch.stack([points[..., 0], -points[..., 2], points[..., 1]], dim=-1)


def world_to_vicon(points: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`vicon_to_world`."""
    return torch.stack([points[..., 0], points[..., 2], -points[..., 1]], dim=-1)


def rotation_to_world(q: torch.Tensor) -> torch.Tensor:
    """``(..., 4)`` xyzw orientations into the Vicon world -> into fusepose's: ``q_A (x) q``."""
    return quat_canonical(quat_mul(q.new_tensor(WORLD_FROM_VICON).expand_as(q), q))


@dataclass(frozen=True)
class SensorStream:
    """The readings of one ``.sensors`` file (``T`` frames, ``S`` sensors).

    Attributes:
        path: the file.
        names: the ``S`` sensor names in file order.
        frames: ``(T,)`` the file's frame numbers (1-based, as written).
        quaternions: ``(T, S, 4)`` xyzw sensor orientations in each sensor's reference frame
            (converted from the file's scalar-first order).
        acceleration: ``(T, S, 3)`` m/s^2, sensor frame, gravity included.
        gyroscope, magnetometer: ``(T, S, 3)`` for ``_AuxFields`` files, else None.
        fps: 60 (the Xsens rate of the dataset).
    """

    path: Path
    names: tuple[str, ...]
    frames: torch.Tensor
    quaternions: torch.Tensor
    acceleration: torch.Tensor
    gyroscope: torch.Tensor | None = None
    magnetometer: torch.Tensor | None = None
    fps: float = 60.0

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    def select(self, names: tuple[str, ...] | list[str]) -> torch.Tensor:
        """``(T, K, 4)`` quaternions of the sensors ``names`` (any order, case-insensitive)."""
        low = [n.lower() for n in self.names]
        missing = [n for n in names if n.lower() not in low]
        if missing:
            raise ValueError(f"{self.path}: no sensor {missing}; the file has {list(self.names)}")
        return self.quaternions[:, [low.index(n.lower()) for n in names]]


def _numbers(words: list[str], path: Path, line: int, what: str) -> list[float]:
    try:
        return [float(w) for w in words]
    except ValueError:
        bad = next(w for w in words if not is_number(w))
        raise FormatError(f"{path}:{line}: {what}: {bad!r} is not a number") from None


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None


def read_sensors(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> SensorStream:
    """Read a Total Capture ``_Xsens.sensors`` or ``_Xsens_AuxFields.sensors`` file.

    Returns:
        :class:`SensorStream`; quaternions are scalar-last (xyzw), frames as written (1-based).

    Raises:
        FormatError: naming ``file:line``: a bad header, a frame number out of sequence, a sensor
        line with the wrong name or value count, a non-numeric value, or a file that ends before
        the frame count of its header.
    """
    path = Path(path)
    lines = _lines(path)
    if not lines or not lines[0].strip():
        raise FormatError(f"{path}:1: empty file; expected '<n_sensors> <n_frames>'")
    head = lines[0].split()
    if len(head) != 2 or not all(w.isdigit() for w in head):
        raise FormatError(f"{path}:1: header must be '<n_sensors> <n_frames>', got {lines[0]!r}")
    n_sensors, n_frames = int(head[0]), int(head[1])
    if n_sensors < 1:
        raise FormatError(f"{path}:1: header gives {n_sensors} sensors")
    names: list[str] = []
    width = 0
    values: list[list[float]] = []
    frames: list[int] = []
    i = 1
    for f in range(n_frames):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise FormatError(
                f"{path}:{len(lines) + 1}: file ends after {f} of the {n_frames} frames its header "
                "announces (truncated?)"
            )
        words = lines[i].split()
        if len(words) != 1 or not words[0].lstrip("-").isdigit():
            raise FormatError(
                f"{path}:{i + 1}: expected the frame number {f + 1}, got {lines[i]!r}"
            )
        if int(words[0]) != f + 1:
            raise FormatError(f"{path}:{i + 1}: frame number {words[0]} where {f + 1} was expected")
        frames.append(int(words[0]))
        i += 1
        for s in range(n_sensors):
            if i >= len(lines):
                raise FormatError(
                    f"{path}:{len(lines) + 1}: file ends inside frame {f + 1} (sensor {s + 1} of "
                    f"{n_sensors}; truncated?)"
                )
            words = lines[i].split()
            if not words:
                raise FormatError(f"{path}:{i + 1}: empty line inside frame {f + 1}")
            if f == 0:
                if words[0].lower() not in _KNOWN_SENSORS or words[0] in names:
                    raise FormatError(
                        f"{path}:{i + 1}: sensor {words[0]!r} is not one of {list(SENSOR_NAMES)} "
                        "or repeats"
                    )
                names.append(words[0])
                if s == 0:
                    width = len(words) - 1
                    if width not in (7, 13):
                        raise FormatError(
                            f"{path}:{i + 1}: a sensor line has {width} values; expected 7 "
                            "(quaternion, acceleration) or 13 (and gyroscope, magnetometer)"
                        )
            elif words[0] != names[s]:
                raise FormatError(
                    f"{path}:{i + 1}: sensor {words[0]!r} where {names[s]!r} was expected"
                )
            if len(words) - 1 != width:
                raise FormatError(
                    f"{path}:{i + 1}: sensor {words[0]} has {len(words) - 1} values, "
                    f"expected {width}"
                )
            values.append(_numbers(words[1:], path, i + 1, f"sensor {words[0]}"))
            i += 1
    rest = [k for k in range(i, len(lines)) if lines[k].strip()]
    if rest:
        raise FormatError(
            f"{path}:{rest[0] + 1}: content after the {n_frames} frames the header announces"
        )
    data = torch.tensor(values, dtype=torch.float64).reshape(n_frames, n_sensors, width)
    quats = quat_canonical(data[..., [1, 2, 3, 0]])  # wxyz -> xyzw
    aux = width == 13
    return SensorStream(
        path=path,
        names=tuple(names),
        frames=torch.tensor(frames, dtype=torch.long),
        quaternions=quats.to(dtype),
        acceleration=data[..., 4:7].to(dtype),
        gyroscope=data[..., 7:10].to(dtype) if aux else None,
        magnetometer=data[..., 10:13].to(dtype) if aux else None,
    )


def read_imu_offsets(
    path: str | PathLike[str], to_world: bool = False, dtype: torch.dtype = torch.float64
) -> dict[str, torch.Tensor]:
    """Read a ``calib_imu_ref.txt`` or ``calib_imu_bone.txt`` file: sensor name -> ``(4,)`` xyzw.

    Args:
        path: the file (a count line, then ``<Name> x y z w`` per sensor, scalar last).
        to_world: the quaternions map into the Vicon world (``calib_imu_ref``): turn them into
            fusepose's world (module docstring). Leave False for ``calib_imu_bone``.
    """
    path = Path(path)
    rows = [(n, line.split()) for n, line in enumerate(_lines(path), start=1) if line.strip()]
    if not rows or len(rows[0][1]) != 1 or not rows[0][1][0].isdigit():
        line = rows[0][0] if rows else 1
        raise FormatError(f"{path}:{line}: first line must be the sensor count")
    count = int(rows[0][1][0])
    if len(rows) - 1 != count:
        last = rows[-1][0]
        raise FormatError(
            f"{path}:{last}: the header announces {count} sensors, the file has "
            f"{len(rows) - 1} (truncated?)"
        )
    out: dict[str, torch.Tensor] = {}
    for n, words in rows[1:]:
        if len(words) != 5:
            raise FormatError(f"{path}:{n}: expected '<Name> x y z w', got {' '.join(words)!r}")
        q = torch.tensor(_numbers(words[1:], path, n, f"sensor {words[0]}"), dtype=torch.float64)
        norm = float(q.norm())
        if abs(norm - 1.0) > 1e-2:
            raise FormatError(
                f"{path}:{n}: sensor {words[0]}: |q| = {norm:.4g}, not a unit quaternion"
            )
        q = q / norm
        out[words[0]] = (rotation_to_world(q) if to_world else quat_canonical(q)).to(dtype)
    return out


def _read_table(path: Path, width: int, what: str) -> tuple[tuple[str, ...], torch.Tensor]:
    lines = _lines(path)
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise FormatError(f"{path}:1: empty file; expected a header of joint names")
    names = tuple(c.strip() for c in lines[0].split("\t") if c.strip())
    if len(names) < 2:
        raise FormatError(f"{path}:1: header must be tab-separated joint names, got {lines[0]!r}")
    values: list[list[float]] = []
    for n, line in enumerate(lines[1:], start=2):
        cells = line.rstrip("\r\n").split("\t")
        while cells and not cells[-1].strip():
            cells.pop()  # the trailing tab
        if len(cells) != len(names):
            raise FormatError(
                f"{path}:{n}: {len(cells)} cells, the header names {len(names)} joints"
            )
        row: list[float] = []
        for name, cell in zip(names, cells, strict=True):
            words = cell.split()
            if len(words) != width:
                raise FormatError(
                    f"{path}:{n}: joint {name}: {len(words)} values, expected {width} ({what})"
                )
            row += _numbers(words, path, n, f"joint {name}")
        values.append(row)
    data = torch.tensor(values, dtype=torch.float64).reshape(len(values), len(names), width)
    return names, data


def read_gt_positions(
    path: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> tuple[tuple[str, ...], torch.Tensor]:
    """Read ``gt_skel_gbl_pos.txt``: the joint names and ``(T, J, 3)`` positions in mm, fusepose
    world (inches x 25.4, then the axis map of the module docstring)."""
    names, data = _read_table(Path(path), 3, "x y z")
    return names, vicon_to_world(data * INCH_MM).to(dtype)


def read_gt_orientations(
    path: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> tuple[tuple[str, ...], torch.Tensor]:
    """Read ``gt_skel_gbl_ori.txt``: the joint names and ``(T, J, 4)`` xyzw orientations of each
    joint's frame, local to fusepose's world (scalar-last in the file, axis map applied)."""
    path = Path(path)
    names, data = _read_table(path, 4, "x y z w")
    norm = data.norm(dim=-1, keepdim=True)
    bad = (norm - 1.0).abs() > 1e-2
    if bool(bad.any()):
        t, j = (int(v) for v in bad.squeeze(-1).nonzero()[0])
        raise FormatError(
            f"{path}:{t + 2}: joint {names[j]}: |q| = {float(norm[t, j]):.4g}, "
            "not a unit quaternion"
        )
    return names, rotation_to_world(data / norm).to(dtype)


def read_cameras(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> list[Camera]:
    """The cameras of ``calibration.cal`` in fusepose's world (mm, z up): ``R -> R A^T``,
    named ``cam1``... as the videos number them."""
    A = torch.tensor(_A, dtype=torch.float64)
    out = []
    for cam in read_totalcapture_rig(path, dtype=torch.float64):
        out.append(
            Camera(
                K=cam.K,
                R=cam.R @ A.T,
                t=cam.t,
                dist=cam.dist,
                image_size=cam.image_size,
                name=cam.name,
            ).to(dtype)
        )
    return out
