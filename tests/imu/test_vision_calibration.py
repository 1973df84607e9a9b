"""calibrate_from_vision and estimate_time_offset on a synthetic studio capture; the drift track;
the calibration file; bad input.

Run with ``-s`` for the figures.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import pytest
import torch

from fusepose.capture.imu_files import read_imu_calibration
from fusepose.data.synthetic.imu_capture import CAMERA_FPS as FPS
from fusepose.data.synthetic.imu_capture import swap_left_right, unsynced_capture
from fusepose.data.synthetic.imu_sim import ImuSuitConfig, bone_direction_error, simulate_imus
from fusepose.data.synthetic.procedural import generate_sequence, make_subjects
from fusepose.evaluation.metrics import mpjpe
from fusepose.fusion import kine_fuse
from fusepose.imu import (
    ImuCalibration,
    calibrate,
    calibrate_from_vision,
    estimate_time_offset,
    relative_to_rest,
    resample_orientations,
)
from fusepose.imu.calibration import turn_heading
from fusepose.rotations import quat_apply, quat_geodesic, vector_angle

LEGS = ("right_thigh", "right_calf", "left_thigh", "left_calf")


def bone_dirs(G: torch.Tensor, rest_bones: torch.Tensor) -> torch.Tensor:
    return quat_apply(G, rest_bones.expand(*G.shape[:-1], 3))


@pytest.fixture(scope="module")
def self_calibrated(studio_scene, vision):
    s, (fraction, pose) = studio_scene, vision
    skel, joints = s.motion.skeleton, s.imu.joints
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no clock-rate warning: the clocks run at one rate
        offset = estimate_time_offset(
            s.imu_times, s.imu.q_sensor, s.frame_times, pose, joints, skel
        )
    q = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + offset)
    cal = calibrate_from_vision(q, pose, joints, s.motion.rest_pose(), skel)
    return fraction, pose, offset, q, cal


def test_time_offset_within_one_frame(studio_scene, self_calibrated) -> None:
    fraction, _, offset, _, _ = self_calibrated
    frames = (offset - studio_scene.offset) * FPS
    print(
        f"\nswaps {fraction:.0%}: true offset {studio_scene.offset:.4f} s, found {offset:.4f} s "
        f"({frames:+.2f} frames)"
    )
    assert abs(frames) < 1.0


def test_self_calibration_recovers_bone_directions_and_fuses_as_the_true_offsets(
    studio_scene, self_calibrated
) -> None:
    s = studio_scene
    fraction, pose, _, q, cal = self_calibrated
    skel, joints, rest = s.motion.skeleton, s.imu.joints, s.motion.rest_pose()
    q_true = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + s.offset)
    G_true = relative_to_rest(
        calibrate(q_true, s.imu.true_q_ref, s.imu.true_q_bone), s.imu.q_rest_world
    )
    G = cal.apply(q)
    rest_bones = skel.bone_vectors(rest)[list(joints)]
    vs_true = torch.rad2deg(vector_angle(bone_dirs(G, rest_bones), bone_dirs(G_true, rest_bones)))
    med = vs_true.nanmedian(0).values
    vs_gt = torch.rad2deg(bone_direction_error(s.motion, G, joints)).nanmedian(0).values
    true_gt = torch.rad2deg(bone_direction_error(s.motion, G_true, joints)).nanmedian(0).values
    fused = kine_fuse(pose, G, joints, rest, skel).pose
    fused_true = kine_fuse(pose, G_true, joints, rest, skel).pose
    e, e_true = (
        float(mpjpe(fused, s.motion.positions)),
        float(mpjpe(fused_true, s.motion.positions)),
    )
    print(
        f"\nswaps {fraction:.0%}: bone direction vs the true calibration, median deg "
        f"{dict(zip(cal.bones, [round(x, 2) for x in med.tolist()], strict=True))}\n"
        f"  vs ground truth {[round(x, 2) for x in vs_gt.tolist()]} (true offsets: "
        f"{[round(x, 2) for x in true_gt.tolist()]})\n"
        f"  residual {[round(x, 1) for x in cal.residual_deg.tolist()]} deg, frames used "
        f"{cal.frames_used.tolist()} of {pose.shape[0]}, twist {cal.twist}\n"
        f"  KineFuse MPJPE {e:.2f} mm self-calibrated, {e_true:.2f} mm true offsets, vision "
        f"{float(mpjpe(pose, s.motion.positions)):.2f} mm"
    )
    legs = torch.tensor([b in LEGS for b in cal.bones])
    assert float(med[legs].max()) < 1.0
    # the arms' triangulated bones are 10-16 deg off (median) in the studio: measured 1.59 deg
    # clean and 1.60 swapped on this scene (swaps undone)
    assert float(med[~legs].max()) < 1.8
    assert abs(e - e_true) < 0.5
    assert bool((cal.frames_used > 0.6 * pose.shape[0]).all())
    # the thighs' and upper arms' twist comes from the child bone: their full rotation is right
    children = torch.tensor([t == "child" for t in cal.twist])
    assert cal.twist == ("child", "convention") * 4
    rot = torch.rad2deg(quat_geodesic(G, G_true)).nanmedian(0).values
    assert float(rot[children].max()) < 4.0, rot


def test_left_right_swaps_are_undone_not_just_down_weighted(studio_scene) -> None:
    """With 20 % of the frames swapped the calibration is the clean one (measured <= 0.04 deg
    apart; only down-weighting the swapped frames left 0.3-0.7 deg)."""
    s = studio_scene
    skel, joints, rest = s.motion.skeleton, s.imu.joints, s.motion.rest_pose()
    q = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + s.offset)
    clean = calibrate_from_vision(q, s.pose_vis, joints, rest, skel)
    rest_bones = skel.bone_vectors(rest)[list(joints)]
    for seed in (1, 2):
        pose = swap_left_right(s.pose_vis, skel, 0.2, seed)
        cal = calibrate_from_vision(q, pose, joints, rest, skel)
        apart = vector_angle(
            bone_dirs(cal.apply(q), rest_bones), bone_dirs(clean.apply(q), rest_bones)
        )
        apart = torch.rad2deg(apart).nanmedian(0).values
        print(f"\nswap seed {seed}: swapped vs clean calibration, deg {apart.tolist()}")
        assert float(apart.max()) < 0.15
        assert cal.twist == clean.twist


def test_full_reference_rotation_and_file_round_trip(tmp_path: Path) -> None:
    subject = make_subjects(1, seed=3)[0]
    motion = generate_sequence("acting", subject, 600, 30.0, 3, torch.float64)
    imu = simulate_imus(
        motion,
        "limbs8",
        ImuSuitConfig(noise_deg=0.5, drift_deg_per_min=0.0, ref_tilt_deg=20.0),
        seed=3,
    )
    skel, rest = motion.skeleton, motion.rest_pose()
    G_true = relative_to_rest(
        calibrate(imu.q_sensor, imu.true_q_ref, imu.true_q_bone), imu.q_rest_world
    )
    rest_bones = skel.bone_vectors(rest)[list(imu.joints)]
    errs = {}
    for heading_only in (True, False):
        cal = calibrate_from_vision(
            imu.q_sensor, motion.positions, imu.joints, rest, skel, heading_only=heading_only
        )
        a = vector_angle(
            bone_dirs(cal.apply(imu.q_sensor), rest_bones), bone_dirs(G_true, rest_bones)
        )
        errs[heading_only] = torch.rad2deg(a).nanmedian(0).values
    print(
        f"\nreferences tilted ~20 deg: heading only {errs[True].tolist()}, full "
        f"{errs[False].tolist()}"
    )
    assert float(errs[False].max()) < 0.3
    assert float(errs[True].max()) > 2.0  # a heading cannot absorb a tilted reference
    path = cal.write(tmp_path / "imu_calibration.toml")
    back = read_imu_calibration(path)  # the reader of `fusepose fuse --calibration`
    assert back.bones == cal.bones and back.twist == cal.twist
    assert torch.equal(back.frames_used, cal.frames_used)
    assert torch.allclose(back.residual_deg, cal.residual_deg, atol=0, rtol=1e-15)
    assert float(quat_geodesic(back.apply(imu.q_sensor), cal.apply(imu.q_sensor)).max()) < 1e-9


def drifting_capture(seed: int, seconds: float, fps: float = 30.0):
    """Walking with a lower-body suit whose headings drift 20 deg/min, and its calibration with
    one fixed heading: ``(motion, imu, skeleton, rest pose, fps, fixed-heading calibration)``."""
    subject = make_subjects(1, seed=seed)[0]
    motion = generate_sequence("walking", subject, int(seconds * fps), fps, seed, torch.float64)
    imu = simulate_imus(
        motion,
        "lower4",
        ImuSuitConfig(noise_deg=0.5, drift_deg_per_min=20.0, ref_tilt_deg=0.0),
        seed=seed,
    )
    skel, rest = motion.skeleton, motion.rest_pose()
    plain = calibrate_from_vision(imu.q_sensor, motion.positions, imu.joints, rest, skel)
    return motion, imu, skel, rest, fps, plain


def test_heading_drift_is_tracked_over_a_sliding_window(tmp_path: Path) -> None:
    motion, imu, skel, rest, fps, plain = drifting_capture(seed=4, seconds=120)
    tracked = calibrate_from_vision(
        imu.q_sensor, motion.positions, imu.joints, rest, skel, window_s=10.0, fps=fps
    )
    e_plain = torch.rad2deg(bone_direction_error(motion, plain.apply(imu.q_sensor), imu.joints))
    e_track = torch.rad2deg(bone_direction_error(motion, tracked.apply(imu.q_sensor), imu.joints))
    true_drift = torch.rad2deg(imu.drift)  # the readings turn by +drift: q_ref turns back by it
    found = tracked.drift_deg
    rel = lambda x: x - x.mean(0)  # noqa: E731 - the drift is found up to a constant
    track_err = (rel(found) + rel(true_drift)).abs()
    print(
        f"\ndrift range {true_drift.amax(0) - true_drift.amin(0)} deg; bone error median "
        f"{e_plain.nanmedian():.2f} deg fixed q_ref, {e_track.nanmedian():.2f} deg tracked; "
        f"track error median {track_err.median():.2f}, p95 {track_err.quantile(0.95):.2f} deg"
    )
    assert float((true_drift.amax(0) - true_drift.amin(0)).max()) > 15.0
    assert float(e_track.nanmedian()) < 0.5 * float(e_plain.nanmedian())
    assert float(track_err.median()) < 1.5
    summary = tracked.summary()
    assert set(summary) == set(tracked.bones)
    assert all(v["heading_drift_range_deg"] > 5.0 for v in summary.values())
    # The file keeps the track (its knots): read back, it applies the same drift correction.
    times = torch.arange(motion.num_frames, dtype=torch.float64) / fps
    assert torch.equal(tracked.track_times_s, times)
    back = ImuCalibration.read(tracked.write(tmp_path / "tracked.toml"))
    assert back.track_times_s.numel() < times.numel() // 10  # knots only
    gap = quat_geodesic(back.apply(imu.q_sensor, times=times), tracked.apply(imu.q_sensor))
    assert float(gap.max()) < 1e-9
    fixed = quat_geodesic(back.apply(imu.q_sensor, drift=False), tracked.apply(imu.q_sensor, False))
    assert float(fixed.max()) < 1e-9
    with pytest.raises(ValueError, match="drift track"):
        tracked.apply(imu.q_sensor[:10])
    assert tracked.apply(imu.q_sensor[:10], drift=False).shape == (10, 4, 4)


def test_heading_drift_as_one_piecewise_linear_fit(tmp_path: Path) -> None:
    """drift_knots_s: a joint piecewise-linear drift, close to the true one, and read back."""
    motion, imu, skel, rest, fps, plain = drifting_capture(seed=6, seconds=90)
    spline = calibrate_from_vision(
        imu.q_sensor, motion.positions, imu.joints, rest, skel, drift_knots_s=10.0, fps=fps
    )
    e_plain = torch.rad2deg(bone_direction_error(motion, plain.apply(imu.q_sensor), imu.joints))
    e_spline = torch.rad2deg(bone_direction_error(motion, spline.apply(imu.q_sensor), imu.joints))
    true_drift = torch.rad2deg(imu.drift)
    rel = lambda x: x - x.mean(0)  # noqa: E731 - the drift is found up to a constant
    track_err = (rel(spline.drift_deg) + rel(true_drift)).abs()
    print(
        f"\ndrift range {(true_drift.amax(0) - true_drift.amin(0)).max():.1f} deg; bone error "
        f"median {e_plain.nanmedian():.2f} deg fixed, {e_spline.nanmedian():.2f} deg spline; "
        f"track error median {track_err.median():.2f} deg"
    )
    assert float((true_drift.amax(0) - true_drift.amin(0)).max()) > 15.0
    assert float(e_spline.nanmedian()) < 0.5 * float(e_plain.nanmedian())
    assert float(track_err.median()) < 1.5
    times = torch.arange(motion.num_frames, dtype=torch.float64) / fps
    back = ImuCalibration.read(spline.write(tmp_path / "spline.toml"))
    assert back.track_times_s.numel() <= 10  # the knots: 90 s / 10 s -> 10
    gap = quat_geodesic(back.apply(imu.q_sensor, times=times), spline.apply(imu.q_sensor))
    assert float(gap.max()) < 1e-9
    with pytest.raises(ValueError, match="not both"):
        calibrate_from_vision(
            imu.q_sensor,
            motion.positions,
            imu.joints,
            rest,
            skel,
            window_s=10.0,
            drift_knots_s=10.0,
            fps=fps,
        )
    with pytest.raises(ValueError, match="drift_knots_s"):
        calibrate_from_vision(
            imu.q_sensor, motion.positions, imu.joints, rest, skel, drift_knots_s=10.0
        )


@pytest.mark.skipif(
    not os.environ.get("FUSEPOSE_TEST_LONG_CAPTURE"),
    reason="a 3-minute studio capture (two minutes or so): set FUSEPOSE_TEST_LONG_CAPTURE=1",
)
def test_three_minutes_of_studio_capture_give_every_bone_within_one_degree() -> None:
    """docs/imu.md's recommended capture: 180 s with a linear heading trend (the default of
    ``fuse --imu-calibration auto``), each bone within 1 deg (median over frames) of the IMU bone
    through the true offsets with the true drift taken out, clean and swapped; a fixed heading
    is further off (the suit drifts 1 deg/min)."""
    s = unsynced_capture("freestyle", 180.0, seed=6)
    skel, joints, rest = s.motion.skeleton, s.imu.joints, s.motion.rest_pose()
    q_true = resample_orientations(
        s.imu_times, turn_heading(s.imu.q_sensor, -s.imu.drift), s.frame_times + s.offset
    )
    G_true = relative_to_rest(
        calibrate(q_true, s.imu.true_q_ref, s.imu.true_q_bone), s.imu.q_rest_world
    )
    r = skel.bone_vectors(rest)[list(joints)]
    for fraction in (0.0, 0.2):
        pose = swap_left_right(s.pose_vis, skel, fraction, seed=1) if fraction else s.pose_vis
        offset = estimate_time_offset(
            s.imu_times, s.imu.q_sensor, s.frame_times, pose, joints, skel
        )
        q = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + offset)
        worst = {}
        for name, drift in (("trend", {"drift_knots_s": math.inf, "fps": FPS}), ("fixed", {})):
            cal = calibrate_from_vision(q, pose, joints, rest, skel, **drift)
            G = cal.apply(q, times=s.frame_times)
            err = torch.rad2deg(vector_angle(bone_dirs(G, r), bone_dirs(G_true, r)))
            med = err.nanmedian(0).values
            worst[name] = float(med.max())
            print(
                f"\nswaps {fraction:.0%}, {name}: "
                + ", ".join(f"{b} {m:.2f}" for b, m in zip(cal.bones, med.tolist(), strict=True))
            )
        assert abs(offset - s.offset) * FPS < 1.0
        assert worst["trend"] < 1.0 < worst["fixed"]


def test_bad_input_is_named() -> None:
    subject = make_subjects(1, seed=5)[0]
    motion = generate_sequence("walking", subject, 60, 30.0, 5, torch.float64)
    imu = simulate_imus(motion, "limbs8", seed=5)
    skel, rest = motion.skeleton, motion.rest_pose()
    with pytest.raises(ValueError, match=r"q_sensor must be \(T, K, 4\)"):
        calibrate_from_vision(imu.q_sensor[:30], motion.positions, imu.joints, rest, skel)
    with pytest.raises(ValueError, match="valid must be"):
        calibrate_from_vision(
            imu.q_sensor,
            motion.positions,
            imu.joints,
            rest,
            skel,
            valid=torch.ones(3, dtype=torch.bool),
        )
    pose = motion.positions.clone()
    pose[5:, skel.index("lwri")] = math.nan
    with pytest.raises(ValueError, match=r"sensors \['left_forearm'\] have fewer than 10 frames"):
        calibrate_from_vision(imu.q_sensor, pose, imu.joints, rest, skel)
    with pytest.raises(ValueError, match="window_s"):
        calibrate_from_vision(imu.q_sensor, motion.positions, imu.joints, rest, skel, window_s=5.0)
    with pytest.raises(ValueError, match="twist must name"):
        ImuCalibration(("a",), imu.q_ref[:1], imu.q_bone[:1], twist=("child", "child"))
