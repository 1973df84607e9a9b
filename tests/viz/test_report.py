"""The report of an experiment: tables against hand-computed figures, metrics.json, PNGs, atomicity.

The fake result offsets every joint of the ground truth along +x by a known length per joint, so
each per-joint error is that length exactly:

- sequence ``S1/W2`` (seen): baseline error ``10 + j`` mm at joint ``j``; ``S4/FS3`` (unseen):
  ``20 + 2 j``; both 10 frames, so the baseline's per-joint error is ``15 + 1.5 j``.
- NaiveFuse: 3 mm less at the 8 IMU joints, the others untouched.
- KineFuse: 5 mm less at the IMU joints, 1 mm less elsewhere, but only 0.04 mm less at the belly.
- AdaDeepFuse: 6 mm less at the IMU joints, 0.2 mm more at the neck, the rest untouched.
"""

from __future__ import annotations

import csv
import json
import math
import os
import stat

import matplotlib.image as mpimg
import pytest
import roma
import torch
from rich.console import Console

from fusepose import Camera, Skeleton, forward_kinematics
from fusepose.evaluation.results import ExperimentResult, SequenceResult, compute_metrics
from fusepose.imu import resolve_imu_joints
from fusepose.viz import (
    bone_angles,
    plot_bone_angles,
    plot_skeletons,
    print_tables,
    save_figure,
    table1,
    table3,
    table5,
    write_report,
)
from fusepose.viz.report import FIGURES, json_ready
from fusepose.viz.tables import format_change, summary_table

T = 10
SK = Skeleton.preset("totalcapture16")
IMU = resolve_imu_joints(SK, "limbs8")  # rkne rank lkne lank lelb lwri relb rwri
J = SK.num_joints
D = torch.float64


def _camera(angle: float, name: str) -> Camera:
    """A 1920x1080 camera 4 m from the origin at ``angle`` (radians), 1.6 m high, looking at the
    body."""
    c = torch.tensor([4000.0 * math.cos(angle), 4000.0 * math.sin(angle), 1600.0], dtype=D)
    forward = torch.tensor([0.0, 0.0, 1000.0], dtype=D) - c
    forward = forward / forward.norm()
    right = torch.linalg.cross(forward, torch.tensor([0.0, 0.0, 1.0], dtype=D))
    right = right / right.norm()
    R = torch.stack([right, torch.linalg.cross(forward, right), forward])
    K = torch.tensor([[1300.0, 0.0, 960.0], [0.0, 1300.0, 540.0], [0.0, 0.0, 1.0]], dtype=D)
    return Camera(K, R, -R @ c, image_size=(1920, 1080), name=name)


CAMERAS = [_camera(0.3, "1"), _camera(0.3 + math.pi / 2, "3")]


def _motion() -> tuple[torch.Tensor, torch.Tensor]:
    """``(T, J, 3)`` ground truth with swinging limbs and ``(T, K, 4)`` its exact IMU rotations."""
    t = torch.linspace(0.0, 1.0, T, dtype=D)
    rotvec = torch.zeros(T, J, 3, dtype=D)
    rotvec[:, SK.index("relb"), 1] = 1.2
    rotvec[:, SK.index("lelb"), 1] = -1.2
    rotvec[:, SK.index("rwri"), 2] = -0.5 - t
    rotvec[:, SK.index("rkne"), 0] = 0.4 * torch.sin(6 * t)
    rotvec[:, SK.index("lkne"), 0] = -0.4 * torch.sin(6 * t)
    rest = SK.rest_pose().to(D)
    root = torch.tensor([0.0, 0.0, 900.0], dtype=D).expand(T, 3)
    gt, G = forward_kinematics(roma.rotvec_to_unitquat(rotvec), rest, SK, root, return_global=True)
    return gt, G[:, list(IMU)]


def _offset(gt: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    out = gt.clone()
    out[..., 0] += lengths
    return out


def _errors(scale: float) -> dict[str, torch.Tensor]:
    base = scale * (10.0 + torch.arange(J, dtype=D))
    imu = torch.zeros(J, dtype=torch.bool)
    imu[list(IMU)] = True
    nf = torch.where(imu, base - 3.0, base)
    kf = torch.where(imu, base - 5.0, base - 1.0)
    kf[SK.index("belly")] = base[SK.index("belly")] - 0.04
    adf = torch.where(imu, base - 6.0, base)
    adf[SK.index("neck")] += 0.2
    return {"baseline": base, "naivefuse": nf, "kinefuse": kf, "adadeepfuse": adf}


def _result(cameras: list | None = CAMERAS, imu: tuple[int, ...] = IMU) -> ExperimentResult:
    gt, q = _motion()
    seqs = []
    for name, subject, seen, scale in (("W2", "S1", True, 1.0), ("FS3", "S4", False, 2.0)):
        poses = {m: _offset(gt, e) for m, e in _errors(scale).items()}
        det = (
            None
            if cameras is None
            else torch.stack([c.project(poses["baseline"]) for c in cameras], 1)
        )
        seqs.append(
            SequenceResult(
                name,
                subject,
                seen,
                50.0,
                gt,
                poses,
                q[:, [IMU.index(j) for j in imu]],
                SK.rest_pose().to(D),
                det,
                cameras,
            )
        )
    return ExperimentResult(SK, imu, seqs, info={"test": True})


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    result = _result()
    return result, out, write_report(result, out, extra={"seed": 7})


# ------------------------------------------------------------------------------------- tables


def test_format_change_marks_unchanged_and_direction():
    assert format_change(-2.2) == "(↓ 2.2)"
    assert format_change(0.2) == "(↑ 0.2)"
    assert format_change(0.04) == "(-)"
    assert format_change(-0.049) == "(-)"
    assert format_change(-0.06) == "(↓ 0.1)"
    assert format_change(None) == "" and format_change(math.nan) == ""


def test_table1_columns_and_values():
    t = table1(compute_metrics(_result()))
    assert t.columns == ["Seen W2", "Unseen FS3", "Average"]
    assert t.index[0] == "AlgTri (baseline)" and t.index[2] == "KineFuse"
    base = t.values[0]
    assert base[0] == pytest.approx(17.5)  # mean of 10 + j over 16 joints
    assert base[1] == pytest.approx(35.0)
    assert base[2] == pytest.approx(26.25)
    assert t.values[1][2] == pytest.approx(26.25 - 3.0 * 8 / 16)  # NaiveFuse average
    assert "| Seen W2 | Unseen FS3 | Average |" in t.to_markdown()


def test_table3_per_joint_changes_and_unchanged_marks():
    t = table3(compute_metrics(_result()))
    row = {label: r for r, label in enumerate(t.index)}
    knee = row["Right Knee"]  # j = 2: baseline 15 + 3 = 18
    assert [t.cell(knee, c) for c in range(4)] == [
        "18.0",
        "15.0 (↓ 3.0)",
        "13.0 (↓ 5.0)",
        "12.0 (↓ 6.0)",
    ]
    belly = row["Belly"]  # j = 7: 25.5; KineFuse only 0.04 mm better -> unchanged
    assert [t.cell(belly, c) for c in range(4)] == ["25.5", "25.5 (-)", "25.5 (-)", "25.5 (-)"]
    neck = row["Neck"]  # j = 8: 27.0, AdaDeepFuse 0.2 mm worse
    assert t.cell(neck, 2) == "26.0 (↓ 1.0)" and t.cell(neck, 3) == "27.2 (↑ 0.2)"
    assert t.index[-1] == "Average"
    kf_avg = 26.25 - (5.0 * 8 + 1.0 * 7 + 0.04) / 16
    assert t.values[-1][2] == pytest.approx(kf_avg)
    assert t.changes[-1][2] == pytest.approx(kf_avg - 26.25)
    assert t.changes[-1][0] is None  # the baseline has no change


def test_table5_split_and_improvement():
    metrics = compute_metrics(_result())
    t = table5(metrics)
    imu_base = sum(15.0 + 1.5 * j for j in IMU) / 8
    others = [j for j in range(1, J) if j not in IMU]
    other_base = sum(15.0 + 1.5 * j for j in others) / len(others)
    assert t.values[0] == pytest.approx([imu_base, other_base, 26.25])
    assert t.cell(1, 0) == f"{imu_base - 3:.1f} (↓ 3.0)"
    assert t.cell(1, 1).endswith("(-)")  # NaiveFuse leaves the other joints alone
    s = summary_table(metrics)
    assert s.values[1][1] == pytest.approx(100 * 1.5 / 26.25)  # NaiveFuse improvement, %
    assert s.values[0][1] == pytest.approx(0.0)


def test_console_rendering():
    console = Console(record=True, width=140)
    print_tables(compute_metrics(_result()), _result(), console)
    text = console.export_text()
    for needle in (
        "Table I",
        "Table III",
        "Table V",
        "Right Knee",
        "15.0 (↓ 3.0)",
        "25.5 (-)",
        "20 frames",
    ):
        assert needle in text


# ------------------------------------------------------------------------------------- report


def test_report_files_and_csv(report):
    _, out, paths = report
    for key in ("metrics", "tables", "table1", "table3", "table5", "summary", "readme", *FIGURES):
        assert paths[key].is_file() and paths[key].parent == out, key
    with open(paths["table3"], newline="") as f:
        rows = {r["Joint"]: r for r in csv.DictReader(f)}
    assert float(rows["Right Knee"]["NaiveFuse (mm)"]) == pytest.approx(15.0)
    assert float(rows["Right Knee"]["NaiveFuse change (mm)"]) == pytest.approx(-3.0)
    assert float(rows["Belly"]["KineFuse change (mm)"]) == pytest.approx(-0.04)
    assert "(-)" in paths["tables"].read_text()


def test_metrics_json_round_trip(report):
    result, _, paths = report
    loaded = json.loads(paths["metrics"].read_text())
    expected = compute_metrics(result)
    expected["seed"] = 7
    assert loaded == json_ready(expected)
    assert loaded["kinefuse"]["per_joint"]["rkne"] == pytest.approx(13.0)
    assert json_ready({"a": [math.nan, 1.0]}) == {"a": [None, 1.0]}


def _assert_picture(path) -> None:
    img = mpimg.imread(path)  # (H, W, 4) floats in [0, 1]
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300, img.shape
    ink = (img[..., :3] < 0.9).any(-1).mean()
    assert 0.01 < ink < 0.9, f"{path.name}: {ink:.3f} of the pixels are drawn"
    assert img[..., :3].std() > 0.05


def test_pngs_are_real_pictures(report):
    _, _, paths = report
    for key in FIGURES:
        _assert_picture(paths[key])


def test_readme_embeds_figures_and_tables(report):
    _, _, paths = report
    text = paths["readme"].read_text()
    for _, (fname, _) in FIGURES.items():
        assert f"]({fname})" in text
    assert "Table III" in text and "table1.csv" in text and "not drawn" not in text


def test_report_files_have_the_mode_the_umask_gives(report):
    _, out, paths = report
    mask = os.umask(0o022)
    os.umask(mask)
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths.values()} == {0o666 & ~mask}


def test_no_temporary_files_left(report):
    _, out, paths = report
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths.values())


# ------------------------------------------------------------------------------------- fallbacks


def test_skeletons_without_cameras_use_orthographic_views(tmp_path):
    fig = plot_skeletons(_result(cameras=None), n_frames=1)
    assert "orthographic" in fig.axes[0].get_ylabel()
    _assert_picture(save_figure(fig, tmp_path / "ortho.png"))


def test_angle_plot_needs_an_imu_on_the_bone():
    upper = resolve_imu_joints(SK, "upper4")  # no forearm IMU
    with pytest.raises(ValueError, match="carries no IMU"):
        plot_bone_angles(_result(imu=upper))


def test_bone_angles_of_the_forearm():
    result = _result()
    seq = result.sequences[0]
    rwri, relb = SK.index("rwri"), SK.index("relb")
    a = bone_angles(result, seq, rwri)
    assert torch.allclose(a["imu-gt"], torch.zeros(T, dtype=D), atol=1e-6)  # exact IMUs
    gt_bone = seq.gt[:, rwri] - seq.gt[:, relb]
    vis_bone = gt_bone + torch.tensor([1.0, 0.0, 0.0], dtype=D)  # offsets 25 - 24 mm along +x
    cos = (gt_bone * vis_bone).sum(-1) / (gt_bone.norm(dim=-1) * vis_bone.norm(dim=-1))
    assert torch.allclose(a["vision-gt"], torch.acos(cos), atol=1e-6)
    assert torch.allclose(a["vision-imu"], a["vision-gt"], atol=1e-6)
