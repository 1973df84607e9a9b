"""Xsens MVN ``.mvnx`` exports: the sensor orientations read onto fusepose's bones, malformed files
named by file and line, and fused exactly as the same readings from a CSV."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from synthetic_capture import FPS, SKEL, capture_root

from fusepose.capture import fuse_capture
from fusepose.capture.imu_files import read_imu_csv
from fusepose.capture.mvnx import bone_of_label, read_mvnx
from fusepose.io.errors import FormatError
from helpers import quat_equal_up_to_sign, random_quats

LABEL = {
    "right_thigh": "RightUpperLeg",
    "right_calf": "RightLowerLeg",
    "left_thigh": "LeftUpperLeg",
    "left_calf": "LeftLowerLeg",
    "left_upper_arm": "LeftUpperArm",
    "left_forearm": "LeftForeArm",
    "right_upper_arm": "RightUpperArm",
    "right_forearm": "RightForeArm",
}


def write_mvnx(path: Path, times_ms, bones, q_xyzw, extra=("T8",)) -> Path:
    """MVN's layout: a namespace, segments, sensors (``extra`` first: no bones of fusepose),
    three calibration poses without an index, then the normal frames."""
    labels = [*extra, *(LABEL[b] for b in bones)]
    lines = [
        '<?xml version="1.0" encoding="UTF-8" standalone="no" ?>',
        '<mvnx version="4" xmlns="http://www.xsens.com/mvn/mvnx">',
        '<mvn version="2022.0.1" build="1"/>',
        "<comment></comment>",
        '<subject label="s" frameRate="100" segmentCount="2" recDate="2026-12-01">',
        '<segments><segment label="Pelvis" id="1"/><segment label="T8" id="2"/></segments>',
        "<sensors>",
        *(f'<sensor label="{x}"/>' for x in labels),
        "</sensors>",
        f'<frames segmentCount="2" sensorCount="{len(labels)}">',
    ]
    for kind in ("identity", "tpose", "tpose-isb"):
        lines.append(f'<frame time="0" index="" tc="" ms="" type="{kind}">')
        lines.append("<orientation>1 0 0 0 1 0 0 0</orientation></frame>")
    for i, (t, q) in enumerate(zip(times_ms, q_xyzw.tolist(), strict=True)):
        wxyz = [[1.0, 0.0, 0.0, 0.0]] * len(extra) + [[r[3], r[0], r[1], r[2]] for r in q]
        lines.append(f'<frame time="{t}" index="{i}" tc="00:00:00:00" ms="0" type="normal">')
        lines.append("<orientation>1 0 0 0 1 0 0 0</orientation>")
        lines.append(f"<sensorFreeAcceleration>{' 0' * 3 * len(labels)}</sensorFreeAcceleration>")
        lines.append(f"<sensorOrientation>{' '.join(repr(v) for r in wxyz for v in r)}"
                     "</sensorOrientation>")  # fmt: skip
        lines.append("</frame>")
    lines += ["</frames>", "</subject>", "</mvnx>"]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_labels_become_bones() -> None:
    assert bone_of_label("RightForeArm") == "right_forearm"
    assert bone_of_label("LeftLowerLeg") == "left_calf" and bone_of_label("Pelvis") == "pelvis"
    assert bone_of_label("RightHand") == "RightHand"


def test_read_back(tmp_path: Path) -> None:
    q = random_quats((6, 2), 1)
    bones = ("left_forearm", "right_thigh")
    s = read_mvnx(write_mvnx(tmp_path / "a.mvnx", [0, 10, 20, 30, 40, 50], bones, q))
    assert s.bones == ("T8", *bones)  # the T-pose frames are no samples
    assert torch.allclose(s.times, torch.arange(6, dtype=torch.float64) * 0.01)
    assert float(quat_equal_up_to_sign(s.quaternions[:, 1:], q).max()) < 1e-12


@pytest.mark.parametrize(
    "edit, where, what",
    [
        (
            lambda x: x.replace("</sensorOrientation>", " 1</sensorOrientation>", 1),
            ":19:",
            "has 13 values, 12 expected",
        ),  # fmt: skip
        (lambda x: x.replace('time="10"', 'time="0"'), ":24:", "does not increase"),
        (lambda x: x.replace("</frames>", "</frame>"), ":", "not valid XML"),
        (
            lambda x: x.replace("<sensorOrientation>1.0", "<sensorOrientation>2.0", 1),
            ":19:",
            "'T8' quaternion has norm 2",
        ),  # fmt: skip
    ],
)
def test_malformed_files_name_file_and_line(tmp_path: Path, edit, where, what) -> None:
    p = write_mvnx(tmp_path / "a.mvnx", [0, 10, 20], ("left_forearm", "right_thigh"),
                   random_quats((3, 2), 2))  # fmt: skip
    p.write_text(edit(p.read_text()))
    with pytest.raises(FormatError, match=what) as e:
        read_mvnx(p)
    assert str(e.value).startswith(f"{p}{where}"), str(e.value)


def test_fused_as_the_same_readings_from_a_csv(tmp_path: Path) -> None:
    root = capture_root(tmp_path)
    stream = read_imu_csv(root / "imu.csv")  # 100 Hz from -0.2 s
    ms = [round((float(t) + 0.2) * 1000) for t in stream.times]  # MVN counts from 0
    mvnx = write_mvnx(tmp_path / "take.mvnx", ms, stream.bones, stream.quaternions)
    dirs = sorted((root / "pose").iterdir())
    kw = {"layout": SKEL.names, "fps": FPS}
    cal = root / "imu_calibration.toml"
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, root / "imu.csv", cal, **kw)
    with pytest.warns(UserWarning, match=r"IMU sensors \['T8'\] are on no bone"):
        got = fuse_capture(root / "rig.toml", dirs, mvnx, cal, imu_time_offset=0.2, **kw)
    assert got.imu_bones == ref.imu_bones
    ok = ref.valid
    assert float((got.fused[ok] - ref.fused[ok]).abs().max()) < 1e-6
