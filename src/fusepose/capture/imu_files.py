"""IMU orientation files of a user's capture, their calibration offsets, and resampling.

Orientation CSV (:func:`read_imu_csv`, :func:`write_imu_csv`)::

    # optional comment lines start with '#'
    time,left_forearm_qx,left_forearm_qy,left_forearm_qz,left_forearm_qw,right_thigh_qx,...
    0.000,0.01,0.70,0.02,0.71,...
    0.010,,,,,...                  <- four empty cells: that sensor's reading is missing

- ``time`` in seconds, strictly increasing; then four columns per sensor, named
  ``<bone>_qx, <bone>_qy, <bone>_qz, <bone>_qw`` in that order (scalar-last, as everywhere in
  fusepose): raw sensor orientations in the sensor's reference frame (Eq. 5's ``q_sensor``).
- ``<bone>`` is an anatomical bone name (``left_forearm``, see :data:`fusepose.imu.IMU_SETS`) or the
  name of the joint owning the bone (``lwri``), as :func:`fusepose.imu.resolve_imu_joints` accepts.

Calibration file (:func:`read_imu_calibration`, :func:`write_imu_calibration`), TOML or JSON (by
suffix), one table per sensor, the offsets of :func:`fusepose.imu.calibrate`::

    [left_forearm]
    q_ref = [0.0, 0.0, 0.0, 1.0]    # sensor-reference-to-world
    q_bone = [0.1, 0.0, 0.0, 0.995] # sensor-to-bone
    q_rest = [...]                  # optional: the bone frame's world orientation at rest

Without ``q_rest`` the bone frame is fusepose's convention (:func:`default_rest_frames`: the frame
whose x axis is the rest bone), the one :func:`fusepose.imu.sensor_to_bone_offsets` estimates
``q_bone`` for when given those frames. Errors raise :class:`~fusepose.io_formats.FormatError`
naming ``file:line:column``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose._checks import check_last_dims
from fusepose.capture._atomic import atomic_write_text
from fusepose.io_formats import FormatError, parse_toml
from fusepose.rotations import quat_slerp
from fusepose.skeleton import Skeleton

_AXES = ("qx", "qy", "qz", "qw")


@dataclass
class ImuStream:
    """Orientation readings: ``times (N,)`` s, ``quaternions (N, K, 4)`` xyzw (NaN: missing)."""

    times: torch.Tensor
    bones: tuple[str, ...]
    quaternions: torch.Tensor


def _bones_from_header(header: list[str], path: Path) -> tuple[str, ...]:
    if not header or header[0].strip() != "time":
        raise FormatError(f"{path}:{{line}}:1: the first column must be 'time'")
    cols = [h.strip() for h in header[1:]]
    if len(cols) % 4:
        raise FormatError(f"{path}:{{line}}:{len(header)}: after 'time' come 4 columns per sensor, "
                          f"got {len(cols)}")
    bones = []
    for k in range(len(cols) // 4):
        group = cols[4 * k: 4 * k + 4]
        bone = group[0].removesuffix("_qx")
        for a, (name, axis) in enumerate(zip(group, _AXES, strict=True)):
            if name != f"{bone}_{axis}":
                raise FormatError(f"{path}:{{line}}:{2 + 4 * k + a}: expected column "
                                  f"'{bone}_{axis}', got {name!r}")
        bones.append(bone)
    if len(set(bones)) != len(bones):
        raise FormatError(f"{path}:{{line}}:2: sensors repeat in the header: {bones}")
    return tuple(bones)


def read_imu_csv(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> ImuStream:
    """Read an orientation CSV (module docstring) -> :class:`ImuStream`.

    Readings are unit-normalised; a reading whose norm is off by more than 10 % is an error (not
    a quaternion), as are a zero quaternion, a partly empty group, non-numbers and times that do
    not increase.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    rows = [(n, r) for n, r in enumerate(csv.reader(io.StringIO(text)), start=1)
            if r and not r[0].lstrip().startswith("#") and any(c.strip() for c in r)]
    if not rows:
        raise FormatError(f"{path}:1:1: empty file, expected a 'time,...' header")
    head_line, header = rows[0]
    try:
        bones = _bones_from_header(header, path)
    except FormatError as e:
        raise FormatError(str(e).replace("{line}", str(head_line))) from None
    width = 1 + 4 * len(bones)
    times, quats = [], []
    for n, row in rows[1:]:
        if len(row) != width:
            raise FormatError(f"{path}:{n}:{min(len(row), width) + 1}: expected {width} columns, "
                              f"got {len(row)}")
        values = []
        for c, cell in enumerate(row, start=1):
            cell = cell.strip()
            if not cell and c > 1:
                values.append(math.nan)
                continue
            try:
                values.append(float(cell))
            except ValueError:
                raise FormatError(f"{path}:{n}:{c}: not a number: {cell!r}") from None
            if not math.isfinite(values[-1]):
                raise FormatError(f"{path}:{n}:{c}: not finite: {cell!r} (leave the cell empty)")
        if times and values[0] <= times[-1][0]:
            raise FormatError(f"{path}:{n}:1: time {values[0]} does not increase "
                              f"(previous {times[-1][0]} on line {times[-1][1]})")
        times.append((values[0], n))
        q = values[1:]
        for k in range(len(bones)):
            group = q[4 * k: 4 * k + 4]
            empty = [math.isnan(x) for x in group]
            col = 2 + 4 * k
            if any(empty) and not all(empty):
                raise FormatError(f"{path}:{n}:{col + empty.index(True)}: sensor {bones[k]!r} "
                                  "has some empty cells: leave all four empty for a missing reading")
            if not any(empty):
                norm = math.sqrt(sum(x * x for x in group))
                if abs(norm - 1.0) > 0.1:
                    raise FormatError(f"{path}:{n}:{col}: sensor {bones[k]!r} quaternion has norm "
                                      f"{norm:.3g}, not a unit quaternion (x, y, z, w)")
        quats.append(q)
    t = torch.tensor([x for x, _ in times], dtype=torch.float64).to(dtype)
    q = torch.tensor(quats, dtype=torch.float64).reshape(len(quats), len(bones), 4)
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    return ImuStream(t, bones, q.to(dtype))


def _cell(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def write_imu_csv(path: str | PathLike[str], times: torch.Tensor, bones: Sequence[str],
                  quaternions: torch.Tensor) -> Path:
    """Write ``times (N,)`` s and ``quaternions (N, K, 4)`` (xyzw; NaN rows: missing) atomically."""
    check_last_dims(quaternions, "quaternions", (len(bones), 4))
    if quaternions.ndim != 3 or times.shape != quaternions.shape[:1]:
        raise ValueError(f"times must have shape (N,) and quaternions (N, K, 4), got "
                         f"{tuple(times.shape)} and {tuple(quaternions.shape)}")
    header = ["time"] + [f"{b}_{a}" for b in bones for a in _AXES]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    q = quaternions.detach().to(torch.float64).cpu()
    missing = ~torch.isfinite(q).all(-1)
    q = torch.where(missing[..., None], torch.nan, q)
    for t, row in zip(times.detach().to(torch.float64).cpu().tolist(), q.reshape(len(q), -1).tolist(),
                      strict=True):
        w.writerow([repr(float(t))] + [_cell(x) for x in row])
    return atomic_write_text(path, buf.getvalue())


# ------------------------------------------------------------------ calibration offsets
@dataclass
class ImuCalibration:
    """Per-sensor offsets: ``q_ref``, ``q_bone`` ``(K, 4)`` and optional ``q_rest`` ``(K, 4)``."""

    bones: tuple[str, ...]
    q_ref: torch.Tensor
    q_bone: torch.Tensor
    q_rest: torch.Tensor | None = None

    def select(self, bones: Sequence[str]) -> ImuCalibration:
        """The offsets of ``bones``, in that order (ValueError naming a bone without offsets)."""
        where = {b: i for i, b in enumerate(self.bones)}
        missing = [b for b in bones if b not in where]
        if missing:
            raise ValueError(f"calibration has no offsets for sensors {missing}; it has "
                             f"{list(self.bones)}")
        idx = torch.tensor([where[b] for b in bones], dtype=torch.long)
        rest = None if self.q_rest is None else self.q_rest[idx]
        return ImuCalibration(tuple(bones), self.q_ref[idx], self.q_bone[idx], rest)


def read_imu_calibration(path: str | PathLike[str],
                         dtype: torch.dtype = torch.float64) -> ImuCalibration:
    """Read a TOML or JSON calibration file (module docstring) -> :class:`ImuCalibration`."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".json":
        try:
            tables = json.loads(text)
        except json.JSONDecodeError as e:
            raise FormatError(f"{path}:{e.lineno}:{e.colno}: not valid JSON: {e.msg}") from None
        if not isinstance(tables, dict):
            raise FormatError(f"{path}:1:1: expected an object of sensors")
        lines = {k: 1 for k in tables}
    else:
        tables, lines = parse_toml(text, path)
    bones, rows = [], {"q_ref": [], "q_bone": [], "q_rest": []}
    for bone, table in tables.items():
        if not isinstance(table, dict):
            raise FormatError(f"{path}:{lines.get(bone, 1)}:1: sensor {bone!r} must be a table")
        bones.append(bone)
        for key in ("q_ref", "q_bone", "q_rest"):
            line = lines.get(f"{bone}.{key}", lines.get(bone, 1))
            if key not in table:
                if key == "q_rest":
                    continue
                raise FormatError(f"{path}:{lines.get(bone, 1)}:1: sensor {bone!r} has no {key!r}")
            value = table[key]
            if (not isinstance(value, list) or len(value) != 4
                    or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)):
                raise FormatError(f"{path}:{line}:1: {bone}.{key} must be 4 numbers [x, y, z, w]")
            norm = math.sqrt(sum(v * v for v in value))
            if abs(norm - 1.0) > 0.1:
                raise FormatError(f"{path}:{line}:1: {bone}.{key} has norm {norm:.3g}, not a unit "
                                  "quaternion")
            rows[key].append([v / norm for v in value])
    if not bones:
        raise FormatError(f"{path}:1:1: no sensor tables")
    if rows["q_rest"] and len(rows["q_rest"]) != len(bones):
        raise FormatError(f"{path}:1:1: give q_rest for every sensor or for none")
    def as_t(x: list) -> torch.Tensor:
        return torch.tensor(x, dtype=torch.float64).to(dtype)

    return ImuCalibration(tuple(bones), as_t(rows["q_ref"]), as_t(rows["q_bone"]),
                          as_t(rows["q_rest"]) if rows["q_rest"] else None)


def write_imu_calibration(path: str | PathLike[str], calibration: ImuCalibration) -> Path:
    """Write ``calibration`` as TOML (or JSON when ``path`` ends in ``.json``), atomically."""
    data = {}
    for k, bone in enumerate(calibration.bones):
        entry = {"q_ref": calibration.q_ref[k].tolist(), "q_bone": calibration.q_bone[k].tolist()}
        if calibration.q_rest is not None:
            entry["q_rest"] = calibration.q_rest[k].tolist()
        data[bone] = entry
    if Path(path).suffix.lower() == ".json":
        return atomic_write_text(path, json.dumps(data, indent=2) + "\n")
    out = []
    for bone, entry in data.items():
        out.append(f'["{bone}"]' if not bone.replace("_", "").isalnum() else f"[{bone}]")
        out += [f"{k} = [{', '.join(repr(float(v)) for v in val)}]" for k, val in entry.items()]
        out.append("")
    return atomic_write_text(path, "\n".join(out))


def default_rest_frames(skeleton: Skeleton, rest_pose: torch.Tensor,
                        joints: Sequence[int]) -> torch.Tensor:
    """``(K, 4)`` bone frames at rest: the minimal rotation taking ``+x`` onto each rest bone.

    ``rest_pose`` ``(J, 3)`` mm; the convention of the simulated suit
    (:func:`fusepose.data.synthetic.imu_sim.rest_frames`).
    """
    from fusepose.rotations import quat_between

    bones = skeleton.bone_vectors(rest_pose)[list(joints)]
    x = torch.zeros_like(bones)
    x[:, 0] = 1.0
    return quat_between(x, bones)


# ------------------------------------------------------------------ resampling
def resample_orientations(times: torch.Tensor, quaternions: torch.Tensor, new_times: torch.Tensor,
                          max_gap: float | None = None) -> torch.Tensor:
    """Slerp orientation streams onto other sample times (e.g. the camera frames).

    Args:
        times: ``(N,)`` increasing sample times, s.
        quaternions: ``(N, K, 4)`` xyzw, NaN where a reading is missing.
        new_times: ``(T,)`` times to sample at, s.
        max_gap: the longest interval (s) to interpolate across; default 2.5 times the median
            sample interval.

    Returns:
        ``(T, K, 4)``: NaN outside ``[times[0], times[-1]]``, where a bracketing reading is missing
        and across gaps longer than ``max_gap`` (a missing reading never gets invented).
    """
    check_last_dims(quaternions, "quaternions", (None, 4))
    if times.ndim != 1 or quaternions.ndim != 3 or quaternions.shape[0] != times.shape[0]:
        raise ValueError(f"times must be (N,) and quaternions (N, K, 4), got {tuple(times.shape)} "
                         f"and {tuple(quaternions.shape)}")
    if times.numel() < 1:
        raise ValueError("times must not be empty")
    t = times.to(torch.float64)
    s = new_times.to(torch.float64).reshape(-1)
    if max_gap is None:
        max_gap = 2.5 * float(t.diff().median()) if t.numel() > 1 else 0.0
    hi = torch.searchsorted(t, s, right=False).clamp(0, t.numel() - 1)
    lo = torch.where(t[hi] > s, (hi - 1).clamp_min(0), hi)
    inside = (s >= t[0]) & (s <= t[-1])
    span = t[hi] - t[lo]
    w = torch.where(span > 0, (s - t[lo]) / span.clamp_min(1e-300), 0.0)
    ok = inside & (span <= max_gap + 1e-12)
    q0, q1 = quaternions[lo], quaternions[hi]
    good = torch.isfinite(q0).all(-1) & torch.isfinite(q1).all(-1)
    safe0 = torch.where(good[..., None], q0, torch.tensor([0.0, 0, 0, 1], dtype=q0.dtype))
    safe1 = torch.where(good[..., None], q1, torch.tensor([0.0, 0, 0, 1], dtype=q0.dtype))
    out = quat_slerp(safe0, safe1, w[:, None].to(q0.dtype).expand(good.shape))
    keep = good & ok[:, None]
    return torch.where(keep[..., None], out, torch.nan).reshape(*new_times.shape, *out.shape[1:])
