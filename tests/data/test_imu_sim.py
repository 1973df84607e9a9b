"""Simulated IMUs: exact round trip through Eq. 5, drift, noise, calibration error, dropouts."""

from __future__ import annotations

import math

import pytest
import torch

from fusepose.data.motion import MotionSequence
from fusepose.data.synthetic.imu_sim import (
    IDEAL_SUIT,
    ImuSuitConfig,
    bone_direction_error,
    simulate_imus,
)
from fusepose.data.synthetic.procedural import generate_sequence, make_subject
from fusepose.imu import resolve_imu_joints
from fusepose.rotations import (
    quat_canonical,
    quat_conj,
    quat_geodesic,
    quat_mul,
    quat_to_rotvec,
)


@pytest.fixture(scope="module")
def walk() -> MotionSequence:
    return generate_sequence("walking", make_subject(2), 1200, 60.0, seed=5, dtype=torch.float64)


@pytest.fixture(scope="module")
def two_minutes() -> MotionSequence:
    """Two minutes of acting at 10 fps (drift needs time, not frames)."""
    return generate_sequence("acting", make_subject(3), 1201, 10.0, seed=6, dtype=torch.float64)


def _truth(motion: MotionSequence, joints) -> torch.Tensor:
    return motion.global_rotations[:, list(joints)]


@pytest.mark.parametrize("imus", ["limbs8", "upper4", "lower4", ["left_forearm", "rkne"]])
def test_round_trip_is_exact_without_errors(walk, imus):
    rec = simulate_imus(walk, imus, IDEAL_SUIT, seed=1)
    assert rec.joints == resolve_imu_joints(walk.skeleton, imus)
    G_imu = rec.read()
    G = _truth(walk, rec.joints)
    assert G_imu.shape == G.shape and G_imu.dtype == torch.float64
    torch.testing.assert_close(quat_canonical(G_imu), quat_canonical(G), atol=1e-6, rtol=0)
    assert quat_geodesic(G_imu, G).max() < 1e-6
    # The raw readings are not the bone rotations: offsets are really applied and undone.
    assert quat_geodesic(rec.q_sensor, G).mean() > 0.5


def test_readings_are_unit_quaternions(walk):
    rec = simulate_imus(walk, "limbs8", ImuSuitConfig(), seed=0)
    assert rec.q_sensor.shape == (walk.num_frames, 8, 4) and rec.valid.all()
    torch.testing.assert_close(
        rec.q_sensor.norm(dim=-1),
        torch.ones(walk.num_frames, 8, dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )
    assert rec.names == ("rkne", "rank", "lkne", "lank", "lelb", "lwri", "relb", "rwri")


def test_drift_is_about_the_vertical_and_grows_with_time(two_minutes):
    cfg = ImuSuitConfig(
        noise_deg=0.0, drift_deg_per_min=3.0, calibration_error_deg=0.0, ref_tilt_deg=0.0
    )
    drifts, at_minute = [], []
    for seed in range(8):
        rec = simulate_imus(two_minutes, "limbs8", cfg, seed=seed)
        world_err = quat_mul(rec.read(), quat_conj(_truth(two_minutes, rec.joints)))
        rv = quat_to_rotvec(quat_canonical(world_err))
        assert rv[..., :2].abs().max() < 1e-9  # a rotation about the world vertical
        torch.testing.assert_close(rv[..., 2], rec.drift, atol=1e-9, rtol=0)
        drifts.append(rec.drift.abs())
        at_minute.append(rec.drift[600])
    d = torch.rad2deg(torch.cat(drifts, 1))  # (T, 64)
    assert d[0].max() == 0.0
    early, mid, late = d[:100].mean(), d[500:700].mean(), d[-100:].mean()
    assert early < mid < late and late > 3.0 * early
    rms_minute = math.degrees(float(torch.cat(at_minute).pow(2).mean().sqrt()))
    assert 0.7 * 3.0 < rms_minute < 1.35 * 3.0


def test_noise_statistics_match_the_config(walk):
    cfg = ImuSuitConfig(noise_deg=2.0, drift_deg_per_min=0.0, calibration_error_deg=0.0)
    rec = simulate_imus(walk, "limbs8", cfg, seed=3)
    G = _truth(walk, rec.joints)
    ideal = quat_mul(
        quat_mul(quat_conj(rec.true_q_ref), quat_mul(G, rec.q_rest_world)), rec.true_q_bone
    )
    n = quat_to_rotvec(quat_canonical(quat_mul(quat_conj(ideal), rec.q_sensor)))  # sensor frame
    n = torch.rad2deg(n).reshape(-1, 3)
    rms = float(n.pow(2).sum(-1).mean().sqrt())
    assert abs(rms - 2.0) < 0.05 * 2.0
    torch.testing.assert_close(
        n.std(0), torch.full((3,), 2.0 / math.sqrt(3.0), dtype=torch.float64), atol=0.05, rtol=0
    )
    assert n.mean(0).abs().max() < 0.05
    per_sensor = n.reshape(walk.num_frames, 8, 3)
    lag1 = (per_sensor[1:] * per_sensor[:-1]).mean() / per_sensor.pow(2).mean()
    assert abs(float(lag1)) < 0.05  # white
    # The error of the read-back rotation has the same size (noise is all there is).
    ang = torch.rad2deg(quat_geodesic(rec.read(), G))
    assert abs(float(ang.pow(2).mean().sqrt()) - 2.0) < 0.1


def test_calibration_error_is_a_fixed_offset(walk):
    cfg = ImuSuitConfig(noise_deg=0.0, drift_deg_per_min=0.0, calibration_error_deg=3.0)
    errs = []
    for seed in range(8):
        rec = simulate_imus(walk, "limbs8", cfg, seed=seed)
        errs.append(quat_geodesic(rec.q_ref, rec.true_q_ref))
        errs.append(quat_geodesic(rec.q_bone, rec.true_q_bone))
        ang = quat_geodesic(rec.read(), _truth(walk, rec.joints))
        assert ang.max() < math.radians(20.0) and ang.mean() > 0.0
    rms = math.degrees(float(torch.cat(errs).pow(2).mean().sqrt()))
    assert 0.75 * 3.0 < rms < 1.25 * 3.0


def test_dropouts_are_nan_and_masked_only_where_dropped(walk):
    cfg = ImuSuitConfig(dropout_rate=0.1, dropout_burst_s=0.25)
    rec = simulate_imus(walk, "limbs8", cfg, seed=4)
    missing = ~rec.valid
    assert 0.05 < float(missing.float().mean()) < 0.15
    assert torch.equal(torch.isnan(rec.q_sensor).any(-1), missing)
    assert torch.equal(torch.isnan(rec.q_sensor).all(-1), missing)
    G_imu = rec.read()
    assert torch.equal(torch.isnan(G_imu).any(-1), missing)
    # Bursts: missing readings come in runs, about dropout_burst_s long on average.
    starts = (missing[1:] & ~missing[:-1]).sum() + missing[0].sum()
    mean_run = float(missing.sum()) / float(starts)
    assert 5.0 < mean_run < 30.0  # frames at 60 fps (0.25 s = 15 frames)
    # Everything present reads as without dropouts.
    rec0 = simulate_imus(walk, "limbs8", ImuSuitConfig(), seed=4)
    assert rec0.valid.all() and not torch.isnan(rec0.q_sensor).any()


def test_default_suit_is_within_a_few_degrees(walk):
    rec = simulate_imus(walk, "limbs8", ImuSuitConfig(), seed=0)
    err = torch.rad2deg(bone_direction_error(walk, rec.read(), rec.joints))
    assert err.shape == (walk.num_frames, 8)
    assert float(err.median()) < 4.0 and float(err.quantile(0.95)) < 8.0
    ideal = simulate_imus(walk, "limbs8", IDEAL_SUIT, seed=0)
    assert bone_direction_error(walk, ideal.read(), ideal.joints).max() < 1e-6


def test_reproducible_with_a_seed(walk):
    a = simulate_imus(walk, "limbs8", ImuSuitConfig(dropout_rate=0.05), seed=9)
    b = simulate_imus(
        walk, "limbs8", ImuSuitConfig(dropout_rate=0.05), seed=torch.Generator().manual_seed(9)
    )
    c = simulate_imus(walk, "limbs8", ImuSuitConfig(dropout_rate=0.05), seed=10)
    assert torch.equal(a.q_sensor.nan_to_num(), b.q_sensor.nan_to_num())
    assert torch.equal(a.valid, b.valid)
    assert not torch.equal(a.q_sensor.nan_to_num(), c.q_sensor.nan_to_num())


def test_float32_motion():
    motion = generate_sequence("running", make_subject(1), 300, 60.0, seed=2)
    rec = simulate_imus(motion, "limbs8", IDEAL_SUIT, seed=0)
    assert rec.q_sensor.dtype == torch.float32 and rec.read().dtype == torch.float32
    assert quat_geodesic(rec.read(), _truth(motion, rec.joints)).max() < 1e-3


def test_bad_config():
    with pytest.raises(ValueError, match="noise_deg"):
        ImuSuitConfig(noise_deg=-1.0)
    with pytest.raises(ValueError, match="dropout_rate"):
        ImuSuitConfig(dropout_rate=1.0)
    with pytest.raises(ValueError, match="dropout_burst_s"):
        ImuSuitConfig(dropout_burst_s=0.0)
