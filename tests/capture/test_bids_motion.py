"""BIDS motion recordings (samples, channels and sidecar of one stem): quaternion orientations per
tracked point onto bones by their labels or a map, raw samples through Fusion, times from the
sampling frequency or a LATENCY channel, and each malformed file named with line and column."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.capture.ahrs import fusion_ahrs
from fusepose.capture.bids_motion import read_bids_motion
from fusepose.capture.imu_step import read_imu_stream
from fusepose.io.errors import FormatError
from helpers import random_quats

STEM = "sub-01_task-walk_tracksys-imu"
HEAD = "name\tcomponent\ttype\ttracked_point\tunits"


def _write(folder: Path, channels: list[tuple[str, str, str, str, str]], data, rate=100.0, **meta):
    """The three files of a recording; ``data`` ``(N, C)`` (NaN written ``n/a``)."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = "\n".join("\t".join(c) for c in channels)
    (folder / f"{STEM}_channels.tsv").write_text(f"{HEAD}\n{rows}\n")
    (folder / f"{STEM}_motion.json").write_text(json.dumps({"SamplingFrequency": rate, **meta}))
    lines = ["\t".join("n/a" if math.isnan(v) else repr(float(v)) for v in row) for row in data]
    path = folder / f"{STEM}_motion.tsv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _quat_channels(point: str) -> list[tuple[str, str, str, str, str]]:
    return [
        (f"{point}_{c}", c, "ORNT", point, "n/a") for c in ("quat_x", "quat_y", "quat_z", "quat_w")
    ]


def test_quaternions_onto_bones_by_their_labels(tmp_path: Path) -> None:
    q = random_quats((50, 2), seed=3)
    pos = [("Marker_x", "x", "POS", "Marker", "mm")]  # another system's channel: ignored
    data = torch.cat([q[:, 0], q[:, 1] * 1.02, torch.zeros(50, 1)], -1).numpy()  # rounded norm
    data[7, :4] = np.nan  # LeftThigh missing one reading
    path = _write(tmp_path, _quat_channels("LeftThigh") + _quat_channels("right_shank") + pos, data)
    stream = read_bids_motion(path)
    assert stream.bones == ("left_thigh", "right_calf")
    assert torch.allclose(stream.times, torch.arange(50, dtype=torch.float64) / 100)
    want = q / q.norm(dim=-1, keepdim=True)
    got = stream.quaternions
    assert bool(torch.isnan(got[7, 0]).all()) and torch.allclose(got[8:, 0], want[8:, 0])
    assert torch.allclose(got[:, 1], want[:, 1])
    # through --imu, by its name; a map of tracked points instead of the labels
    assert read_imu_stream(path).bones == ("left_thigh", "right_calf")
    (tmp_path / "map.csv").write_text("tracked_point,bone\nright_shank,left_calf\n")
    mapped = read_imu_stream(path, sensor_map=tmp_path / "map.csv")
    assert mapped.bones == ("left_calf",) and torch.allclose(mapped.quaternions[:, 0], want[:, 1])


def test_raw_samples_through_fusion_and_latency_times(tmp_path: Path) -> None:
    """GYRO in deg/s, ACCEL, MAGN: the orientations Fusion gives the same samples in rad/s, at
    the times of a LATENCY channel in ms."""
    g = np.random.default_rng(0)
    N = 300
    gyro_deg = g.normal(0, 20, (N, 3))
    acc = np.tile([0.0, 0.0, 9.81], (N, 1)) + g.normal(0, 0.05, (N, 3))
    mag = np.tile([20.0, 0.0, -40.0], (N, 1))
    ms = np.cumsum(np.full(N, 10.0)) + g.uniform(-0.5, 0.5, N)
    channels = [("t", "n/a", "LATENCY", "n/a", "ms")]
    for kind, unit in (("GYRO", "deg/s"), ("ACCEL", "m/s^2"), ("MAGN", "uT")):
        channels += [(f"LeftForeArm_{kind}_{c}", c, kind, "LeftForeArm", unit) for c in "xyz"]
    path = _write(tmp_path, channels, np.column_stack([ms, gyro_deg, acc, mag]))
    stream = read_bids_motion(path)
    times = torch.from_numpy(ms / 1000)  # from the recording's onset
    assert stream.bones == ("left_forearm",) and torch.allclose(stream.times, times)
    want = fusion_ahrs(
        torch.from_numpy(np.radians(gyro_deg))[:, None],
        torch.from_numpy(acc)[:, None],
        times,
        torch.from_numpy(mag)[:, None],
    )
    assert torch.allclose(stream.quaternions, want)


@pytest.mark.parametrize(
    "change, message",
    [
        ("euler", r"_channels\.tsv:2: channel 'Pelvis_x': orientations as Euler angles"),
        ("cell", r"_motion\.tsv:3:2: channel 'LeftThigh_quat_y': not a number: 'x'"),
        ("columns", r"_motion\.tsv:2: 3 columns, the channels file has 4"),
        ("header", r"_channels\.tsv:1: no column \['units'\]"),
        ("rate", r"_motion\.json: SamplingFrequency must be a positive number, got None"),
        ("labels", r"no tracked point names a bone \(\['imu1'\]\): give a sensor map"),
    ],
)
def test_malformed_recordings_are_named(tmp_path: Path, change: str, message: str) -> None:
    q = random_quats((5,), seed=1).numpy()
    if change == "euler":
        channels = [(f"Pelvis_{c}", c, "ORNT", "Pelvis", "deg") for c in "xyz"]
        path = _write(tmp_path, channels, np.zeros((5, 3)))
    elif change == "labels":
        path = _write(tmp_path, _quat_channels("imu1"), q)
    else:
        path = _write(tmp_path, _quat_channels("LeftThigh"), q)
    if change == "cell":
        lines = path.read_text().splitlines()
        cells = lines[2].split("\t")
        lines[2] = "\t".join([cells[0], "x", *cells[2:]])
        path.write_text("\n".join(lines) + "\n")
    elif change == "columns":
        lines = path.read_text().splitlines()
        lines[1] = "\t".join(lines[1].split("\t")[:3])
        path.write_text("\n".join(lines) + "\n")
    elif change == "header":
        channels = tmp_path / f"{STEM}_channels.tsv"
        channels.write_text(channels.read_text().replace("\tunits", ""))
    elif change == "rate":
        (tmp_path / f"{STEM}_motion.json").write_text("{}")
    with pytest.raises(FormatError, match=message):
        read_bids_motion(path)


def test_fused_as_the_same_readings_from_a_csv(tmp_path: Path) -> None:
    from synthetic_capture import FPS, SKEL, make_capture

    from fusepose.capture import fuse_capture
    from fusepose.capture.imu_files import read_imu_csv

    (tmp_path / "c").mkdir()
    root = make_capture(tmp_path / "c")["root"]
    stream = read_imu_csv(root / "imu.csv")
    channels = [("time", "n/a", "LATENCY", "n/a", "s")]
    for bone in stream.bones:
        channels += _quat_channels(bone)
    data = torch.cat([stream.times[:, None], stream.quaternions.flatten(1)], -1).numpy()
    path = _write(tmp_path / "motion", channels, data, rate=1 / float(stream.times.diff().median()))
    dirs = sorted((root / "pose").iterdir())
    kw = {"layout": SKEL.names, "fps": FPS}
    with pytest.warns(UserWarning):
        ref = fuse_capture(
            root / "rig.toml", dirs, root / "imu.csv", root / "imu_calibration.toml", **kw
        )
    with pytest.warns(UserWarning):
        got = fuse_capture(root / "rig.toml", dirs, path, root / "imu_calibration.toml", **kw)
    assert got.imu_bones == ref.imu_bones
    ok = ref.valid
    assert float((got.fused[ok] - ref.fused[ok]).abs().max()) < 1e-6
