"""x-io's Fusion through fusion_ahrs: synthetic constant rotations, rejection of a disturbed
magnetometer, the x-io reader, and the real x-io recording.

Run with ``-s`` to see the figures measured on the real file (the comparison with the former
hand-written Mahony filter is ``benchmarks/imu_xio.py``).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from fusepose.capture.ahrs import (
    fusion_ahrs,
    gravity_angle,
    heading,
    read_xio_csv,
    still_segments,
)
from fusepose.io.errors import FormatError
from fusepose.rotations import quat_apply, quat_conj, quat_geodesic, quat_mul, rotvec_to_quat


def constant_rotation(N: int = 2000, rate: float = 100.0):
    """Three sensors turning at constant body rates from known orientations, ``(N, 3, ...)``."""
    t = torch.arange(N, dtype=torch.float64) / rate
    omega = torch.tensor([[0.0, 0.0, 1.0], [0.3, -0.5, 0.2], [1.5, 0.4, -0.8]], dtype=torch.float64)
    q0 = rotvec_to_quat(
        torch.tensor([[0.0, 0.0, 0.0], [0.2, -0.1, 1.0], [-0.4, 0.3, -2.0]], dtype=torch.float64)
    )
    q_true = quat_mul(q0.expand(N, 3, 4), rotvec_to_quat(t[:, None, None] * omega))
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(N, 3, 3)
    dip = math.radians(60.0)
    north = torch.tensor([math.cos(dip), 0.0, -math.sin(dip)], dtype=torch.float64).expand(N, 3, 3)
    inv = quat_conj(q_true)
    accel, mag = quat_apply(inv, up), 48.0 * quat_apply(inv, north)
    return t, omega.expand(N, 3, 3), accel, mag, q_true


@pytest.mark.parametrize("with_mag", [True, False])
def test_constant_rotation_is_followed(with_mag: bool) -> None:
    t, gyro, accel, mag, q_true = constant_rotation()
    q0 = "first" if with_mag else q_true[0]  # without a magnetometer the heading is not observed
    q = fusion_ahrs(gyro, accel * 9.81, t, mag if with_mag else None, q0=q0)
    assert q.shape == (2000, 3, 4) and q.dtype == torch.float64
    err = torch.rad2deg(quat_geodesic(q, q_true))
    print(f"\nmag {with_mag}: error max {float(err.max()):.3f} deg, last {err[-1].tolist()}")
    assert float(err.max()) < 1.5, float(err.max())  # Fusion's gain 0.5 lags a turning sensor
    assert bool((q[..., 3] >= 0).all())


def test_tilt_error_decays_and_a_disturbed_field_is_not_followed() -> None:
    t, gyro, accel, mag, q_true = constant_rotation(N=3000)
    wrong = quat_mul(q_true[0], rotvec_to_quat(torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)))
    q = fusion_ahrs(gyro, accel, t, mag, q0=wrong)
    err = torch.rad2deg(quat_geodesic(q, q_true))
    assert float(err[0].min()) > 20.0
    assert float(err[-500:].max()) < 1.5, float(err[-500:].max())
    # a magnet nearby for 10 s: the field turns by 60 deg and grows by 30 %
    bad = (t > 10) & (t < 20)
    turn = rotvec_to_quat(torch.tensor([0.0, 0.0, math.radians(60.0)], dtype=torch.float64))
    disturbed = mag.clone()
    disturbed[bad] = 1.3 * quat_apply(turn.expand(int(bad.sum()), 3, 4), mag[bad])
    for gate, limit in ((0.05, 2.0), (None, None)):
        q = fusion_ahrs(
            gyro, accel, t, disturbed, q0=q_true[0], mag_gate=gate, recovery_trigger_s=2.0
        )
        e = float(torch.rad2deg(quat_geodesic(q, q_true))[bad].max())
        print(f"\nmag_gate {gate}: error during the disturbance up to {e:.1f} deg")
        if limit is not None:
            assert e < limit
        else:
            assert e > 10.0  # Fusion alone re-trusts the field after its recovery period


def test_bad_shapes_and_times_raise() -> None:
    t, gyro, accel, mag, _ = constant_rotation(N=10)
    with pytest.raises(ValueError, match="same shape"):
        fusion_ahrs(gyro, accel[:, :2], t)
    with pytest.raises(ValueError, match="times must increase"):
        fusion_ahrs(gyro, accel, t.flip(0))
    with pytest.raises(ValueError, match="mag must have shape"):
        fusion_ahrs(gyro, accel, t, mag[..., :2])
    with pytest.raises(ValueError, match="q0 must be"):
        fusion_ahrs(gyro, accel, t, q0="last")


def test_xio_reader_names_the_bad_cell(tmp_path: Path) -> None:
    header = ",".join(
        [
            "Time (s)",
            "Gyroscope X (deg/s)",
            "Gyroscope Y (deg/s)",
            "Gyroscope Z (deg/s)",
            "Accelerometer X (g)",
            "Accelerometer Y (g)",
            "Accelerometer Z (g)",
        ]
    )
    p = tmp_path / "sensor_data.csv"
    p.write_text(header + "\n0,0,0,0,0,0,1\n0.01,180,0,0,0,0,1\n")
    d = read_xio_csv(p)
    assert d.mag is None and math.isclose(float(d.gyro[1, 0]), math.pi)
    p.write_text(header + "\n0,0,0,0,0,0,1\n0.01,1,2,x,0,0,1\n")
    with pytest.raises(FormatError, match=r"sensor_data\.csv:3:4: not a number"):
        read_xio_csv(p)
    p.write_text(header.replace("Gyroscope Y", "Gyro Y") + "\n")
    with pytest.raises(FormatError, match=r":1:3: expected column 'Gyroscope Y"):
        read_xio_csv(p)
    # an NGIMU session's sensors.csv: the magnetometer, then a barometer column, ignored
    mag = ",Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT),Barometer (hPa)"
    p.write_text(
        header + mag + "\n0,0,0,0,0,0,1,20,0,-40,1013.2\n0.01,0,90,0,0,0,1,20,1,-40,1013.3\n"
    )
    d = read_xio_csv(p)
    assert d.mag is not None and d.mag[1].tolist() == [20.0, 1.0, -40.0]
    assert math.isclose(float(d.gyro[1, 1]), math.pi / 2)


def test_still_segments_are_the_windows_without_turn_or_acceleration() -> None:
    T = 300
    gyro = torch.zeros(T, 3, dtype=torch.float64)
    accel = torch.zeros(T, 3, dtype=torch.float64)
    accel[:, 2] = 1.0
    gyro[100:120, 0] = math.radians(10.0)  # turning
    accel[120:150, 2] = 1.05  # accelerating
    assert still_segments(gyro, accel, window=10) == [(0, 100), (150, 300)]
    assert still_segments(gyro, accel, window=10, max_rate=math.radians(20.0)) == [
        (0, 120),
        (150, 300),
    ]
    assert still_segments(gyro, accel, window=151) == []


def test_real_xio_recording_gravity_and_still_heading(shared_data: Path) -> None:
    path = shared_data / "imu" / "xio_fusion" / "sensor_data.csv"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    d = read_xio_csv(path)
    assert d.times.shape[0] > 13000 and d.mag is not None
    segs = still_segments(d.gyro, d.accel, window=100)  # 1 s windows at ~100 Hz
    long = [(a, b) for a, b in segs if float(d.times[b - 1] - d.times[a]) > 5.0]
    assert len(long) >= 3  # measured: 0-13 s, 59-65, 72-80, 96-101, 101-116, 117-135 s
    quiet = torch.zeros(d.times.shape[0], dtype=torch.bool)
    for a, b in segs:
        quiet[a:b] = True
    for name, mag in (("gyro+accel", None), ("gyro+accel+mag", d.mag[:, None])):
        q = fusion_ahrs(d.gyro[:, None], d.accel[:, None], d.times, mag)[:, 0]
        angle = torch.rad2deg(gravity_angle(q, d.accel))[quiet]
        h = torch.rad2deg(heading(q))
        drift = [abs((float(h[b - 1] - h[a]) + 180.0) % 360.0 - 180.0) for a, b in long]
        print(
            f"\n{name}: gravity vs accelerometer in quiet periods ({int(quiet.sum())} samples): "
            f"median {angle.median():.2f} deg, p95 {angle.quantile(0.95):.2f}, max "
            f"{angle.max():.2f}; heading change over still stretches (> 5 s) "
            f"{[round(x, 2) for x in drift]} deg"
        )
        # measured: median 0.21, p95 1.31 deg (max 8 deg: the first samples after a movement)
        assert float(angle.median()) < 0.5 and float(angle.quantile(0.95)) < 2.0
        # measured: <= 0.29 deg (gyro only) and <= 1.7 deg (with the magnetometer, gated)
        assert max(drift) < 3.0


def test_steady_field_and_start_orientation() -> None:
    import numpy as np

    from fusepose.capture.ahrs import start_orientation, steady_field

    mag = np.tile(np.array([30.0, 0.0, -40.0]), (6, 2, 1))  # 50 uT
    mag[2, 1] *= 1.3  # a disturbance on sensor 1
    ok = steady_field(mag, 0.1)
    assert ok.shape == (6, 2) and not ok[2, 1] and ok.sum() == 11
    assert steady_field(mag, None).all()
    acc = np.tile(np.array([0.0, 0.0, 1.0]), (6, 2, 1))
    q = start_orientation("first", acc, mag)
    assert q.shape == (2, 4) and torch.allclose(q.norm(dim=-1), torch.ones(2, dtype=q.dtype))
    assert start_orientation(None, acc, mag) is None
    with pytest.raises(ValueError, match="q0 must be 'first'"):
        start_orientation("last", acc, mag)
