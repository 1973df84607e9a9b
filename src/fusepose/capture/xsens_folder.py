"""A folder of Xsens exports (MT Manager or DOT, :mod:`fusepose.capture.xsens`) onto the bones
through a map from sensor ID to bone.

The map (:func:`read_sensor_map`) is a CSV of ``sensor_id,bone`` rows (``#`` comments, an optional
``sensor,bone`` header; ``;`` or a tab separate as well, as a spreadsheet may save it)::

    00B4212C,left_thigh
    00B4212D,left_calf

A map row names an export by the file name's last ``_`` part (MT Manager), the header's
``DeviceTag`` (DOT) or ``DeviceId`` (MT Manager 2022), the name's first part or its stem.
Errors raise :class:`~fusepose.io.errors.FormatError` naming ``file:line:column``; a file whose
ID the map lacks names the map.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.capture.ahrs import RawImu, fusion_ahrs
from fusepose.capture.imu_files import ImuStream, stream_of_sensors
from fusepose.capture.xsens import (
    export_header,
    export_lines,
    read_xsens_export,
    sensor_id_of,
)
from fusepose.io.errors import FormatError
from fusepose.io.text import read_text


def read_sensor_map(path: str | PathLike[str]) -> dict[str, str]:
    """``{sensor_id: bone}`` from a ``sensor_id,bone`` CSV (module docstring); IDs are
    upper-cased."""
    path = Path(path)
    out: dict[str, str] = {}
    bones: dict[str, int] = {}
    first = True
    for n, line in enumerate(read_text(path, "sensor map").splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        cells = [c.strip() for c in re.split(r"[,;\t]", s)]
        if first and cells[0].lower() in ("sensor", "sensor_id", "id", "tracked_point"):
            first = False
            continue
        first = False
        if len(cells) != 2 or not all(cells):
            field = 3 if len(cells) > 2 else (cells + [""]).index("") + 1  # the one wrong
            raise FormatError(f"{path}:{n}:{field}: expected 'sensor_id,bone', got {s!r}")
        sid, bone = cells[0].upper(), cells[1]
        if sid in out:
            raise FormatError(f"{path}:{n}:1: sensor {sid} is mapped twice")
        if bone in bones:
            raise FormatError(
                f"{path}:{n}:{len(cells[0]) + 2}: bone {bone!r} already has sensor "
                f"(line {bones[bone]})"
            )
        out[sid], bones[bone] = bone, n
    if not out:
        raise FormatError(f"{path}:1:1: no 'sensor_id,bone' rows")
    return out


def mapped_sensors(
    sensor_map: str | PathLike[str], ids: Sequence[str], where: str | PathLike[str], what: str
) -> dict[str, str]:
    """``{sensor id as the file has it: bone}`` of the map's sensors, for a file that holds every
    sensor (an APDM recording, a BIDS motion recording): IDs compared upper-cased; the file's
    sensors the map leaves out are named in a warning and not read.

    Args:
        ids: the file's sensor IDs; ``where``: the file; ``what``: what it calls a sensor.

    Raises:
        FormatError: naming the map, for a sensor of the map the file does not have.
    """
    mapping = read_sensor_map(sensor_map)
    by_upper = {s.upper(): s for s in ids}
    absent = [s for s in mapping if s not in by_upper]
    if absent:
        raise FormatError(f"{sensor_map}: {what}s {absent} are not in {where} (it has {list(ids)})")
    unmapped = [s for s in ids if s.upper() not in mapping]
    if unmapped:
        warnings.warn(
            f"{where}: {what}s {unmapped} are not in the map {sensor_map} and are not read",
            stacklevel=3,
        )
    return {by_upper[s]: bone for s, bone in mapping.items()}


@dataclass
class XsensRecording:
    """A folder of exports read through a map: the orientation stream (on the union of the
    sensors' sample times, each sensor slerped onto it within its own gaps), the raw samples
    per bone (``RawImu`` on each sensor's own times; None where the export has no Acc/Gyr), and
    the bones whose export had raw samples only, their orientations computed by
    :func:`~fusepose.capture.ahrs.fusion_ahrs`."""

    stream: ImuStream
    raw: dict[str, RawImu | None]
    ahrs_bones: tuple[str, ...] = ()


def map_id_of(
    where: Path, ids: list[str | None], mapping: dict[str, str], sensor_map: Path
) -> str | None:
    """The one of a sensor's names ``ids`` (in order of preference; None skipped) that the map
    has, compared upper-cased as :func:`read_sensor_map` stores them; None if it has none.
    ValueError naming ``where`` if the map has more than one of them. Shared by the folder
    readers of Xsens and x-io recordings."""
    hits = list(dict.fromkeys(i.upper() for i in ids if i and i.upper() in mapping))
    if len(hits) > 1:
        raise ValueError(f"{where}: the map {sensor_map} has more than one of its names {hits}")
    return hits[0] if hits else None


def _map_id(path: Path, mapping: dict[str, str], sensor_map: Path) -> str:
    """The map's ID for an export: the file name's last ``_`` part (MT Manager), the header's
    ``DeviceTag`` (DOT) or ``DeviceId`` (MT Manager 2022's ``//  DeviceId: 00B4D6D1``), the
    name's first part or its stem, whichever the map has."""
    meta = export_header(export_lines(path)[:64]).meta
    tag = meta.get("devicetag")
    stem = path.stem
    ids = [sensor_id_of(path), tag, meta.get("deviceid"), stem.split("_")[0], stem]
    hit = map_id_of(path, ids, mapping, sensor_map)
    if hit is None:
        said = f"sensor ID {ids[0].upper()}" + (f" (DeviceTag {tag!r})" if tag else "")
        raise ValueError(
            f"{path}: {said} is not in the map {sensor_map} (it maps {sorted(mapping)}); "
            f"add a '{(tag or ids[0]).upper()},<bone>' row"
        )
    return hit


def read_xsens_folder(
    folder: str | PathLike[str],
    sensor_map: str | PathLike[str],
    dtype: torch.dtype = torch.float64,
    ahrs: bool = False,
) -> XsensRecording:
    """Every export in ``folder`` (``*.txt``, ``*.csv``), named by sensor ID (or a DOT's
    ``DeviceTag``), through the map.

    An export without ``Quat_q0..q3`` but with ``Acc_*`` and ``Gyr_*`` (and optionally ``Mag_*``)
    columns gets its orientations from x-io's Fusion (:func:`~fusepose.capture.ahrs.fusion_ahrs`,
    in its own north-west-up reference: the calibration's ``q_ref`` absorbs that); with ``ahrs``
    (``--imu-ahrs``) every export does, its own orientation columns unread (an export without
    ``Acc``/``Gyr`` is then an error).
    """
    folder, sensor_map = Path(folder), Path(sensor_map)
    mapping = read_sensor_map(sensor_map)
    files = sorted(
        p
        for p in folder.iterdir()
        if p.suffix.lower() in (".txt", ".csv")
        and p.is_file()
        and p.resolve() != sensor_map.resolve()
    )
    if not files:
        seen = sorted(p.name for p in folder.iterdir())
        raise ValueError(
            f"{folder}: no IMU recording in the folder (found "
            f"{seen[:10] if seen else 'nothing'}{' ...' if len(seen) > 10 else ''}): expected one "
            "Xsens export per sensor (.txt/.csv) or x-io recordings (one sub-folder per device "
            "with sensors.csv or quaternion.csv, or one sensor_data.csv per sensor)"
        )
    found: dict[str, Path] = {}
    for p in files:
        sid = _map_id(p, mapping, sensor_map)
        if sid in found:
            raise ValueError(f"{p}: a second export of sensor {sid} (the first: {found[sid]})")
        found[sid] = p
    absent = [s for s in mapping if s not in found]
    if absent:
        raise ValueError(f"{sensor_map}: no export in {folder} for sensors {absent}")
    exports = {mapping[s]: read_xsens_export(found[s], dtype) for s in mapping}
    computed: list[str] = []
    for bone, e in exports.items():
        if e.quaternions is None or ahrs:
            if e.gyr is None or e.acc is None:
                raise ValueError(
                    f"{e.path}: no Acc and Gyr (or OriInc and VelInc) columns to compute "
                    "orientations from (imu_ahrs, --imu-ahrs)"
                    if ahrs
                    else f"{e.path}: neither an orientation (Quat_q0..q3, Mat, Roll/Pitch/Yaw) "
                    "nor Acc and Gyr (or OriInc and VelInc) columns: no orientation to read or "
                    "to compute"
                )
            # raw samples only: orientations through x-io's Fusion (heading from Mag if present)
            mag = None if e.mag is None else e.mag[:, None]
            e.quaternions = fusion_ahrs(e.gyr[:, None], e.acc[:, None], e.times, mag)[:, 0]
            computed.append(bone)
    start = min(float(e.times[0]) for e in exports.values())
    stream = stream_of_sensors(
        tuple(exports),
        [e.times.to(torch.float64) - start for e in exports.values()],
        [e.quaternions for e in exports.values()],
        dtype,
    )
    raw = {
        b: (
            RawImu(e.times - start, e.gyr, e.acc, e.mag)
            if e.gyr is not None and e.acc is not None
            else None
        )
        for b, e in exports.items()
    }
    return XsensRecording(stream, raw, tuple(computed))
