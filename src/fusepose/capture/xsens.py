"""Xsens exports: MT Manager text files and Movella (Xsens) DOT CSVs, one file per sensor, and a
map from sensor ID to bone.

An MT Manager export ("Export to ASCII", one ``.txt`` per sensor) starts with ``//`` header lines,
then a column header and one row per sample, the cells separated by tabs (MT Manager's default),
commas or semicolons (the header's choice)::

    // Start Time: Unknown
    // Update Rate: 100.0Hz
    // Filter Profile: human (46.1)
    // Option Flags: AHS Disabled ICC Disabled
    // Firmware Version: 4.0.2
    PacketCounter<TAB>SampleTimeFine<TAB>Year<TAB>...<TAB>UTC_Valid<TAB>Acc_X<TAB>...<TAB>Mat[3][3]
    03583<TAB><TAB><TAB>...<TAB>3.030769<TAB>...

A DOT export (the Movella DOT app's CSV, one per sensor) has ``Key:,value`` lines instead, a
``sep=,`` first line, and rows that may end in an empty cell::

    sep=,
    DeviceTag:,DOT_Thigh_R
    FirmwareVersion:,2.0.0
    OutputRate:,60Hz
    FilterProfile:,General
    StartTime: ,2021-08-11_12:00:00_123 CEST
    (a copyright line, a blank line)
    PacketCounter,SampleTimeFine,Quat_W,Quat_X,Quat_Y,Quat_Z,FreeAcc_X,FreeAcc_Y,FreeAcc_Z,Status

- Orientation, the first of these present: ``Quat_q0..q3`` or ``Quat_W..Z`` (**scalar first**),
  ``Mat[i][j]`` (row ``i``, column ``j`` of ``R_GS``, sensor to local earth frame; the header
  lists them column by column), ``Roll Pitch Yaw`` or ``Euler_X..Z`` (degrees,
  ``R_GS = Rz(yaw) Ry(pitch) Rx(roll)``), all converted to fusepose's xyzw; an export with raw
  samples only goes through x-io's Fusion. ``Acc_*`` m/s^2, ``Gyr_*`` rad/s (MT Manager) or
  deg/s (DOT, converted to rad/s), ``Mag_*`` the normalised field (arbitrary units); an export
  with the orientation and velocity increments per sample (a DOT's ``dq_W..Z``/``dv[1..3]``,
  MT Manager's ``OriInc_q0..q3``/``VelInc_X..Z``, scalar first) and no ``Gyr``/``Acc`` has
  them turned into rates. Other columns (``Year``, ``UTC_*``, ``FreeAcc_*``,
  ``Status``...) are ignored. An empty cell is a gap (a missing packet's orientation is NaN);
  with tab or semicolon separators a decimal comma (``0,61``) is read as a point.
- Time: ``SampleTimeFine`` (wrapping at 2^32; ticks of 100 us on MT Manager's MTw/MTi, shared
  by the sensors of one Awinda master, of 1 us on a DOT; where the header states the rate the
  tick that fits it is taken) when every row has it, else ``PacketCounter`` (wrapping at 2^16,
  2^32 on a DOT; a jump is a run of missing packets) over the header's update rate, else the
  UTC time (``UTC_Year .. UTC_Second`` and ``UTC_Nano``, the nanoseconds of the second) when
  every row has it; a folder's times start at its earliest sample.
- The sensor ID: an MT Manager file is named by it, the last ``_``-separated part of its name
  (``MT_01200627-000_00B4212C.txt`` is sensor ``00B4212C``); a DOT export by its ``DeviceTag``.

Hand-written: no maintained Python package reads these exports (Xsens ships C++/C# SDKs for live
devices, not readers of the text files).

A folder of exports goes onto the bones through a map: :mod:`fusepose.capture.xsens_folder`.
Errors raise :class:`~fusepose.io.errors.FormatError` naming ``file:line:column``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from os import PathLike
from pathlib import Path

import roma
import torch

from fusepose.capture.imu_files import first_not_unit
from fusepose.io.errors import FormatError
from fusepose.io.text import without_cut_last_row

_QUAT = ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")
_QUAT_WXYZ = ("Quat_W", "Quat_X", "Quat_Y", "Quat_Z")  # DOT's names, scalar first too
_MAT = tuple(f"Mat[{i}][{j}]" for i in (1, 2, 3) for j in (1, 2, 3))  # row i, column j of R_GS
#: Column groups, the orientations in order of preference (the first one present is read).
_GROUPS = (
    ("quat", _QUAT),
    ("quat", _QUAT_WXYZ),
    ("mat", _MAT),
    ("rpy", ("Roll", "Pitch", "Yaw")),
    ("euler", ("Euler_X", "Euler_Y", "Euler_Z")),
    ("acc", ("Acc_X", "Acc_Y", "Acc_Z")),
    ("gyr", ("Gyr_X", "Gyr_Y", "Gyr_Z")),
    ("mag", ("Mag_X", "Mag_Y", "Mag_Z")),
    ("dq", ("dq_W", "dq_X", "dq_Y", "dq_Z")),
    ("dq", ("OriInc_q0", "OriInc_q1", "OriInc_q2", "OriInc_q3")),  # MT Manager's names
    ("dv", ("dv[1]", "dv[2]", "dv[3]")),
    ("dv", ("VelInc_X", "VelInc_Y", "VelInc_Z")),
)
#: Cells that make a line the column header (lower case).
_COLUMN_NAMES = {n.lower() for _, names in _GROUPS for n in names} | {
    "packetcounter",
    "sampletimefine",
}
#: Header keys only a DOT export writes (``DeviceTag:,...``), lower case without spaces.
_DOT_KEYS = {"devicetag", "outputrate", "appversion", "syncstatus", "measurementmode"}
#: MT Manager's UTC time columns, in the order they make a time (``UTC_Nano``: ns of the second).
_UTC = ("UTC_Year", "UTC_Month", "UTC_Day", "UTC_Hour", "UTC_Minute", "UTC_Second", "UTC_Nano")
_TICKS_S = (1e-4, 1e-6)  # SampleTimeFine: MTw/MTi (10 kHz), DOT (1 MHz)
_ORIENTATIONS = {"quat", "mat", "rpy", "euler"}


def _clock(path, head_line, header, col, body, rate) -> str:
    """``SampleTimeFine`` when every row has it, else ``PacketCounter`` (with the update rate),
    else the ``UTC_*`` time when every row has it."""
    fine, counter = col.get("sampletimefine"), col.get("packetcounter")
    if fine is not None and all(cells[fine].strip() for _, cells in body):
        return "SampleTimeFine"

    def full(i: int | None) -> bool:
        return i is not None and all(cells[i].strip() for _, cells in body)

    if full(counter) and rate is not None:
        return "PacketCounter"
    if all(full(col.get(c.lower())) for c in _UTC):
        return "UTC"
    if fine is None and counter is None:
        raise FormatError(
            f"{path}:{head_line}:1: no 'SampleTimeFine' or 'PacketCounter' column, and no "
            f"complete UTC time ({', '.join(_UTC)}) (got {header})"
        )
    if counter is None:
        k = next(k for k, cells in body if not cells[fine].strip())
        raise FormatError(f"{path}:{k}:{fine + 1}: empty SampleTimeFine and no PacketCounter")
    if rate is None:
        raise FormatError(
            f"{path}:{head_line}:1: without 'SampleTimeFine' values the times come from "
            "'PacketCounter' and the header's rate ('// Update Rate: ...Hz' or "
            "'OutputRate:,...Hz'), absent"
        )
    for k, cells in body:
        if not cells[counter].strip():
            raise FormatError(f"{path}:{k}:{counter + 1}: empty PacketCounter")
    return "PacketCounter"


def _orientation(path, out, groups, line_of, header) -> torch.Tensor | None:
    """``(N, 4)`` xyzw from whichever orientation group was read (NaN rows: gaps)."""
    if "quat" in out:
        q, first = out["quat"], groups["quat"][0]
        norm = torch.linalg.vector_norm(q, dim=-1)
        k = first_not_unit(norm)
        if k is not None:
            raise FormatError(
                f"{path}:{line_of[k]}:{first + 1}: {header[first]}.. has norm "
                f"{float(norm[k]):.3g}, not a unit quaternion"
            )
        return (q / norm[:, None])[:, [1, 2, 3, 0]]  # scalar first -> xyzw
    if "mat" in out:
        R = out["mat"].reshape(-1, 3, 3)
        ok = torch.isfinite(R).all((-1, -2))
        Rs = torch.where(ok[:, None, None], R, torch.eye(3, dtype=R.dtype))
        gap = (Rs.transpose(-1, -2) @ Rs - torch.eye(3, dtype=R.dtype)).abs().amax((-1, -2))
        bad = ((gap > 0.05) | (torch.linalg.det(Rs) < 0)).nonzero()
        if bad.numel():
            k = int(bad[0, 0])
            raise FormatError(
                f"{path}:{line_of[k]}:{groups['mat'][0] + 1}: Mat[1][1]..Mat[3][3] is not a "
                "rotation matrix"
            )
        q = roma.rotmat_to_unitquat(roma.special_procrustes(Rs))
        return torch.where(ok[:, None], q, torch.nan)
    key = "rpy" if "rpy" in out else "euler" if "euler" in out else None
    if key is None:
        return None
    # Xsens Euler angles (degrees): R_GS = Rz(yaw) Ry(pitch) Rx(roll), earth-fixed x, y, z.
    q = roma.euler_to_unitquat("xyz", out[key].nan_to_num(0.0), degrees=True)  # extrinsic
    return torch.where(torch.isfinite(out[key]).all(-1, keepdim=True), q, torch.nan)


@dataclass
class XsensExport:
    """One sensor's export: ``times (N,)`` s on the sensor clock, ``quaternions (N, 4)`` xyzw or
    None, ``acc``/``gyr``/``mag`` ``(N, 3)`` (m/s^2, rad/s, a.u.) or None (NaN: an empty cell),
    ``rate_hz`` (the header's) or None, ``device`` ``"mt"`` (MT Manager) or ``"dot"``,
    ``device_tag`` (a DOT's ``DeviceTag``) or None."""

    path: Path
    sensor_id: str
    times: torch.Tensor
    quaternions: torch.Tensor | None
    acc: torch.Tensor | None
    gyr: torch.Tensor | None
    mag: torch.Tensor | None
    rate_hz: float | None
    device: str = "mt"
    device_tag: str | None = None


def sensor_id_of(path: str | PathLike[str]) -> str:
    """The sensor ID an MT Manager export is named by (the last ``_``-separated part)."""
    return Path(path).stem.split("_")[-1]


def _delimiter(header: str) -> str:
    for d in ("\t", ",", ";"):
        if d in header:
            return d
    return ","


@dataclass
class ExportHeader:
    """What precedes the column header: ``meta`` (lower-case keys without spaces, e.g.
    ``updaterate``, ``devicetag``), the ``sep=`` delimiter, the header's 0-based line index
    (``len(lines)`` when there is none)."""

    meta: dict[str, str]
    sep: str | None
    header_at: int

    @property
    def device(self) -> str:
        return "dot" if _DOT_KEYS & set(self.meta) else "mt"

    @property
    def rate(self) -> float | None:
        for key in ("updaterate", "outputrate"):
            m = re.search(r"([0-9]+(?:[.,][0-9]*)?)\s*Hz", self.meta.get(key, ""))
            if m:
                return float(m.group(1).replace(",", "."))
        return None


def _is_header(line: str, sep: str | None) -> bool:
    cells = line.split(sep or _delimiter(line))
    return any(c.strip().lower() in _COLUMN_NAMES for c in cells)


def export_header(lines: list[str]) -> ExportHeader:
    """The header lines (``// Key: value``, ``Key:,value``, ``sep=,``, others skipped) up to the
    first line naming a known column; without one, the first line that is no ``//``, blank or
    ``sep=`` line is taken as the header (its errors then say what it lacks)."""
    meta: dict[str, str] = {}
    sep = None
    fallback = None
    for n, line in enumerate(lines):
        text = line.strip()
        if text.startswith("//"):
            text = text[2:].strip()
        elif text.lower().startswith("sep=") and len(text) == 5:
            sep = text[4]
            continue
        elif text and _is_header(line, sep):
            return ExportHeader(meta, sep, n)
        elif text and fallback is None:
            fallback = n
        m = re.match(r"([A-Za-z][A-Za-z _]*?)\s*:\s*[,;\t]?\s*(.*)$", text)
        if m:
            meta[m.group(1).replace(" ", "").lower()] = m.group(2).strip().strip(",;\t").strip()
    return ExportHeader(meta, sep, len(lines) if fallback is None else fallback)


def export_lines(path: Path) -> list[str]:
    """The lines of an export: UTF-8 (a byte-order mark dropped; a byte of another encoding, as
    in a ``(c)`` line, replaced: the header's keys and the numbers are ASCII)."""
    try:
        return path.read_bytes().decode("utf-8-sig", errors="replace").splitlines()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except OSError as e:
        raise FormatError(f"{path}: cannot read: {e.strerror or e}") from None


def _tick_s(steps: torch.Tensor, rate: float | None, device: str) -> float:
    """Seconds per ``SampleTimeFine`` tick: the one that fits the header's rate, else the
    device's (100 us MT, 1 us DOT)."""
    if rate is None or not steps.numel():
        return 1e-6 if device == "dot" else 1e-4
    step = float(steps.median())
    return min(_TICKS_S, key=lambda t: abs(math.log(step * t * rate)))


def read_xsens_export(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> XsensExport:
    """Read one MT Manager text export or DOT CSV (module docstring)."""
    path = Path(path)
    lines = export_lines(path)
    pre = export_header(lines)
    n, rate, device = pre.header_at, pre.rate, pre.device
    if n == len(lines):
        raise FormatError(f"{path}:{n + 1}:1: no column header after the '//' lines")
    head_line = n + 1
    delim = pre.sep or _delimiter(lines[n])
    header = [h.strip() for h in lines[n].split(delim)]
    while len(header) > 1 and not header[-1]:  # a trailing separator
        header.pop()
    col = {h.lower(): i for i, h in enumerate(header)}
    body = [
        (k, line.split(delim))
        for k, line in enumerate(lines[n + 1 :], start=head_line + 1)
        if line.strip() and not line.lstrip().startswith("//")
    ]
    for _, cells in body:
        while len(cells) > len(header) and not cells[-1].strip():  # DOT rows end in ','
            cells.pop()
    body = without_cut_last_row(body, len(header), path)
    for k, cells in body:
        if len(cells) != len(header):
            raise FormatError(
                f"{path}:{k}:{min(len(cells), len(header)) + 1}: expected "
                f"{len(header)} columns, got {len(cells)}"
            )
    clock = _clock(path, head_line, header, col, body, rate)
    groups: dict[str, list[int]] = {}
    for key, names in _GROUPS:
        present = [c.lower() in col for c in names]
        if any(present) and not all(present):
            missing = names[present.index(False)]
            raise FormatError(f"{path}:{head_line}:1: column {missing!r} is missing ({names})")
        if (
            all(present)
            and key not in groups
            and not (key in _ORIENTATIONS and _ORIENTATIONS & set(groups))
        ):
            groups[key] = [col[c.lower()] for c in names]
    if not groups:
        raise FormatError(
            f"{path}:{head_line}:1: no orientation (Quat_q0..q3 or Quat_W..Z, "
            "Mat[1][1]..Mat[3][3], Roll/Pitch/Yaw, Euler_X..Z) and no Acc, Gyr, Mag or "
            "increment (OriInc_q0..q3, VelInc_X..Z, dq_W..Z, dv[1..3]) columns"
        )
    clock_col = col["utc_second" if clock == "UTC" else clock.lower()]
    used = [clock_col] + [i for idx in groups.values() for i in idx]
    comma_decimal = delim != ","
    rows, line_of = [], []
    for k, cells in body:
        row = []
        for i in used:
            cell = cells[i].strip()
            if not cell:  # a gap (the clock column is checked by _clock)
                row.append(math.nan)
                continue
            try:
                row.append(float(cell.replace(",", ".") if comma_decimal else cell))
            except ValueError:
                raise FormatError(
                    f"{path}:{k}:{i + 1}: not a number in {header[i]!r}: {cell!r}"
                ) from None
        rows.append(row)
        line_of.append(k)
    if len(rows) < 2:
        raise FormatError(f"{path}:{head_line}:1: fewer than 2 samples")
    data = torch.tensor(rows, dtype=torch.float64)
    ticks = _utc_seconds(path, body, col) if clock == "UTC" else data[:, 0]
    wrap = 2.0**32 if clock == "SampleTimeFine" or device == "dot" else 2.0**16
    step = ticks.diff()
    if clock != "UTC":
        step = torch.where(step < -wrap / 2, step + wrap, step)  # a counter wrapped around
    bad = (step <= 0).nonzero()
    if bad.numel():
        k = int(bad[0, 0]) + 1
        raise FormatError(
            f"{path}:{line_of[k]}:{clock_col + 1}: {clock} does not increase "
            f"({ticks[k - 1].item():.10g} then {ticks[k].item():.10g})"
        )
    ticks = ticks[0] + torch.cat([ticks.new_zeros(1), torch.cumsum(step, 0)])
    if clock == "UTC":
        times = ticks
    elif clock == "SampleTimeFine":
        times = ticks * _tick_s(step, rate, device)
    else:
        times = ticks / rate
    out, c = {}, 1
    for key, idx in groups.items():
        out[key] = data[:, c : c + len(idx)]
        c += len(idx)
    if device == "dot" and "gyr" in out:
        out["gyr"] = torch.deg2rad(out["gyr"])  # DOT: deg/s
    _rates_from_increments(out, times)
    q = _orientation(path, out, groups, line_of, header)
    q = None if q is None else q.to(dtype)
    out = {k: v.to(dtype) for k, v in out.items()}
    return XsensExport(
        path,
        pre.meta.get("devicetag") or sensor_id_of(path),
        times.to(dtype),
        q,
        out.get("acc"),
        out.get("gyr"),
        out.get("mag"),
        rate,
        device,
        pre.meta.get("devicetag") or None,
    )


def _utc_seconds(path: Path, body, col: dict[str, int]) -> torch.Tensor:
    """``(N,)`` seconds since 1970 of the rows' ``UTC_*`` cells (float64: to 0.24 us)."""
    epoch = datetime(1970, 1, 1, tzinfo=timezone.utc)
    out = []
    for k, cells in body:
        parts = []
        for c in _UTC:
            cell = cells[col[c.lower()]].strip()
            try:
                parts.append(int(cell))
            except ValueError:
                raise FormatError(
                    f"{path}:{k}:{col[c.lower()] + 1}: not a whole number in {c!r}: {cell!r}"
                ) from None
        try:
            t = datetime(*parts[:6], tzinfo=timezone.utc)
        except (ValueError, OverflowError) as e:
            raise FormatError(f"{path}:{k}:{col['utc_year'] + 1}: not a UTC time: {e}") from None
        out.append((t - epoch).total_seconds() + parts[6] * 1e-9)
    return torch.tensor(out, dtype=torch.float64)


def _rates_from_increments(out: dict[str, torch.Tensor], times: torch.Tensor) -> None:
    """Without ``Gyr``/``Acc``, the DOT's per-sample increments as rates: ``dq`` (scalar first,
    sensor frame, the rotation since the previous sample) as rad/s, ``dv`` (m/s) as m/s^2."""
    dt = torch.cat([times[1:2] - times[:1], times.diff()]).clamp_min(1e-9)[:, None]
    if "dq" in out and "gyr" not in out:
        dq = out.pop("dq")[:, [1, 2, 3, 0]]
        ok = torch.isfinite(dq).all(-1, keepdim=True)
        dq = torch.where(ok, dq, torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=dq.dtype))
        rotvec = roma.unitquat_to_rotvec(dq / torch.linalg.vector_norm(dq, dim=-1, keepdim=True))
        out["gyr"] = torch.where(ok, rotvec / dt, torch.nan)
    if "dv" in out and "acc" not in out:
        out["acc"] = out.pop("dv") / dt
    out.pop("dq", None)
    out.pop("dv", None)
