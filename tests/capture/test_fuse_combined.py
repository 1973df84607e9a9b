"""``fusepose fuse`` with the options of its three parts combined (config file, IMU step, inputs and
outputs), on the synthetic capture: names the docs give, a resolved config repeating its run, the
one-person and the several-people paths, and errors as one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic_capture import BLIND, FPS, SKEL, make_capture
from typer.testing import CliRunner

from fusepose.capture.imu_files import read_imu_csv
from fusepose.capture.pipeline import fuse_capture
from fusepose.capture.sources import fuse_people
from fusepose.cli import app


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    return make_capture(tmp_path_factory.mktemp("combined"))


def args(c: dict, out: Path, *more: str) -> list[str]:
    root = c["root"]
    return [
        "fuse",
        str(root / "rig.toml"),
        *map(str, sorted((root / "pose").iterdir())),
        "--layout",
        ",".join(SKEL.names),
        "--fps",
        str(FPS),
        "--out",
        str(out),
        *more,
    ]


def write_config(c: dict, path: Path, *lines: str) -> Path:
    root = c["root"]
    dirs = ", ".join(f'"{p}"' for p in sorted((root / "pose").iterdir()))
    head = [
        f'rig = "{root / "rig.toml"}"',
        f"keypoints = [{dirs}]",
        f'layout = "{",".join(SKEL.names)}"',
        f"fps = {FPS}",
    ]
    path.write_text("\n".join([*head, *lines]) + "\n")
    return path


def test_config_takes_the_flags_names_and_its_written_back_copy_repeats_the_run(
    capture, tmp_path: Path
) -> None:
    root = capture["root"]
    cfg = write_config(
        capture,
        tmp_path / "fuse.toml",
        f'imu = "{root / "imu.csv"}"',
        f'imu_calibration = "{root / "imu_calibration.toml"}"',  # --imu-calibration
        'format = "openpose"',  # --format
        'filter = "butterworth"',
        f'out = "{tmp_path / "out"}"',
    )
    res = CliRunner().invoke(app, ["fuse", "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    first = dict(np.load(tmp_path / "out" / "capture.npz"))
    assert "replaced" in first  # the IMU step ran with the calibration file
    again = CliRunner().invoke(
        app,
        ["fuse", "--config", str(tmp_path / "out" / "fuse.toml"), "--out", str(tmp_path / "again")],
    )
    assert again.exit_code == 0, again.output
    second = dict(np.load(tmp_path / "again" / "capture.npz"))
    assert sorted(first) == sorted(second)
    for key, value in first.items():
        np.testing.assert_array_equal(value, second[key], err_msg=key)
    cfg.write_text(cfg.read_text() + f'calibration = "{root / "imu_calibration.toml"}"\n')
    res = CliRunner().invoke(app, ["fuse", "--config", str(cfg)])
    assert res.exit_code == 1 and "'calibration' repeats" in res.output


def test_several_people_path_of_openpose_folders(capture, tmp_path: Path) -> None:
    """--person on OpenPose folders keeps their layout and copes with a frame where a camera saw
    nobody (the synthetic capture's frame BLIND); the IMU report is printed per person."""
    root = capture["root"]
    imu = ["--imu", str(root / "imu.csv"), "--imu-calibration", str(root / "imu_calibration.toml")]
    res = CliRunner().invoke(
        app, args(capture, tmp_path / "all", *imu, "--person", "all", "--filter", "butterworth")
    )
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output and "person 0:" in res.output
    one = CliRunner().invoke(app, args(capture, tmp_path / "one", *imu, "--filter", "butterworth"))
    assert one.exit_code == 0, one.output
    people = np.load(tmp_path / "all" / "person_0" / "capture.npz")
    single = np.load(tmp_path / "one" / "capture.npz")
    assert people["triangulated"].shape == single["triangulated"].shape
    assert np.isnan(people["triangulated"][BLIND]).all()
    ok = ~np.isnan(single["triangulated"]).any(-1)
    assert np.abs(people["triangulated"][ok] - single["triangulated"][ok]).max() < 1e-6


def test_option_values_checked_even_where_unused(capture) -> None:
    root = capture["root"]
    for option in ({"fit": "lqs"}, {"filter_space": "locl"}, {"filter": "butterwort"}):
        with pytest.raises(ValueError, match=f"{next(iter(option))} must be one of"):
            fuse_capture(
                root / "rig.toml",
                sorted((root / "pose").iterdir()),
                method="none",
                layout=SKEL.names,
                fps=FPS,
                **option,
            )


def test_errors_are_one_line_naming_the_file_or_option(capture, tmp_path: Path) -> None:
    root = capture["root"]
    text = (root / "imu_calibration.toml").read_text()
    (tmp_path / "one.toml").write_text(text[: text.index("\n\n[")] + "\n")  # one sensor
    for more, expected in (
        (
            ["--imu", str(root / "imu.csv"), "--imu-calibration", str(tmp_path / "nope.toml")],
            "nope.toml",
        ),
        (["--imu", str(tmp_path / "nope.csv"), "--imu-calibration", "auto"], "nope.csv"),
        (["--method", "none", "--bvh-unit", "inch"], "--bvh-unit"),
        (["--method", "none", "--trc-markers", "opensim"], "--trc-markers"),
        (["--method", "kinefuse"], "--imu-calibration"),
        (["--method", "none", "--imu-time-offset", "soon"], "--imu-time-offset"),
        (["--method", "none", "--fit", "lqs"], "fit"),
        (
            ["--imu", str(root / "imu.csv"), "--imu-calibration", str(tmp_path / "one.toml")],
            "one.toml: calibration has no offsets for sensors",
        ),
        (
            [
                "--imu",
                str(root / "imu.csv"),
                "--imu-calibration",
                str(tmp_path / "one.toml"),
                "--pelvis-imu",
                "left_thigh",
            ],
            "one.toml: calibration has no offsets",
        ),
        (
            ["--imu", str(root / "imu.csv"), "--imu-calibration", "auto", "--imus", "spleen"],
            "imu.csv: no sensors ['spleen']",
        ),
    ):
        res = CliRunner().invoke(app, args(capture, tmp_path / "out", *more))
        errors = [ln for ln in res.output.splitlines() if not ln.startswith("warning: ")]
        assert res.exit_code != 0, more
        assert len(errors) == 1 and errors[0].startswith("error: ") and expected in errors[0], (
            more,
            res.output,
        )


def test_pelvis_imu_reads_the_files_as_the_limb_imus_do(capture, tmp_path: Path) -> None:
    """--quat-order reaches the pelvis sensor's reader: the same readings scalar first give the
    same result."""
    root = capture["root"]
    s = read_imu_csv(root / "imu.csv")
    head = ["time", *(f"{b}_q{i}" for b in s.bones for i in range(4))]
    wxyz = s.quaternions[..., [3, 0, 1, 2]].reshape(len(s.times), -1)
    rows = [",".join(head)]
    for t, q in zip(s.times.tolist(), wxyz.tolist(), strict=True):
        rows.append(",".join([repr(t), *("" if np.isnan(x) else repr(x) for x in q)]))
    (tmp_path / "wxyz.csv").write_text("\n".join(rows) + "\n")
    kw = dict(layout=SKEL.names, fps=FPS, pelvis_imu="left_thigh", threshold=0.0)
    dirs = sorted((root / "pose").iterdir())
    cal = root / "imu_calibration.toml"
    with pytest.warns(UserWarning):
        plain = fuse_capture(root / "rig.toml", dirs, root / "imu.csv", cal, **kw)
        scalar_first = fuse_capture(
            root / "rig.toml", dirs, tmp_path / "wxyz.csv", cal, quat_order="wxyz", **kw
        )
    assert torch.allclose(plain.fused, scalar_first.fused, atol=1e-6, equal_nan=True)


def test_person_on_the_pose2sim_demo_keeps_the_openpose_layout(
    pose2sim_demo: Path, tmp_path: Path
) -> None:
    """--person 0 on OpenPose BODY_25B folders with the default --layout (body25b) and --fit lsq:
    the subject, 100 frames."""
    res = CliRunner().invoke(
        app,
        [
            "fuse",
            str(pose2sim_demo / "calibration" / "Calib_qualisys.toml"),
            *(str(pose2sim_demo / "pose" / f"cam{v}_json") for v in range(1, 5)),
            "--method",
            "none",
            "--fps",
            "60",
            "--person",
            "0",
            "--fit",
            "lsq",
            "--filter",
            "butterworth",
            "--out",
            str(tmp_path),
        ],
    )
    assert res.exit_code == 0, res.output
    fused = np.load(tmp_path / "capture.npz")["fused"]
    assert fused.shape == (100, SKEL.num_joints, 3) and np.isfinite(fused).all()


def test_config_person_as_a_number(tmp_path: Path) -> None:
    from fusepose.capture.config import read_config

    (tmp_path / "fuse.toml").write_text("person = 1\n")
    assert read_config(tmp_path / "fuse.toml")["person"] == "1"
    (tmp_path / "fuse.toml").write_text('person = "all"\n')
    assert read_config(tmp_path / "fuse.toml")["person"] == "all"


def test_several_people_path_checks_the_camera_order(capture, tmp_path: Path) -> None:
    """The associated detections keep their sources' names, so the order check sees them (it
    compared the rig's names with themselves and passed any order)."""
    root = capture["root"]
    dirs = sorted((root / "pose").iterdir())
    dirs[0], dirs[1] = dirs[1], dirs[0]
    with pytest.raises(ValueError, match="not in the rig's camera order"):
        fuse_people(root / "rig.toml", dirs, 0, layout=SKEL.names, method="none", fps=FPS)


def test_imu_options_this_run_does_not_use_are_warnings(capture, tmp_path: Path) -> None:
    root = capture["root"]
    imu = ["--imu", str(root / "imu.csv"), "--imu-calibration", str(root / "imu_calibration.toml")]
    res = CliRunner().invoke(
        app,
        args(
            capture, tmp_path, *imu, "--imu-map", str(root / "map.csv"), "--imu-drift-window", "5"
        ),
    )
    assert res.exit_code == 0, res.output
    assert "warning: imu_map " in res.output and "warning: imu_drift_window" in res.output
    res = CliRunner().invoke(app, args(capture, tmp_path, *imu, "--method", "none"))
    assert res.exit_code == 0 and "warning: method 'none' fuses no IMU" in res.output


def test_several_people_path_takes_one_folder_of_camera_folders(capture) -> None:
    root = capture["root"]
    kw = dict(layout=SKEL.names, method="none", fps=FPS)
    whole = fuse_people(root / "rig.toml", [root / "pose"], 0, **kw)[0]
    each = fuse_people(root / "rig.toml", sorted((root / "pose").iterdir()), 0, **kw)[0]
    assert torch.equal(whole.triangulated.isnan(), each.triangulated.isnan())
    assert whole.diagnostics["camera_order"] == "verified by names"


def test_fit_lsq_without_fusion_or_filter_is_the_least_squares_fit(capture) -> None:
    root = capture["root"]
    kw = dict(layout=SKEL.names, method="none", fps=FPS)
    dirs = sorted((root / "pose").iterdir())
    with pytest.warns(UserWarning):
        ik = fuse_capture(root / "rig.toml", dirs, **kw)
        lsq = fuse_capture(root / "rig.toml", dirs, fit="lsq", **kw)
    assert lsq.diagnostics["fit"] == "lsq" and lsq.local_rotations is not None
    std = lsq.diagnostics["bone_length_std_fused_mm"]
    assert std < 1e-6 < ik.diagnostics["bone_length_std_fused_mm"]  # rest lengths kept
