"""BIDS motion recordings (the Brain Imaging Data Structure's motion modality): the IMUs of one
tracking system as a shared dataset holds them, read as orientations per bone.

A recording is files of one name stem in a ``motion/`` folder
(``sub-01_task-walk_tracksys-imu_motion.tsv``):

- ``<stem>_motion.tsv``: the samples, one row each, one tab-separated column per channel, no
  header row (one naming the channels is skipped); ``n/a`` (or the ``MissingValues`` of the
  JSON) where a value is missing;
- ``<stem>_channels.tsv``: one row per column of the samples, in their order, under a header with
  at least ``name``, ``component``, ``type``, ``tracked_point`` and ``units``;
- ``<stem>_motion.json``: ``SamplingFrequency`` (Hz).

Read, per ``tracked_point`` (a sensor):

- its orientation: ``ORNT`` channels with the components ``quat_x``, ``quat_y``, ``quat_z``,
  ``quat_w`` (normalised; a reading more than 10 % off unit norm is an error), taken as the
  sensor's orientation in the tracking system's frame, as IMU software writes it (the standard
  does not say which way round; the calibration's ``q_ref`` absorbs the frame). ``ORNT``
  channels of Euler angles (components ``x``, ``y``, ``z``) are not read (their rotation order
  is described in a ``*_channels.json`` this reader does not interpret): the raw samples are,
  where the sensor has them, else it is an error naming the channel.
- or, without ``ORNT`` (and always with ``ahrs=True``), its raw samples through x-io's Fusion
  (:func:`~fusepose.capture.ahrs.fusion_ahrs`): ``GYRO`` ``x y z`` in ``rad/s`` or ``deg/s``,
  ``ACCEL`` ``x y z`` (any unit: Fusion scales it to g), ``MAGN`` ``x y z`` if there.
- times: a ``LATENCY`` channel (``s`` or ``ms`` from the recording's onset) where the recording
  has one, else the row number over ``SamplingFrequency`` (0 at the first row).
- its bone: the ``tracked_point`` label through
  :func:`~fusepose.capture.sensor_labels.bone_of_label` (``LeftThigh``, ``left_shank``,
  ``pelvis``); with a sensor map (``--imu-map``, ``sensor_id,bone`` rows) the map's tracked
  points instead, onto its bones.

Other channel types (``POS``, ``VEL``, ``ACCEL`` of an optical system...) are ignored. The layout
is the motion specification's (BIDS 1.9, BEP029); no dataset was read here. Hand-written: the
files are plain TSV and JSON, and no kept package turns them into orientations per bone. Errors
raise :class:`~fusepose.io.errors.FormatError` naming the file, line and column.
"""

from __future__ import annotations

import json
import math
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.capture.ahrs import fusion_on_complete_rows
from fusepose.capture.imu_files import ImuStream, first_not_unit
from fusepose.capture.sensor_labels import LabelsNameNoBones, bones_of_labels
from fusepose.capture.xsens_folder import mapped_sensors
from fusepose.io.errors import FormatError
from fusepose.io.text import read_text

__all__ = ["MOTION_SUFFIX", "is_bids_motion", "read_bids_motion"]

#: The name ending of a recording's samples file.
MOTION_SUFFIX = "_motion.tsv"
_QUAT = ("quat_x", "quat_y", "quat_z", "quat_w")
_XYZ = ("x", "y", "z")
_REQUIRED = ("name", "component", "type", "tracked_point", "units")
_GYRO_UNITS = {"rad/s": 1.0, "rads": 1.0, "deg/s": math.pi / 180, "degs": math.pi / 180}
_LATENCY_UNITS = {"s": 1.0, "ms": 1e-3}


def is_bids_motion(path: str | PathLike[str]) -> bool:
    """Whether ``path`` names a BIDS motion samples file (``..._motion.tsv``)."""
    return Path(path).name.lower().endswith(MOTION_SUFFIX)


def _sibling(path: Path, suffix: str) -> Path:
    return path.with_name(path.name[: -len(MOTION_SUFFIX)] + suffix)


def _channels(path: Path) -> list[dict[str, str]]:
    rows = [line.split("\t") for line in read_text(path, "BIDS channels file").splitlines()]
    rows = [[c.strip() for c in r] for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise FormatError(f"{path}:1: empty: a channels file has a header and a row per channel")
    head = [c.lower() for c in rows[0]]
    missing = [k for k in _REQUIRED if k not in head]
    if missing:
        raise FormatError(f"{path}:1: no column {missing} (the header has {rows[0]})")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(head):
            raise FormatError(f"{path}:{n}: {len(row)} cells, the header has {len(head)}")
        out.append({k: v for k, v in zip(head, row, strict=True)} | {"line": str(n)})
    if not out:
        raise FormatError(f"{path}:2: no channel rows")
    return out


def _sampling(path: Path) -> tuple[float, set[str]]:
    """``SamplingFrequency`` and the missing-value spellings of the ``_motion.json``."""
    try:
        meta = json.loads(read_text(path, "BIDS motion sidecar"))
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None
    rate = meta.get("SamplingFrequency") if isinstance(meta, dict) else None
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
        raise FormatError(f"{path}: SamplingFrequency must be a positive number, got {rate!r}")
    missing = {"n/a", "nan", ""}
    given = meta.get("MissingValues")
    if isinstance(given, str | int | float) and not isinstance(given, bool):
        missing.add(str(given).strip().lower())
    return float(rate), missing


def _samples(path: Path, names: list[str], missing: set[str]) -> np.ndarray:
    """``(N, C)`` float64 of the samples file (NaN where missing)."""
    lines = read_text(path, "BIDS motion samples").splitlines()
    out = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split("\t")]
        if not out and [c.lower() for c in cells] == [c.lower() for c in names]:
            continue  # a header row naming the channels
        if len(cells) != len(names):
            raise FormatError(
                f"{path}:{n}: {len(cells)} columns, the channels file has {len(names)}"
            )
        row = []
        for k, cell in enumerate(cells):
            if cell.lower() in missing:
                row.append(math.nan)
                continue
            try:
                row.append(float(cell))
            except ValueError:
                raise FormatError(
                    f"{path}:{n}:{k + 1}: channel {names[k]!r}: not a number: {cell!r}"
                ) from None
        out.append(row)
    if not out:
        raise FormatError(f"{path}:1: no samples")
    return np.asarray(out, dtype=np.float64)


def _columns(
    channels: list[dict[str, str]], where: Path, kind: str, components: tuple[str, ...]
) -> dict[str, list[int]]:
    """``{tracked point: column of each component}`` of the channels of ``type == kind``."""
    found: dict[str, dict[str, int]] = {}
    for k, ch in enumerate(channels):
        if ch["type"].upper() != kind:
            continue
        component = ch["component"].lower()
        if component not in components:
            continue
        point = found.setdefault(ch["tracked_point"], {})
        if component in point:
            raise FormatError(
                f"{where}:{ch['line']}: tracked point {ch['tracked_point']!r} has a second "
                f"{kind} {component}"
            )
        point[component] = k
    out = {}
    for point, have in found.items():
        lack = [c for c in components if c not in have]
        if lack:
            raise FormatError(
                f"{where}: tracked point {point!r}: {kind} channels lack the components {lack}"
            )
        out[point] = [have[c] for c in components]
    return out


def _quaternions(data: np.ndarray, cols: list[int], where: str) -> torch.Tensor:
    q = data[:, cols]
    q = np.where(np.isfinite(q).all(-1, keepdims=True), q, np.nan)
    with np.errstate(over="ignore"):  # a value of 1e308: an infinite norm, off unit norm
        norm = np.linalg.norm(q, axis=-1)
    k = first_not_unit(torch.from_numpy(norm))
    if k is not None:
        raise FormatError(f"{where}: sample {k + 1} has norm {norm[k]:.3g}, not a unit quaternion")
    return torch.from_numpy(q / norm[:, None])


def _gyro_scale(channels: list[dict[str, str]], cols: list[int], where: Path) -> float:
    units = {channels[k]["units"].lower().replace(" ", "") for k in cols}
    if len(units) != 1 or next(iter(units)) not in _GYRO_UNITS:
        raise FormatError(
            f"{where}:{channels[cols[0]]['line']}: GYRO units {sorted(units)}: expected rad/s or "
            "deg/s"
        )
    return _GYRO_UNITS[next(iter(units))]


def _times(
    channels: list[dict[str, str]], data: np.ndarray, rate: float, where: Path
) -> torch.Tensor:
    latency = [k for k, ch in enumerate(channels) if ch["type"].upper() == "LATENCY"]
    if not latency:
        return torch.arange(len(data), dtype=torch.float64) / rate
    ch = channels[latency[0]]
    unit = _LATENCY_UNITS.get(ch["units"].lower())
    if unit is None:
        raise FormatError(f"{where}:{ch['line']}: LATENCY units {ch['units']!r}: expected s or ms")
    t = torch.from_numpy(data[:, latency[0]] * unit)
    if not bool(torch.isfinite(t).all()) or not bool((t.diff() > 0).all()):
        raise FormatError(f"{where}:{ch['line']}: LATENCY {ch['name']!r} must increase, finite")
    return t


def read_bids_motion(
    path: str | PathLike[str],
    sensor_map: str | PathLike[str] | None = None,
    ahrs: bool = False,
    dtype: torch.dtype = torch.float64,
) -> ImuStream:
    """A BIDS motion recording (module docstring) as orientations per bone.

    Args:
        path: the ``..._motion.tsv`` file (its ``_channels.tsv`` and ``_motion.json`` beside it).
        sensor_map: optional ``sensor_id,bone`` rows keyed by tracked point (``--imu-map``).
        ahrs: orientations from the raw samples even where ``ORNT`` channels are there.

    Raises:
        FormatError: naming the file, line and column at fault.
    """
    path = Path(path)
    if not is_bids_motion(path):
        raise FormatError(f"{path}: a BIDS motion recording is named <stem>{MOTION_SUFFIX}")
    channels_path = _sibling(path, "_channels.tsv")
    channels = _channels(channels_path)
    rate, missing = _sampling(_sibling(path, "_motion.json"))
    data = _samples(path, [ch["name"] for ch in channels], missing)
    times = _times(channels, data, rate, channels_path)
    ornt = {} if ahrs else _columns(channels, channels_path, "ORNT", _QUAT)
    raw = {
        kind: _columns(channels, channels_path, kind, _XYZ) for kind in ("GYRO", "ACCEL", "MAGN")
    }
    points = list(dict.fromkeys([*ornt, *raw["GYRO"]]))
    for ch in channels:  # orientations as Euler angles only: their rotation order is elsewhere
        euler = ch["type"].upper() == "ORNT" and ch["component"].lower() in _XYZ
        if euler and ch["tracked_point"] not in points:
            raise FormatError(
                f"{channels_path}:{ch['line']}: channel {ch['name']!r}: orientations as Euler "
                "angles (component x, y, z) are not read (their rotation order is not in this "
                "file), and the tracked point has no GYRO and ACCEL channels: export the "
                "orientations as quaternions (quat_x..quat_w) or the raw samples"
            )
    if not points:
        raise FormatError(
            f"{channels_path}: no tracked point has ORNT quaternion channels or GYRO and ACCEL "
            "channels"
        )
    names = _bones(points, sensor_map, channels_path)
    quats = []
    for point in names:
        if point in ornt:
            quats.append(_quaternions(data, ornt[point], f"{path}: {point!r}"))
            continue
        quats.append(_from_raw(point, data, raw, channels, channels_path, times, path))
    return ImuStream(times.to(dtype), tuple(names.values()), torch.stack(quats, 1).to(dtype))


def _from_raw(
    point: str,
    data: np.ndarray,
    raw: dict[str, dict[str, list[int]]],
    channels: list[dict[str, str]],
    channels_path: Path,
    times: torch.Tensor,
    path: Path,
) -> torch.Tensor:
    """``(N, 4)`` xyzw of ``point`` from its GYRO/ACCEL(/MAGN) columns through Fusion; rows with
    a missing value stay NaN."""
    if point not in raw["ACCEL"]:
        raise FormatError(f"{channels_path}: tracked point {point!r}: GYRO without ACCEL")
    cols = raw["GYRO"][point]
    gyro = data[:, cols] * _gyro_scale(channels, cols, channels_path)
    acc = data[:, raw["ACCEL"][point]]
    mag = data[:, raw["MAGN"][point]] if point in raw["MAGN"] else None
    return fusion_on_complete_rows(gyro, acc, times, mag, f"{path}: {point!r}")


def _bones(points: list[str], sensor_map, where: Path) -> dict[str, str]:
    """``{tracked point: bone}``: the map's, else the labels' (module docstring)."""
    if sensor_map is not None:
        return mapped_sensors(sensor_map, points, where, "tracked point")
    try:
        return bones_of_labels({p: p for p in points})
    except LabelsNameNoBones as e:
        if e.both is None:
            raise FormatError(
                f"{where}: no tracked point names a bone ({points}): give a sensor map "
                "(--imu-map map.csv: 'tracked_point,bone' rows)"
            ) from None
        a, b, bone = e.both
        raise FormatError(
            f"{where}: tracked points {a!r} and {b!r} are both {bone!r}: give a sensor map "
            "(--imu-map)"
        ) from None
