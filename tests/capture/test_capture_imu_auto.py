"""``fuse_capture(calibration="auto", imu_time_offset="auto")`` and ``fusepose fuse
--imu-calibration auto --imu-time-offset auto`` end to end: 20 s of walking filmed at 25 fps by
4 cameras (OpenPose-like JSON), a 100 Hz IMU suit started 0.83 s before the cameras, with random
strap angles and headings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import typer
from synthetic_capture import fuse_args
from typer.testing import CliRunner

from fusepose.capture.cli import fuse
from fusepose.capture.imu_files import ImuCalibration, read_imu_calibration, write_imu_csv
from fusepose.capture.pipeline import fuse_capture
from fusepose.data.synthetic.imu_sim import ImuSuitConfig, simulate_imus
from fusepose.data.synthetic.procedural import generate_sequence, make_subjects
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.imu import IMU_SETS
from fusepose.io.rigs import write_toml_rig
from fusepose.skeleton import Skeleton

SKEL = Skeleton.preset("totalcapture16")
FPS, IMU_RATE, SECONDS, OFFSET = 25.0, 100.0, 20.0, 0.83


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("auto")
    subject = make_subjects(1, seed=7)[0]
    worn = generate_sequence(
        "walking", subject, int((SECONDS + 1.5) * IMU_RATE), IMU_RATE, 7, torch.float64
    )
    imu = simulate_imus(worn, "limbs8", ImuSuitConfig(ref_tilt_deg=0.0), seed=7)
    bones = IMU_SETS["limbs8"]
    write_imu_csv(
        root / "imu.csv",
        torch.arange(worn.num_frames, dtype=torch.float64) / IMU_RATE,
        bones,
        imu.q_sensor,
    )
    ImuCalibration(bones, imu.true_q_ref, imu.true_q_bone, imu.q_rest_world).write(
        root / "true.toml"
    )
    filmed = worn.slice(int(OFFSET * IMU_RATE), None, int(IMU_RATE / FPS)).slice(
        0, int(SECONDS * FPS)
    )
    cams = ring_rig(RingRigConfig(num_cameras=4), seed=2)
    write_toml_rig(cams, root / "rig.toml")
    g = torch.Generator().manual_seed(0)
    for v, cam in enumerate(cams):
        uv = cam.project(filmed.positions)
        uv = uv + torch.randn(uv.shape, generator=g, dtype=torch.float64) * 1.5
        folder = root / "pose" / f"cam{v + 1}_json"
        folder.mkdir(parents=True)
        for f in range(filmed.num_frames):
            kp = torch.cat([uv[f], torch.full((SKEL.num_joints, 1), 0.9, dtype=torch.float64)], -1)
            (folder / f"c{f:05d}.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": kp.flatten().tolist()}]})
            )
    return {"root": root, "truth": filmed.positions, "bone_lengths": filmed.bone_lengths}


def run(capture: dict, calibration, offset):
    root = capture["root"]
    return fuse_capture(
        root / "rig.toml",
        sorted((root / "pose").iterdir()),
        root / "imu.csv",
        calibration,
        layout=SKEL.names,
        fps=FPS,
        imu_time_offset=offset,
        bone_lengths=capture["bone_lengths"],
    )


def test_auto_offsets_fuse_as_the_true_ones(capture) -> None:
    auto = run(capture, "auto", "auto")
    true = run(capture, capture["root"] / "true.toml", OFFSET)
    d = auto.diagnostics
    err = lambda r: float((r.fused - capture["truth"]).norm(dim=-1).nanmean())  # noqa: E731
    print(
        f"\noffset found {d['imu_time_offset_s']:.4f} s (true {OFFSET}), KineFuse MPJPE "
        f"{err(auto):.2f} mm auto, {err(true):.2f} mm true offsets; residuals "
        f"{[round(c['residual_deg'], 2) for c in d['imu_calibration'].values()]}"
    )
    assert d["imu_time_offset_source"] == "auto" and d["imu_calibration_source"] == "auto"
    assert abs(d["imu_time_offset_s"] - OFFSET) < 1.0 / FPS
    assert abs(err(auto) - err(true)) < 0.5
    assert set(d["imu_calibration"]) == set(IMU_SETS["limbs8"])
    assert true.diagnostics["imu_time_offset_source"] == "given"
    assert true.diagnostics["imu_calibration_source"] == "file"


def test_cli_auto_reports_and_writes_the_calibration(capture, tmp_path: Path) -> None:
    root = capture["root"]
    app = typer.Typer()
    app.command("fuse")(fuse)
    app.command("noop")(lambda: None)
    more = ("--imu", str(root / "imu.csv"), "--imu-calibration", "auto")
    args = ["fuse", *fuse_args(root, tmp_path, *more)]
    res = CliRunner().invoke(app, [*args, "--imu-time-offset", "auto"])
    assert res.exit_code == 0, res.output
    assert "IMU time offset (auto): +0.8" in res.output
    assert "IMU calibration (auto) left_forearm: residual" in res.output
    assert "IMU heading drift model (auto): linear trend over the capture" in res.output
    assert "IMU vertical (auto): 0.0" in res.output  # the ring rig's z is up
    cal = read_imu_calibration(tmp_path / "capture_imu_calibration.toml")
    assert cal.bones == IMU_SETS["limbs8"] and cal.residual_deg is not None
    js = json.loads((tmp_path / "capture.json").read_text())["diagnostics"]
    assert js["imu_calibration"]["right_thigh"]["twist"] == "child"
    assert js["imu_drift_model"] == "linear trend over the capture"
    res = CliRunner().invoke(app, [*args, "--imu-time-offset", "soon"])
    assert res.exit_code != 0 and "seconds or 'auto'" in res.output


def test_clock_rate_mismatch_is_a_warning_in_capture_json_too(capture, tmp_path: Path) -> None:
    from fusepose.capture.imu_files import read_imu_csv
    from fusepose.imu import ClockDriftWarning

    root = capture["root"]
    s = read_imu_csv(root / "imu.csv")
    write_imu_csv(tmp_path / "fast.csv", s.times * 1.003, s.bones, s.quaternions)
    with pytest.warns(ClockDriftWarning):
        r = fuse_capture(
            root / "rig.toml",
            sorted((root / "pose").iterdir()),
            tmp_path / "fast.csv",
            "auto",
            layout=SKEL.names,
            fps=FPS,
            imu_time_offset="auto",
            bone_lengths=capture["bone_lengths"],
        )
    assert any("clocks run at different rates" in w for w in r.diagnostics["warnings"])


@pytest.mark.parametrize("drift", [{"auto_window_s": 6.0}, {"auto_drift_knots_s": 3.0}])
def test_a_drift_track_written_by_auto_fuses_the_same_from_its_file(
    capture, tmp_path, drift
) -> None:
    root = capture["root"]
    kw = dict(
        layout=SKEL.names, fps=FPS, imu_time_offset=OFFSET, bone_lengths=capture["bone_lengths"]
    )
    views = sorted((root / "pose").iterdir())
    auto = fuse_capture(root / "rig.toml", views, root / "imu.csv", "auto", **drift, **kw)
    cal = auto.imu_calibration
    assert cal.drift_deg is not None and cal.track_times_s is not None
    path = cal.write(tmp_path / "cal.toml")
    back = read_imu_calibration(path)
    assert back.track_times_s.numel() < cal.track_times_s.numel()  # the knots only
    again = fuse_capture(root / "rig.toml", views, root / "imu.csv", path, **kw)
    assert torch.allclose(again.imu_rotations, auto.imu_rotations, atol=1e-9, rtol=0)
    assert torch.allclose(again.fused, auto.fused, atol=1e-6, rtol=0, equal_nan=True)
    plain = fuse_capture(root / "rig.toml", views, root / "imu.csv", "auto", **kw)
    assert not torch.allclose(plain.imu_rotations, auto.imu_rotations, atol=1e-6, rtol=0)


def test_auto_fits_a_linear_heading_trend_unless_told_otherwise(capture) -> None:
    """The default drift model (docs/imu.md: within 0.11 deg of a fixed heading on 30 s, the
    worst arm of 3 minutes 1.10 -> 0.83 deg): a linear trend, as ``auto_drift_knots_s=inf``;
    ``0`` keeps one fixed heading."""
    root = capture["root"]
    kw = dict(
        layout=SKEL.names, fps=FPS, imu_time_offset=OFFSET, bone_lengths=capture["bone_lengths"]
    )
    views = sorted((root / "pose").iterdir())

    def auto(**drift):
        return fuse_capture(root / "rig.toml", views, root / "imu.csv", "auto", **drift, **kw)

    default, trend, fixed = (
        auto(),
        auto(auto_drift_knots_s=float("inf")),
        auto(auto_drift_knots_s=0),
    )
    assert default.diagnostics["imu_drift_model"] == "linear trend over the capture"
    assert fixed.diagnostics["imu_drift_model"] == "one fixed heading"
    assert torch.equal(default.imu_rotations, trend.imu_rotations)
    assert default.imu_calibration.track_times_s is not None
    assert fixed.imu_calibration.drift_deg is None
    assert not torch.allclose(default.imu_rotations, fixed.imu_rotations, atol=1e-6, rtol=0)
