"""IMU orientation files of a user's capture, their calibration offsets, and resampling.

Orientation CSV (:func:`read_imu_csv`, :func:`write_imu_csv`)::

    # optional comment lines start with '#'
    time,left_forearm_qx,left_forearm_qy,left_forearm_qz,left_forearm_qw,right_thigh_qx,...
    0.000,0.01,0.70,0.02,0.71,...
    0.010,,,,,...                  <- four empty (or NaN) cells: that sensor's reading is missing

- ``time`` in seconds, strictly increasing; then four columns per sensor, named
  ``<bone>_qx, <bone>_qy, <bone>_qz, <bone>_qw`` (or ``<bone>_x .. _w``) in that order
  (scalar-last, as everywhere in fusepose): raw sensor orientations in the sensor's reference
  frame (Eq. 5's ``q_sensor``).
- ``<bone>`` is an anatomical bone name (``left_forearm``, see :data:`fusepose.imu.IMU_SETS`) or the
  name of the joint owning the bone (``lwri``), as :func:`fusepose.imu.resolve_imu_joints` accepts.
- The separator is the header's: ``,``, ``;`` or a tab (a spreadsheet's ``sep=;`` first line
  names it); with ``;`` or a tab a decimal comma (``0,71``, as a European locale saves it) is
  read as a point. A row of units under the header (``s;;;;`` or ``[ms],[-],...``: no cell a
  number) is skipped; a time unit it names must be the one the file is read with. Lines may end
  in a separator.

Calibration file (:func:`read_imu_calibration`, :func:`write_imu_calibration`), TOML or JSON (by
suffix), one table per sensor, the offsets of :func:`fusepose.imu.calibrate`::

    [left_forearm]
    q_ref = [0.0, 0.0, 0.0, 1.0]    # sensor-reference-to-world
    q_bone = [0.1, 0.0, 0.0, 0.995] # sensor-to-bone
    q_rest = [...]                  # optional: the bone frame's world orientation at rest

Without ``q_rest`` the bone frame is fusepose's convention (:func:`default_rest_frames`: the frame
whose x axis is the rest bone), the one :func:`fusepose.imu.sensor_to_bone_offsets` estimates
``q_bone`` for when given those frames. Errors raise :class:`~fusepose.io.errors.FormatError`
naming ``file:line:column``.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose._checks import check_last_dims
from fusepose.imu.calibration import ImuCalibration, default_rest_frames
from fusepose.imu.resample import resample_orientations
from fusepose.io.atomic import atomic_write_text
from fusepose.io.errors import FormatError
from fusepose.io.text import float_table, read_text, without_cut_last_row

__all__ = [
    "QUAT_ORDERS",
    "ImuCalibration",
    "ImuStream",
    "default_rest_frames",
    "read_imu_calibration",
    "read_imu_csv",
    "resample_orientations",
    "stream_of_sensors",
    "write_imu_calibration",
    "write_imu_csv",
]

_AXES = ("qx", "qy", "qz", "qw")


@dataclass
class ImuStream:
    """Orientation readings: ``times (N,)`` s, ``quaternions (N, K, 4)`` xyzw (NaN: missing)."""

    times: torch.Tensor
    bones: tuple[str, ...]
    quaternions: torch.Tensor


def stream_of_sensors(
    bones: Sequence[str],
    times: Sequence[torch.Tensor],
    quaternions: Sequence[torch.Tensor],
    dtype: torch.dtype = torch.float64,
) -> ImuStream:
    """Sensors sampled on their own clocks (one file each, or one file of unsynchronised
    sensors) as one :class:`ImuStream` on the union of their sample times, each sensor slerped
    onto it within its own gaps (:func:`resample_orientations`: NaN outside its span, across
    its gaps and where its reading is missing).

    Args:
        bones: the ``K`` sensors' names.
        times: ``K`` tensors ``(N_k,)`` of increasing seconds, one clock for all.
        quaternions: ``K`` tensors ``(N_k, 4)`` xyzw (NaN: a missing reading).
    """
    t = torch.unique(torch.cat([x.to(torch.float64) for x in times]))
    q = [
        resample_orientations(x.to(torch.float64), y.to(torch.float64)[:, None], t)[:, 0]
        for x, y in zip(times, quaternions, strict=True)
    ]
    return ImuStream(t.to(dtype), tuple(bones), torch.stack(q, 1).to(dtype))


#: Quaternion orders of the plain CSV (``read_imu_csv(quat_order=...)``, ``--quat-order``).
QUAT_ORDERS = ("xyzw", "wxyz")
#: How far from 1 a reading's norm may be before it is no quaternion (files round their values).
UNIT_NORM_TOLERANCE = 0.1


def first_not_unit(norm: torch.Tensor) -> int | None:
    """The index of the first of the readings' norms ``(N,)`` more than
    :data:`UNIT_NORM_TOLERANCE` off 1 (NaN is a missing reading, not an error; an infinite norm,
    of values that overflow when squared, is off), or None."""
    bad = ((norm - 1).abs() > UNIT_NORM_TOLERANCE) & ~torch.isnan(norm)
    return int(bad.nonzero()[0, 0]) if bool(bad.any()) else None


def _bones_from_header(header: list[str], path: Path, order: str = "xyzw") -> tuple[str, ...]:
    if not header or header[0].strip().lower() != "time":
        got = header[0].strip() if header else ""
        raise FormatError(f"{path}:{{line}}:1: the first column must be 'time', got {got!r}")
    cols = [h.strip() for h in header[1:]]
    if len(cols) % 4:
        raise FormatError(
            f"{path}:{{line}}:{len(header)}: after 'time' come 4 columns per sensor, "
            f"got {len(cols)}"
        )
    bones = []
    for k in range(len(cols) // 4):
        group = cols[4 * k : 4 * k + 4]
        generic = group[0].endswith("_q0")
        q = "" if re.search(r"[^_]_[xyzw]$", group[0]) else "q"  # <bone>_x as well as _qx
        suffixes = ("q0", "q1", "q2", "q3") if generic else tuple(q + a for a in order)
        bone = re.sub(r"_q[xyzw0-3]$" if q else r"_[xyzw]$", "", group[0])
        for a, (name, axis) in enumerate(zip(group, suffixes, strict=True)):
            if name != f"{bone}_{axis}":
                other = [o for o in QUAT_ORDERS if o != order][0]
                hint = (
                    f" (a {other} file? quat_order={other!r}, --quat-order {other})"
                    if not generic and group[0] == f"{bone}_{q}{other[0]}"
                    else ""
                )
                raise FormatError(
                    f"{path}:{{line}}:{2 + 4 * k + a}: expected column "
                    f"'{bone}_{axis}', got {name!r}{hint}"
                )
        bones.append(bone)
    if len(set(bones)) != len(bones):
        raise FormatError(f"{path}:{{line}}:2: sensors repeat in the header: {bones}")
    return tuple(bones)


#: Seconds per unit of the ``time`` column (``time_unit`` of :func:`read_imu_csv`).
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: How a units row may write them (lower case, brackets stripped).
_UNIT_SPELLINGS = {"s": "s", "sec": "s", "ms": "ms", "us": "us", "\u00b5s": "us", "ns": "ns"}
_SEPARATORS = (",", ";", "\t")


def _table(text: str, path: Path) -> tuple[list[tuple[int, list[str]]], str]:
    """The rows ``(line, cells)`` of a CSV's text (comments, blank rows and a ``sep=`` line left
    out) and its separator: the ``sep=`` line's, else whichever splits the header most."""
    lines = text.splitlines()
    sep = None
    for n, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if s.lower().startswith("sep=") and len(s) == 5:
            sep, lines[n] = s[4], ""
        else:
            sep = sep or max(_SEPARATORS, key=lambda d: len(line.split(d)))
        break
    sep = sep or ","
    if '"' in text:  # quoted cells: the csv module's reading
        reader = csv.reader(io.StringIO("\n".join(lines)), delimiter=sep)
        try:
            cells = list(reader)
        except csv.Error as e:
            raise FormatError(f"{path}:{reader.line_num}:1: not a CSV row: {e}") from None
    else:  # the same cells, split in a tenth of the time (a long recording)
        cells = [line.split(sep) for line in lines]
    rows = [
        (n, r)
        for n, r in enumerate(cells, start=1)
        if r and not r[0].lstrip().startswith("#") and "".join(r).strip()
    ]
    return rows, sep


def _other_format(header: list[str]) -> str:
    """What a header that is no orientation CSV's looks like, and where that file goes."""
    names = {c.strip().lower() for c in header}
    first = header[0].strip().lower() if header else ""
    if first.startswith("//") or names & {"packetcounter", "sampletimefine", "devicetag:"}:
        return (
            ": this looks like an Xsens MT Manager or DOT export; give the folder of exports "
            "with a sensor map (--imu folder/ --imu-map map.csv)"
        )
    if first == "time (s)" and [c.strip().lower() for c in header[1:]] == ["w", "x", "y", "z"]:
        return (
            ": this looks like an x-io NGIMU quaternion.csv (one sensor, scalar first); give "
            "the NGIMU session folder with a sensor map (--imu session/ --imu-map map.csv), or "
            "name its columns time,<bone>_qw,<bone>_qx,<bone>_qy,<bone>_qz and read it with "
            "--quat-order wxyz"
        )
    if first == "time (s)" and any(n.startswith("gyroscope") for n in names):
        return (
            ": this looks like an x-io raw sensor file (gyroscope, accelerometer, no "
            "orientation); give the folder of such files, one per sensor (or the NGIMU "
            "session folder), with a sensor map (--imu folder/ --imu-map map.csv): their "
            "orientations are computed through x-io's Fusion"
        )
    return ""


def _number(cell: str, comma: bool) -> float:
    return float(cell.replace(",", ".") if comma else cell)


def _units_row(row: list[str], comma: bool) -> bool:
    """Whether a row is a row of units: no cell a number."""
    for cell in row:
        try:
            _number(cell.strip(), comma)
        except ValueError:
            continue
        return False
    return True


def _check_time_unit(cell: str, time_unit: str, where: str) -> None:
    """A units row's time cell (``s``, ``[ms]``, ``(us)``...) against the unit read with."""
    unit = _UNIT_SPELLINGS.get(cell.strip().strip("[]()").strip().lower())
    if unit is not None and unit != time_unit:
        raise FormatError(
            f"{where}: the units row gives the time in {unit!r}, the file is read with "
            f"time_unit={time_unit!r}: give --imu-time-unit {unit} (time_unit={unit!r})"
        )


def read_imu_csv(
    path: str | PathLike[str],
    dtype: torch.dtype = torch.float64,
    quat_order: str = "xyzw",
    time_unit: str = "s",
) -> ImuStream:
    """Read an orientation CSV (module docstring) -> :class:`ImuStream` (xyzw).

    ``quat_order`` is the order of each sensor's four columns: ``"xyzw"`` (columns ``<bone>_qx,
    _qy, _qz, _qw``) or ``"wxyz"`` (``<bone>_qw, _qx, _qy, _qz``, scalar first); columns named
    ``<bone>_q0 .. _q3`` are read in that order too.

    Readings are unit-normalised; a reading whose norm is off by more than 10 % is an error (not
    a quaternion), as are a zero quaternion, a partly empty (or NaN) group (four empty or NaN
    cells are a missing reading), non-numbers, times that do not increase and a file without
    readings; a last line cut short (fewer columns: the recording stopped while writing it) is
    left out with a warning. ``time_unit`` (``"s"``,
    ``"ms"``, ``"us"``, ``"ns"``) is the unit of the ``time`` column; the stream's times are in
    seconds. A UTF-8 byte-order mark is ignored; separators, decimal commas and a units row as
    in the module docstring.
    """
    if time_unit not in TIME_UNITS:
        raise ValueError(f"time_unit must be one of {sorted(TIME_UNITS)}, got {time_unit!r}")
    path = Path(path)
    rows, sep = _table(read_text(path, "IMU orientation CSV"), path)
    comma = sep != ","  # a decimal comma is possible
    if not rows:
        raise FormatError(f"{path}:1:1: empty file, expected a 'time,...' header")
    if quat_order not in QUAT_ORDERS:
        raise ValueError(f"quat_order must be one of {QUAT_ORDERS}, got {quat_order!r}")
    head_line, header = rows[0]
    while len(header) > 1 and not header[-1].strip():  # every line ends in a separator
        header = header[:-1]
    try:
        bones = _bones_from_header(header, path, quat_order)
    except FormatError as e:
        raise FormatError(
            str(e).replace("{line}", str(head_line)) + _other_format(header)
        ) from None
    width = 1 + 4 * len(bones)
    if len(rows) > 1 and _units_row(rows[1][1], comma):
        _check_time_unit(rows[1][1][0], time_unit, f"{path}:{rows[1][0]}:1")
        rows = rows[:1] + rows[2:]
    for _, row in rows[1:]:
        while len(row) > width and not row[-1].strip():
            row.pop()
    rows = rows[:1] + without_cut_last_row(rows[1:], width, path)
    if len(rows) < 2:
        raise FormatError(f"{path}:{head_line + 1}:1: no readings after the header")
    table = None if comma else _plain_readings(rows[1:], width)
    if table is None:  # cell by cell: the errors name the cell
        table = _cell_readings(rows[1:], width, bones, path, comma)
    t = (torch.from_numpy(table[:, 0]) * TIME_UNITS[time_unit]).to(dtype)
    q = torch.from_numpy(table[:, 1:]).reshape(len(table), len(bones), 4)
    if quat_order == "wxyz":
        q = q[..., [1, 2, 3, 0]]
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    return ImuStream(t, bones, q.to(dtype))


def _plain_readings(rows: list[tuple[int, list[str]]], width: int) -> np.ndarray | None:
    """``(N, width)`` the readings of ``rows`` converted at once
    (:func:`~fusepose.io.text.float_table`: empty cells NaN), or None where any row needs
    :func:`_cell_readings` (a cell that is no number, a time that is not finite or does not
    increase, a partly missing or non-unit quaternion): its errors name the cell."""
    table = float_table([r for _, r in rows], width)
    if table is None:
        return None
    t, q = table[:, 0], table[:, 1:].reshape(len(table), -1, 4)
    missing = np.isnan(q)
    if not (np.isfinite(t).all() and (np.diff(t) > 0).all() and not np.isinf(q).any()):
        return None
    if (missing.any(-1) != missing.all(-1)).any():
        return None
    norms = np.linalg.norm(q[~missing.any(-1)], axis=-1)
    return table if bool((np.abs(norms - 1.0) <= UNIT_NORM_TOLERANCE).all()) else None


def _cell_readings(
    rows: list[tuple[int, list[str]]], width: int, bones: Sequence[str], path: Path, comma: bool
) -> np.ndarray:
    """``(N, width)`` the readings of ``rows`` read cell by cell, each checked (module
    docstring of :func:`read_imu_csv`); FormatError naming ``file:line:column``."""
    times, quats = [], []
    for n, row in rows:
        if len(row) != width:
            raise FormatError(
                f"{path}:{n}:{min(len(row), width) + 1}: expected {width} columns, got {len(row)}"
            )
        values, nan_at = [], set()
        for c, cell in enumerate(row, start=1):
            cell = cell.strip()
            if not cell and c > 1:
                values.append(math.nan)
                continue
            try:
                values.append(_number(cell, comma))
            except ValueError:
                raise FormatError(f"{path}:{n}:{c}: not a number: {cell!r}") from None
            if math.isnan(values[-1]) and c > 1:
                nan_at.add(c)  # as numpy or MATLAB write a missing reading
            elif not math.isfinite(values[-1]):
                raise FormatError(f"{path}:{n}:{c}: not finite: {cell!r} (leave the cell empty)")
        if times and values[0] <= times[-1][0]:
            raise FormatError(
                f"{path}:{n}:1: time {values[0]} does not increase "
                f"(previous {times[-1][0]} on line {times[-1][1]})"
            )
        times.append((values[0], n))
        q = values[1:]
        for k in range(len(bones)):
            group = q[4 * k : 4 * k + 4]
            empty = [math.isnan(x) for x in group]
            col = 2 + 4 * k
            if any(empty) and not all(empty):
                nan = sorted(nan_at & set(range(col, col + 4)))
                if nan:
                    raise FormatError(
                        f"{path}:{n}:{nan[0]}: not finite: {row[nan[0] - 1].strip()!r} "
                        f"(sensor {bones[k]!r}: a missing reading is four empty or NaN cells)"
                    )
                raise FormatError(
                    f"{path}:{n}:{col + empty.index(True)}: sensor {bones[k]!r} "
                    "has some empty cells: leave all four empty for a missing reading"
                )
            if not any(empty):
                norm = math.sqrt(sum(x * x for x in group))
                if abs(norm - 1.0) > UNIT_NORM_TOLERANCE:
                    raise FormatError(
                        f"{path}:{n}:{col}: sensor {bones[k]!r} quaternion has norm "
                        f"{norm:.3g}, not a unit quaternion"
                    )
        quats.append(q)
    return np.array([[x] + q for (x, _), q in zip(times, quats, strict=True)], dtype=np.float64)


def _cell(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def write_imu_csv(
    path: str | PathLike[str], times: torch.Tensor, bones: Sequence[str], quaternions: torch.Tensor
) -> Path:
    """Write ``times (N,)`` s and ``quaternions (N, K, 4)`` (xyzw; NaN rows: missing) atomically."""
    check_last_dims(quaternions, "quaternions", (len(bones), 4))
    if quaternions.ndim != 3 or times.shape != quaternions.shape[:1]:
        raise ValueError(
            f"times must have shape (N,) and quaternions (N, K, 4), got "
            f"{tuple(times.shape)} and {tuple(quaternions.shape)}"
        )
    header = ["time"] + [f"{b}_{a}" for b in bones for a in _AXES]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    q = quaternions.detach().to(torch.float64).cpu()
    missing = ~torch.isfinite(q).all(-1)
    q = torch.where(missing[..., None], torch.nan, q)
    for t, row in zip(
        times.detach().to(torch.float64).cpu().tolist(), q.reshape(len(q), -1).tolist(), strict=True
    ):
        w.writerow([repr(float(t))] + [_cell(x) for x in row])
    return atomic_write_text(path, buf.getvalue())


# ------------------------------------------------------------------ calibration offsets
def read_imu_calibration(
    path: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> ImuCalibration:
    """Read a TOML or JSON calibration file (:mod:`fusepose.imu.calibration`)."""
    return ImuCalibration.read(path, dtype)


def write_imu_calibration(path: str | PathLike[str], calibration: ImuCalibration) -> Path:
    """Write ``calibration`` as TOML (or JSON when ``path`` ends in ``.json``), atomically."""
    return calibration.write(path)


# ------------------------------------------------------------------ clocks
#: Plausible IMU reading rates, Hz: outside, the ``time`` column is in another unit.
IMU_RATE_RANGE = (1.0, 20000.0)


def _unit_guess(rate: float) -> str:
    """The unit of a time column read as seconds at ``rate`` Hz (too slow for an IMU) that
    makes it the likeliest IMU rate: in :data:`IMU_RATE_RANGE`, nearest 100 Hz."""
    lo, hi = IMU_RATE_RANGE
    fits = [u for u in ("ms", "us", "ns") if lo <= rate / TIME_UNITS[u] <= hi]
    return min(fits or ["ms"], key=lambda u: abs(math.log(rate / TIME_UNITS[u] / 100.0)))


def check_imu_timing(
    path: str | PathLike[str], times: torch.Tensor, frame_times: torch.Tensor
) -> None:
    """Refuse IMU readings whose clock cannot be the camera's (``time`` in ms, us or ns read as
    s).

    Checks: the readings' own rate (the median interval) lies in :data:`IMU_RATE_RANGE`, and,
    where the readings overlap the camera frames' time span ``frame_times (T,)`` s (with the
    clock offset applied) and it has more than two frames, at least two readings fall inside it:
    otherwise every frame would be an interpolation between the same two readings. Readings that
    miss the frames altogether are not an error here: the pipeline warns of the time overlap
    (:func:`fusepose.capture.checks.imu_warnings`).

    Raises:
        ValueError: naming the file, both rates and the ``--imu-time-unit`` option.
    """
    t = times.to(torch.float64)
    f = frame_times.to(torch.float64).reshape(-1)
    if t.numel() > 1:
        dt = float(t.diff().median())
        rate = 1.0 / dt
        lo, hi = IMU_RATE_RANGE
        if not lo <= rate <= hi:
            guess = _unit_guess(rate) if rate < lo else "s"
            raise ValueError(
                f"{path}: IMU readings at {rate:.3g} Hz (median interval {dt:.3g} s) is not an "
                f"IMU rate ({lo:g} to {hi:g} Hz): is the time column in another unit? Try "
                f"--imu-time-unit {guess} (time_unit={guess!r})"
            )
    if f.numel() > 2 and t.numel() and t.min() <= f.max() and t.max() >= f.min():
        inside = int(((t >= f.min()) & (t <= f.max())).sum())
        if inside < 2:
            fps = (f.numel() - 1) / max(float(f.max() - f.min()), 1e-300)
            raise ValueError(
                f"{path}: only {inside} IMU reading(s) at {float(t[0]):.6g}-{float(t[-1]):.6g} s "
                f"fall inside the camera's {float(f.min()):.6g}-{float(f.max()):.6g} s "
                f"({f.numel()} frames at {fps:.3g} fps): check --fps, --imu-time-offset and "
                "--imu-time-unit"
            )
