"""Vicon ``.xcp`` calibrations: the pose and intrinsics read exactly, Vicon's lens reproduced by the
fitted OpenCV one against a direct inversion of Vicon's formula, marker cameras left out, and
each malformed attribute named with its file, line and camera."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.capture.vision_inputs import read_rig
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.errors import FormatError
from fusepose.io.vicon import MAX_FIT_PX, read_vicon_rig, vicon_lens
from rig_files import optical_vicon_camera, vicon_camera, vicon_ideal, vicon_project, write_vicon

#: Lenses as Vicon video cameras may have them: pixels moved 37-92 px at the corners of a
#: 1920 x 1080 sensor, the distortion centre 8-26 px from the principal point (952.8, 537.2).
LENSES = [
    (960.0, 540.0, -3e-8, 2e-15, 0.0),
    (966.0, 535.0, -8e-8, 1e-14, 0.0),
    (940.0, 560.0, -3e-8, 2e-15, 0.0),
    (972.0, 531.0, 5e-8, -1e-14, 0.0),
]


def _rig():
    cams = ring_rig(RingRigConfig(num_cameras=4, image_size=(1920, 1080)), seed=2)
    return [c.to(torch.float64) for c in cams]


def test_poses_and_intrinsics_are_read_exactly(tmp_path: Path) -> None:
    cams = _rig()
    path = write_vicon(
        tmp_path / "cal.xcp", [vicon_camera(c, f"210734{i}") for i, c in enumerate(cams)]
    )
    got = read_rig(path)
    assert [c.name for c in got] == [f"210734{i}" for i in range(4)]
    X = torch.randn(50, 3, dtype=torch.float64) * 400 + torch.tensor([0.0, 0.0, 900.0]).double()
    for a, b in zip(cams, got, strict=True):
        assert torch.allclose(a.K, b.K) and torch.allclose(a.R, b.R, atol=1e-12)
        assert torch.allclose(a.t, b.t, atol=1e-9) and b.distortion_model == "none"
        assert float((a.project(X) - b.project(X)).abs().max()) < 1e-8
        assert b.image_size == (1920, 1080)


@pytest.mark.parametrize("radial", LENSES)
@pytest.mark.filterwarnings("ignore:.*the OpenCV lens fitted")
def test_the_fitted_lens_projects_as_vicons(tmp_path: Path, radial) -> None:
    """Against Vicon's own formula inverted step by step (``rig_files.vicon_project``): the
    fusepose camera projects and undistorts every part of the sensor within the fit's error."""
    cam = _rig()[0]
    path = write_vicon(tmp_path / "cal.xcp", [vicon_camera(cam, "1", radial)])
    (got,) = read_vicon_rig(path)
    _, error = vicon_lens(cam.K.numpy(), (1920, 1080), radial[:2], radial[2:])
    assert got.distortion_model in ("opencv", "thin_prism") and error < 0.25
    # points seen all over the sensor, at 2-4 m
    u, v = np.meshgrid(np.linspace(0, 1919, 25), np.linspace(0, 1079, 15))
    seen = torch.tensor(np.stack([u.ravel(), v.ravel()], -1), dtype=torch.float64)
    ideal = vicon_ideal(seen, radial)
    rays = torch.cat([cam.pixels_to_normalized(ideal), torch.ones(len(ideal), 1).double()], -1)
    depth = torch.linspace(2000, 4000, len(ideal), dtype=torch.float64)[:, None]
    X = (rays * depth - cam.t) @ cam.R  # world points Vicon's camera sees at those pixels
    reference = vicon_project(cam, X, radial)
    assert float((reference - seen).abs().max()) < 1e-6  # the two directions of the formula agree
    moved = float((seen - ideal).norm(dim=-1).max())
    off = float((got.project(X) - seen).norm(dim=-1).max())
    back = float((got.undistort_points(seen) - ideal).norm(dim=-1).max())
    print(f"lens {radial}: Vicon moves pixels up to {moved:.1f} px; fit {error:.4f} px, "
          f"projection {off:.4f} px, undistortion {back:.4f} px from Vicon's")  # fmt: skip
    assert moved > 20.0  # a lens that matters
    assert off < 1.2 * error + 0.01 and back < 1.2 * error + 0.01  # between the fit's grid


def test_a_lens_fitted_poorly_is_reported(tmp_path: Path) -> None:
    cam = _rig()[0]
    strong = (940.0, 560.0, 5e-8, -1e-14, 0.0)  # 46 px, its centre 28 px off: 0.40 px
    path = write_vicon(tmp_path / "cal.xcp", [vicon_camera(cam, "2107346", strong)])
    with pytest.warns(UserWarning, match=r"off by up to 0\.\d\d px on camera 2107346") as caught:
        read_vicon_rig(path)
    figure = float(re.search(r"up to (\d\.\d\d) px", str(caught[0].message)).group(1))
    assert figure > MAX_FIT_PX


def test_marker_cameras_are_left_out(tmp_path: Path) -> None:
    cams = _rig()
    elems = [
        optical_vicon_camera("2200001"),
        vicon_camera(cams[0], "1"),
        vicon_camera(cams[1], "2"),
    ]
    path = write_vicon(tmp_path / "cal.xcp", elems)
    with pytest.warns(UserWarning, match=r"1 Vicon camera\(s\) left out .*2200001 \(Vantage V5"):
        got = read_vicon_rig(path)
    assert [c.name for c in got] == ["1", "2"]
    with pytest.raises(FormatError, match="no video camera"):
        read_vicon_rig(write_vicon(tmp_path / "none.xcp", [optical_vicon_camera("7")]))


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('FOCAL_LENGTH="', 'FOCAL_LENGTH="x', r":6: camera '1': <KeyFrame> 'FOCAL_LENGTH' must be"),
        ('POSITION="', 'POSITION="1 ', r":6: camera '1': <KeyFrame> 'POSITION' must be 3 finite"),
        ('ORIENTATION="', 'ORIENTATION="0.5 ', r"'ORIENTATION' must be 4 finite numbers"),
        ("Vicon3Parameter", "ThirdOrder", r"names the lens model 'ThirdOrder'"),
        ("VICON_RADIAL2", "VICON_RADIAL", r"'VICON_RADIAL' \(Vicon's older lens model\)"),
        (
            " -8e-08 ",
            " -8e-06 ",
            r":6: camera '1': <KeyFrame> 'VICON_RADIAL2' .* folds or overflows",
        ),
        ('SENSOR_SIZE="1920', 'SENSOR_SIZE="-1920', r":3: camera '1': <Camera> 'SENSOR_SIZE' must"),
        ('PRINCIPAL_POINT="', 'PRINCIPAL_POINT="nan ', r"'PRINCIPAL_POINT' must be 2 finite"),
        ('DEVICEID="1"', 'DEVICEID=""', r":3: camera 1 has no 'DEVICEID'"),
        ("<KeyFrames>", "<KeyFrames/><Unused>", r":3: camera '1' has no <KeyFrame>"),
        ("</Cameras>", "</Camera>", r":\d+:\d+: invalid XML"),
    ],
)
def test_malformed_files_name_file_line_and_camera(tmp_path: Path, old, new, message) -> None:
    cam = _rig()[0]
    path = write_vicon(tmp_path / "cal.xcp", [vicon_camera(cam, "1", LENSES[1])])
    text = path.read_text()
    assert old in text
    path.write_text(
        text.replace(old, new, 1).replace("</KeyFrames>", "</Unused>", "<Unused>" in new)
    )
    with pytest.raises(
        FormatError, match=rf"cal\.xcp{message if message.startswith(':') else '.*' + message}"
    ):
        read_vicon_rig(path)


def test_a_quaternion_that_is_no_rotation_and_another_root(tmp_path: Path) -> None:
    cam = _rig()[0]
    path = write_vicon(tmp_path / "cal.xcp", [vicon_camera(cam, "1")])
    text = path.read_text()
    q = re.search(r'ORIENTATION="([^"]+)"', text).group(1)
    doubled = " ".join(repr(2 * float(v)) for v in q.split())
    path.write_text(text.replace(q, doubled))
    with pytest.raises(
        FormatError, match=r"cal\.xcp:6: .*unit quaternion \(x y z w\), its norm is 2"
    ):
        read_vicon_rig(path)
    other = tmp_path / "other.xml"
    other.write_text("<Calibration><Camera/></Calibration>\n")
    with pytest.raises(ValueError, match="not EasyMocap"):  # an XML that is neither is no rig
        read_rig(other)
    other.write_text("<Cameras><Camera/></Cameras>\n")
    with pytest.raises(FormatError, match=r"other\.xml:1: camera 1 has no 'DEVICEID'"):
        read_rig(other)  # XML whose root is <Cameras>: read as Vicon's
