"""MT Manager exports as other versions and editors leave them: a byte-order mark, CRLF line
ends, ';' with a decimal comma, a StatusWord column, the SDI increments (``OriInc_q0..q3``,
``VelInc_X..Z``) instead of rates, a map saved by a spreadsheet; and a folder of such exports
through ``fusepose fuse``, fused as the same readings from the plain CSV."""

from __future__ import annotations

import math
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
import torch
import typer
from synthetic_capture import capture_root, fuse_args
from typer.testing import CliRunner

from fusepose.capture.cli import fuse
from fusepose.capture.imu_files import read_imu_csv
from fusepose.capture.xsens import read_xsens_export
from fusepose.capture.xsens_folder import read_sensor_map, read_xsens_folder
from fusepose.io.errors import FormatError
from helpers import quat_equal_up_to_sign, random_quats

HEAD = [
    "// Start Time: Unknown",
    "// Update Rate: 100.0Hz",
    "// Filter Profile: human (46.1)",
    "// Option Flags: AHS Disabled ICC Disabled ",
    "// Firmware Version: 4.0.2",
]
QUAT = ["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3", "StatusWord"]
UTC = ["UTC_Nano", "UTC_Year", "UTC_Month", "UTC_Day", "UTC_Hour", "UTC_Minute", "UTC_Second"]
#: A UTC start 0.03 s before a new year: the UTC clock crosses a day, a month and a year.
NEW_YEAR = datetime(2021, 12, 31, 23, 59, 59, 970000, tzinfo=timezone.utc)


def mt_export(
    path: Path,
    q_xyzw: torch.Tensor,
    sep: str = "\t",
    decimal: str = ".",
    newline: str = "\n",
    bom: bool = False,
    head: list[str] = HEAD,
    utc: datetime | None = None,
) -> Path:
    """``q_xyzw (N, 4)`` as an MT Manager export with a StatusWord column of 32 binary digits,
    timed by PacketCounter (zero-padded) and the header's update rate, or with ``utc`` (the
    first sample's) by the UTC columns alone, 100 Hz."""
    lines = [*head, sep.join((UTC + ["UTC_Valid"] if utc else ["PacketCounter"]) + QUAT)]
    for i, q in enumerate(q_xyzw.tolist()):
        if utc is None:
            clock = [f"{i:05d}"]
        else:
            t = utc + timedelta(milliseconds=10 * i)
            ymd = [t.year, t.month, t.day, t.hour, t.minute, t.second, 7]
            clock = [str(t.microsecond * 1000), *map(str, ymd)]
        cells = [*clock, *(repr(x).replace(".", decimal) for x in (q[3], q[0], q[1], q[2]))]
        lines.append(sep.join([*cells, "00000000000000000000000000000011"]))
    data = (newline.join(lines) + newline).encode("utf-8")
    path.write_bytes(b"\xef\xbb\xbf" + data if bom else data)
    return path


@pytest.mark.parametrize(
    "kw",
    [
        dict(bom=True),  # on the first '//' line
        dict(bom=True, head=["// Update Rate: 100.0Hz"]),  # the BOM on the rate line itself
        dict(newline="\r\n"),
        dict(sep=";", decimal=",", newline="\r\n", bom=True),
    ],
    ids=["bom", "bom_on_rate_line", "crlf", "semicolon_decimal_comma"],
)
def test_export_variants_read_the_readings_written(tmp_path: Path, kw) -> None:
    q = random_quats((6,), 21)
    e = read_xsens_export(mt_export(tmp_path / "MT_012005D6_031-000_00B421AF.txt", q, **kw))
    assert e.sensor_id == "00B421AF" and e.rate_hz == 100.0
    assert torch.allclose(e.times, torch.arange(6, dtype=torch.float64) * 0.01)
    assert float(quat_equal_up_to_sign(e.quaternions, q).max()) < 1e-15


def test_a_bom_before_the_column_header_keeps_the_first_column(tmp_path: Path) -> None:
    """Without '//' lines (an export re-saved by an editor) the BOM stood before
    'PacketCounter', which was then no known column."""
    p = tmp_path / "MT_X_00B421AF.txt"
    mt_export(p, random_quats((3,), 22), bom=True, head=[])
    with pytest.raises(FormatError, match="header's rate") as err:  # found, but no rate
        read_xsens_export(p)
    assert str(err.value).startswith(f"{p}:1:1:"), str(err.value)


def test_increments_only_become_rates_for_the_ahrs(tmp_path: Path) -> None:
    """MT Manager's SDI output: OriInc (scalar first, the rotation over one sample) and VelInc
    (m/s over one sample) without Acc/Gyr or an orientation."""
    step = [math.cos(math.radians(0.45)), math.sin(math.radians(0.45)), 0.0, 0.0]  # 0.9 deg/x
    cols = ["PacketCounter", "SampleTimeFine"]
    cols += ["VelInc_X", "VelInc_Y", "VelInc_Z", "OriInc_q0", "OriInc_q1", "OriInc_q2", "OriInc_q3"]
    lines = ["// Update Rate: 100.0Hz", "\t".join(cols)]
    for i in range(300):
        cells = [f"{i:05d}", str(1000 + 100 * i), "0.0", "0.0", "0.0981", *map(repr, step)]
        lines.append("\t".join(cells))
    (tmp_path / "MT_X_00B4212C.txt").write_text("\n".join(lines) + "\n")
    e = read_xsens_export(tmp_path / "MT_X_00B4212C.txt")
    assert e.quaternions is None and e.gyr is not None and e.acc is not None
    assert torch.allclose(e.gyr[:, 0], torch.tensor(math.radians(90.0)).double(), atol=1e-9)
    assert torch.allclose(e.acc[:, 2], torch.tensor(9.81).double(), atol=1e-9)
    m = tmp_path / "map.csv"
    m.write_text("00B4212C,left_thigh\n")
    rec = read_xsens_folder(tmp_path, m)
    assert rec.ahrs_bones == ("left_thigh",)
    assert bool(torch.isfinite(rec.stream.quaternions).all())


def test_a_map_saved_by_a_spreadsheet(tmp_path: Path) -> None:
    m = tmp_path / "map.csv"
    m.write_bytes("\ufeffsensor;bone\r\n00b4212c;left_thigh\r\n00B4212D\tleft_calf\r\n".encode())
    assert read_sensor_map(m) == {"00B4212C": "left_thigh", "00B4212D": "left_calf"}
    m.write_text("00B4212C;left_thigh;x\n")
    with pytest.raises(FormatError, match="expected 'sensor_id,bone'") as err:
        read_sensor_map(m)
    assert str(err.value).startswith(f"{m}:1:3:"), str(err.value)


@pytest.mark.parametrize("clock", ["counter", "utc"])
def test_a_folder_of_european_exports_fuses_as_the_plain_csv(tmp_path: Path, clock: str) -> None:
    root = capture_root(tmp_path)
    s = read_imu_csv(root / "imu.csv")  # 100 Hz from -0.2 s
    folder = tmp_path / "mt"
    folder.mkdir()
    rows = []
    for k, bone in enumerate(s.bones):
        sid = f"00B421{k:02X}"
        kw = dict(sep=";", decimal=",", newline="\r\n", bom=True)
        kw["utc"] = NEW_YEAR if clock == "utc" else None
        mt_export(folder / f"MT_012005D6_031-000_{sid}.txt", s.quaternions[:, k], **kw)
        rows.append(f"{sid};{bone}")
    (tmp_path / "map.csv").write_text("\n".join(rows) + "\n")
    app = typer.Typer()
    app.command()(fuse)
    cal = str(root / "imu_calibration.toml")
    out = {}
    for name, more in (
        ("plain", ["--imu", str(root / "imu.csv")]),
        # the folder's clock starts at its first sample, 0.2 s after the CSV's zero
        ("mt", ["--imu", str(folder), "--imu-map", str(tmp_path / "map.csv")]),
    ):
        offset = ["--imu-time-offset", "0.2"] if name == "mt" else []
        args = fuse_args(root, tmp_path / f"out_{name}", *more, *offset, "--imu-calibration", cal)
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 0, res.output
        fused = (tmp_path / f"out_{name}" / "capture_fused.csv").read_text().splitlines()
        out[name] = [[float(x) for x in line.split(",")[2:]] for line in fused[2:]]
    assert len(out["mt"]) == len(out["plain"]) > 0
    diff = torch.tensor(out["mt"]) - torch.tensor(out["plain"])
    assert float(diff.abs().max()) < 1e-3  # mm, as written (the CSV's rounding)


def test_the_utc_columns_alone_give_the_times(tmp_path: Path) -> None:
    """An export of UTC time only (no PacketCounter, no SampleTimeFine): a folder's sensors
    share that clock, so one started 50 ms later is 50 ms later on the stream."""
    qa, qb = random_quats((8,), 23), random_quats((8,), 24)
    a = mt_export(tmp_path / "MT_X_00B4212C.txt", qa, utc=NEW_YEAR, head=[])  # no rate either
    mt_export(tmp_path / "MT_X_00B4212D.txt", qb, utc=NEW_YEAR + timedelta(milliseconds=50))
    e = read_xsens_export(a)
    assert float(e.times[0]) == NEW_YEAR.timestamp()  # seconds since 1970, to 0.24 us
    step = torch.arange(8, dtype=torch.float64) * 0.01
    assert float((e.times - e.times[0] - step).abs().max()) < 1e-6  # across the new year
    m = tmp_path / "map.csv"
    m.write_text("00B4212C,left_thigh\n00B4212D,left_calf\n")
    rec = read_xsens_folder(tmp_path, m)
    t = rec.stream.times
    assert len(t) == 13 and float((t[:8] - step).abs().max()) < 1e-6  # 8 + 5 new
    assert float((t[-1] - 0.12).abs()) < 1e-6  # the second sensor's last sample
    at_b = (t - 0.05).abs() < 1e-6
    assert float(quat_equal_up_to_sign(rec.stream.quaternions[at_b, 1], qb[0]).max()) < 1e-12


@pytest.mark.parametrize(
    "edit, where, what",
    [
        (lambda c: c[:2] + ["13"] + c[3:], ":3:2:", "not a UTC time: month must be in 1..12"),
        (lambda c: c[:2] + ["9" * 30] + c[3:], ":3:2:", "not a UTC time"),  # overflows C long
        (lambda c: c[:2] + ["1.5"] + c[3:], ":3:3:", "not a whole number in 'UTC_Month'"),
        (lambda c: c[:6] + ["x"] + c[7:], ":3:7:", "not a number in 'UTC_Second'"),
        (lambda c: ["0"] + c[1:6] + ["58"] + c[7:], ":3:7:", "UTC does not increase"),
    ],
)
def test_malformed_utc_names_file_line_and_column(tmp_path: Path, edit, where, what) -> None:
    p = mt_export(tmp_path / "MT_X_00B4212C.txt", random_quats((3,), 25), utc=NEW_YEAR, head=[])
    lines = p.read_text().splitlines()
    lines[2] = "\t".join(edit(lines[2].split("\t")))
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=what) as err:
        read_xsens_export(p)
    assert str(err.value).startswith(f"{p}{where}"), str(err.value)


#: MT Manager 2022's header: indented keys under section lines, the device's ID among them.
LONG_HEAD = [
    "// General information:",
    "//  MT Manager version: 2022.2.0",
    "//  XDA version: 2022.2.0 build 7381",
    "// Device information:",
    "//  DeviceId: 00B4D6D1",
    "//  ProductCode: MTW2-3A7G6",
    "//  Firmware Version: 4.6.0",
    "// Device settings:",
    "//  Filter Profile: human(46.1)",
    "//  Update Rate: 60.0Hz",
    "// Coordinate system: ENU",
]


def test_the_2022_header_gives_the_rate_and_the_device_id(tmp_path: Path) -> None:
    q = random_quats((5,), 26)
    p = mt_export(tmp_path / "walking_trial.txt", q, head=LONG_HEAD)  # no ID in the name
    e = read_xsens_export(p)
    assert e.rate_hz == 60.0
    assert torch.allclose(e.times, torch.arange(5, dtype=torch.float64) / 60.0)
    m = tmp_path / "map.csv"
    m.write_text("00B4D6D1,right_forearm\n")
    rec = read_xsens_folder(tmp_path, m)
    assert rec.stream.bones == ("right_forearm",)
    assert float(quat_equal_up_to_sign(rec.stream.quaternions[:, 0], q).max()) < 1e-15
