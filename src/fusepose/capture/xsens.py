"""Xsens MT Manager text exports: one file per sensor, and a map from sensor ID to bone.

An export (MT Manager "Export to ASCII", one ``.txt`` per sensor) starts with ``//`` header lines
(``// Update Rate: 100.0Hz`` among them), then a column header and one row per sample, the
cells separated by tabs, commas or semicolons (the header's choice)::

    // General information:
    // Update Rate: 100.0Hz
    PacketCounter,SampleTimeFine,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z,Mag_X,Mag_Y,Mag_Z,Quat_q0,Quat_q1,Quat_q2,Quat_q3
    1,100000,0.1,0.2,9.8,...

- ``Quat_q0..q3`` is the sensor's orientation in its local earth frame, **scalar first** (converted
  to fusepose's xyzw; an export with raw samples only goes through x-io's Fusion); ``Acc_*``
  m/s^2, ``Gyr_*`` rad/s, ``Mag_*`` the normalised field (arbitrary units) -- MT Manager's default
  units; other columns are ignored and an empty cell is a missing value.
- Time: ``SampleTimeFine`` (ticks of 100 us, wrapping at 2^32, shared by the sensors of one Awinda
  master) or else ``PacketCounter`` (wrapping at 2^16) over the header's update rate; a folder's
  times start at its earliest sample.
- The file is named by the sensor's ID, the last ``_``-separated part of its name
  (``MT_01200627-000_00B4212C.txt`` is sensor ``00B4212C``).

The map (:func:`read_sensor_map`) is a CSV of ``sensor_id,bone`` rows (``#`` comments, an optional
``sensor,bone`` header)::

    00B4212C,left_thigh
    00B4212D,left_calf

Errors raise :class:`~fusepose.io.errors.FormatError` naming ``file:line:column``; a file whose ID
the map lacks names the map.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.capture.ahrs import RawImu, fusion_ahrs
from fusepose.capture.imu_files import ImuStream
from fusepose.imu.resample import resample_orientations
from fusepose.io.errors import FormatError

_QUAT = ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")
_TRIPLES = {"acc": "Acc", "gyr": "Gyr", "mag": "Mag"}


@dataclass
class XsensExport:
    """One sensor's export: ``times (N,)`` s on the sensor clock, ``quaternions (N, 4)`` xyzw or
    None, ``acc``/``gyr``/``mag`` ``(N, 3)`` or None (NaN: an empty cell), ``rate_hz`` or None."""

    path: Path
    sensor_id: str
    times: torch.Tensor
    quaternions: torch.Tensor | None
    acc: torch.Tensor | None
    gyr: torch.Tensor | None
    mag: torch.Tensor | None
    rate_hz: float | None


def sensor_id_of(path: str | PathLike[str]) -> str:
    """The sensor ID an MT Manager export is named by (the last ``_``-separated part)."""
    return Path(path).stem.split("_")[-1]


def _delimiter(header: str) -> str:
    for d in ("\t", ",", ";"):
        if d in header:
            return d
    return ","


def read_xsens_export(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> XsensExport:
    """Read one MT Manager text export (module docstring)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    rate = None
    n = 0
    while n < len(lines) and (lines[n].lstrip().startswith("//") or not lines[n].strip()):
        m = re.search(r"Update Rate:\s*([0-9.]+)\s*Hz", lines[n])
        if m:
            rate = float(m.group(1))
        n += 1
    if n == len(lines):
        raise FormatError(f"{path}:{n + 1}:1: no column header after the '//' lines")
    head_line = n + 1
    delim = _delimiter(lines[n])
    header = [h.strip() for h in lines[n].split(delim)]
    col = {h: i for i, h in enumerate(header)}
    if "SampleTimeFine" not in col and "PacketCounter" not in col:
        raise FormatError(
            f"{path}:{head_line}:1: no 'SampleTimeFine' or 'PacketCounter' column (got {header})"
        )
    if "SampleTimeFine" not in col and rate is None:
        raise FormatError(
            f"{path}:{head_line}:1: without 'SampleTimeFine' the times come from "
            "'PacketCounter' and the '// Update Rate: ...Hz' header line, absent"
        )
    groups = {}
    for key, names in [("quat", _QUAT)] + [
        (k, tuple(f"{p}_{a}" for a in "XYZ")) for k, p in _TRIPLES.items()
    ]:
        present = [c in col for c in names]
        if any(present) and not all(present):
            missing = names[present.index(False)]
            raise FormatError(f"{path}:{head_line}:1: column {missing!r} is missing ({names})")
        if all(present):
            groups[key] = [col[c] for c in names]
    if not groups:
        raise FormatError(f"{path}:{head_line}:1: no Quat_q0..q3, Acc, Gyr or Mag columns")
    clock = "SampleTimeFine" if "SampleTimeFine" in col else "PacketCounter"
    used = [col[clock]] + [i for idx in groups.values() for i in idx]
    rows, line_of = [], []
    for k, line in enumerate(lines[n + 1 :], start=head_line + 1):
        if not line.strip() or line.lstrip().startswith("//"):
            continue
        cells = line.split(delim)
        if len(cells) != len(header):
            raise FormatError(
                f"{path}:{k}:{min(len(cells), len(header)) + 1}: expected "
                f"{len(header)} columns, got {len(cells)}"
            )
        row = []
        for i in used:
            cell = cells[i].strip()
            if not cell:
                if i == col[clock]:
                    raise FormatError(f"{path}:{k}:{i + 1}: empty {clock}")
                row.append(math.nan)
                continue
            try:
                row.append(float(cell))
            except ValueError:
                raise FormatError(
                    f"{path}:{k}:{i + 1}: not a number in {header[i]!r}: {cell!r}"
                ) from None
        rows.append(row)
        line_of.append(k)
    if len(rows) < 2:
        raise FormatError(f"{path}:{head_line}:1: fewer than 2 samples")
    data = torch.tensor(rows, dtype=torch.float64)
    ticks = data[:, 0]
    wrap = 2.0**32 if clock == "SampleTimeFine" else 2.0**16
    step = ticks.diff()
    step = torch.where(step < -wrap / 2, step + wrap, step)  # a counter wrapped around
    bad = (step <= 0).nonzero()
    if bad.numel():
        k = int(bad[0, 0]) + 1
        raise FormatError(
            f"{path}:{line_of[k]}:{col[clock] + 1}: {clock} does not increase "
            f"({int(ticks[k - 1])} then {int(ticks[k])})"
        )
    ticks = ticks[0] + torch.cat([ticks.new_zeros(1), torch.cumsum(step, 0)])
    times = ticks * 1e-4 if clock == "SampleTimeFine" else ticks / rate
    out, c = {}, 1
    for key in ("quat", "acc", "gyr", "mag"):
        if key in groups:
            out[key] = data[:, c : c + (4 if key == "quat" else 3)].to(dtype)
            c += 4 if key == "quat" else 3
    q = out.get("quat")
    if q is not None:
        norm = torch.linalg.vector_norm(q, dim=-1)
        off = ((norm - 1).abs() > 0.1) & torch.isfinite(norm)
        if bool(off.any()):
            k = int(off.nonzero()[0, 0])
            raise FormatError(
                f"{path}:{line_of[k]}:{groups['quat'][0] + 1}: Quat_q0..q3 has norm "
                f"{float(norm[k]):.3g}, not a unit quaternion"
            )
        q = (q / norm[:, None])[:, [1, 2, 3, 0]]  # scalar first -> xyzw
    return XsensExport(
        path,
        sensor_id_of(path),
        times.to(dtype),
        q,
        out.get("acc"),
        out.get("gyr"),
        out.get("mag"),
        rate,
    )


def read_sensor_map(path: str | PathLike[str]) -> dict[str, str]:
    """``{sensor_id: bone}`` from a ``sensor_id,bone`` CSV (module docstring); IDs are
    upper-cased."""
    path = Path(path)
    out: dict[str, str] = {}
    bones: dict[str, int] = {}
    first = True
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        cells = [c.strip() for c in s.split(",")]
        if first and cells[0].lower() in ("sensor", "sensor_id", "id"):
            first = False
            continue
        first = False
        if len(cells) != 2 or not all(cells):
            raise FormatError(
                f"{path}:{n}:{min(len(cells), 2) + (0 if len(cells) > 2 else 1)}: "
                f"expected 'sensor_id,bone', got {s!r}"
            )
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


def read_xsens_folder(
    folder: str | PathLike[str], sensor_map: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> XsensRecording:
    """Every export in ``folder`` (``*.txt``, ``*.csv``), named by sensor ID, through the map.

    An export without ``Quat_q0..q3`` but with ``Acc_*`` and ``Gyr_*`` (and optionally ``Mag_*``)
    columns gets its orientations from x-io's Fusion (:func:`~fusepose.capture.ahrs.fusion_ahrs`,
    in its own north-west-up reference: the calibration's ``q_ref`` absorbs that).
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
    found: dict[str, Path] = {}
    for p in files:
        sid = sensor_id_of(p).upper()
        if sid not in mapping:
            raise ValueError(
                f"{p}: sensor ID {sid} is not in the map {sensor_map} (it maps "
                f"{sorted(mapping)}); add a '{sid},<bone>' row"
            )
        found[sid] = p
    absent = [s for s in mapping if s not in found]
    if absent:
        raise ValueError(f"{sensor_map}: no export in {folder} for sensors {absent}")
    exports = {mapping[s]: read_xsens_export(found[s], dtype) for s in mapping}
    computed: list[str] = []
    for bone, e in exports.items():
        if e.quaternions is None:
            if e.gyr is None or e.acc is None:
                raise ValueError(
                    f"{e.path}: neither Quat_q0..q3 nor Acc and Gyr columns: no "
                    "orientation to read or to compute"
                )
            # raw samples only: orientations through x-io's Fusion (heading from Mag if present)
            mag = None if e.mag is None else e.mag[:, None]
            e.quaternions = fusion_ahrs(e.gyr[:, None], e.acc[:, None], e.times, mag)[:, 0]
            computed.append(bone)
    start = min(float(e.times[0]) for e in exports.values())
    times = torch.unique(torch.cat([e.times.to(torch.float64) - start for e in exports.values()]))
    quats = [
        resample_orientations(
            e.times.to(torch.float64) - start, e.quaternions.to(torch.float64)[:, None], times
        )[:, 0]
        for e in exports.values()
    ]
    stream = ImuStream(times.to(dtype), tuple(exports), torch.stack(quats, 1).to(dtype))
    raw = {
        b: (
            RawImu(e.times - start, e.gyr, e.acc, e.mag)
            if e.gyr is not None and e.acc is not None
            else None
        )
        for b, e in exports.items()
    }
    return XsensRecording(stream, raw, tuple(computed))
