"""Qualisys QTM calibration exports (``.qca.txt``) written as QTM lays them out from a known rig,
read back: the same pixels for the same 3D points (the camera pose inverted, QTM's camera frame
turned to OpenCV's, subpixels /64, the principal point from the video field of view), a camera
written by hand that looks where its numbers say, the cameras left out, the video resolution,
and errors naming file, line, camera serial and attribute."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from fusepose import Camera
from fusepose.capture.vision_inputs import read_rig
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.errors import FormatError
from fusepose.io.qualisys import is_qualisys_calibration, read_qualisys_rig
from rig_files import qualisys_camera, write_qualisys

F64 = torch.float64


def rig() -> list[Camera]:
    """A ring of 4 cameras turned every way, principal points off the centre, every distortion
    coefficient non-zero (k3 too)."""
    out = []
    for i, c in enumerate(ring_rig(RingRigConfig(num_cameras=4), seed=4)):
        K = c.K.double().clone()
        K[0, 2] += 41.0 - 25 * i
        K[1, 2] -= 17.0 + 11 * i
        dist = torch.tensor([-0.12, 0.05, 1.2e-3, -2.2e-3, 8e-3], dtype=F64) * (1 + 0.1 * i)
        out.append(Camera(K, c.R.double(), c.t.double(), dist, c.image_size, f"2658{i}"))
    return out


def points() -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    box = torch.tensor([800.0, 800.0, 1600.0], dtype=F64)
    return (torch.rand(50, 3, generator=g, dtype=F64) - 0.5) * box + torch.tensor([0, 0, 1000.0])


def write(tmp_path: Path, cams, name: str = "cal.qca.txt", **kw) -> Path:
    corners = [(8 * i, 4 * i) for i in range(len(cams))]  # fields of view off the sensor corner
    elems = [
        qualisys_camera(c, c.name, corner, **kw) for c, corner in zip(cams, corners, strict=True)
    ]
    return write_qualisys(tmp_path / name, elems)


def assert_same_cameras(got: list[Camera], want: list[Camera]) -> None:
    assert [c.name for c in got] == [c.name for c in want]
    X = points()
    for g, w in zip(got, want, strict=True):
        assert g.image_size == w.image_size
        assert float((g.project(X) - w.project(X)).abs().max()) < 1e-6
        assert float((g.center - w.center).abs().max()) < 1e-6  # mm


def test_an_export_reads_back_as_the_rig(tmp_path: Path) -> None:
    """Leaving out the pose's inversion, the half turn to OpenCV's camera frame, the /64 of the
    subpixels, the field of view's corner, or dividing the distortion by 64 as well, moves every
    pixel."""
    cams = rig()
    path = write(tmp_path, cams)
    got = read_qualisys_rig(path)
    assert_same_cameras(got, cams)
    for g, w in zip(got, cams, strict=True):
        torch.testing.assert_close(g.dist, w.dist, rtol=1e-12, atol=0)
    assert read_qualisys_rig(path, dtype=torch.float32)[0].dtype == torch.float32
    assert_same_cameras(read_rig(path), cams)  # fusepose fuse's dispatch, by the file's name


def test_a_camera_written_by_hand_looks_where_its_numbers_say(tmp_path: Path) -> None:
    """The format's convention stated without the fixture writer: a camera at (0, -3000, 1000)
    mm whose QTM axes (the rows of r11..r33) are x = world x, y = world up (z), z = world -y
    (QTM's cameras look along their -z): it looks along world +y, image right = world +x, image
    down = world -z. Focal 1500 px and principal point (950, 530) px, in subpixels."""
    path = tmp_path / "hand.qca.txt"
    path.write_text(
        '<?xml version="1.0"?>\n<calibration>\n<cameras>\n'
        '<camera active="1" calibrated="true" serial="7" model="Miqus Video" viewrotation="0">\n'
        '<fov_video left="0" top="0" right="1919" bottom="1087"/>\n'
        '<transform x="0" y="-3000" z="1000" r11="1" r12="0" r13="0" r21="0" r22="0" r23="1" '
        'r31="0" r32="-1" r33="0"/>\n'
        '<intrinsic focalLengthU="96000" focalLengthV="96000" centerPointU="60800" '
        'centerPointV="33920" skew="0" radialDistortion1="0" radialDistortion2="0" '
        'radialDistortion3="0" tangentalDistortion1="0" tangentalDistortion2="0"/>\n'
        "</camera>\n</cameras>\n</calibration>\n"
    )
    (cam,) = read_qualisys_rig(path)
    assert cam.name == "7" and cam.image_size == (1920, 1088)
    torch.testing.assert_close(cam.center, torch.tensor([0.0, -3000.0, 1000.0], dtype=F64))
    X = torch.tensor([[0.0, 0, 1000], [300, 0, 1000], [0, 0, 1300], [0, 3000, 1000]], dtype=F64)
    depth = cam.world_to_camera(X)[:, 2]
    torch.testing.assert_close(depth, torch.tensor([3000.0, 3000, 3000, 6000], dtype=F64))
    uv = cam.project(X)
    torch.testing.assert_close(uv[0], torch.tensor([950.0, 530.0], dtype=F64))
    torch.testing.assert_close(uv[1], torch.tensor([950.0 + 150, 530.0], dtype=F64))  # right
    torch.testing.assert_close(uv[2], torch.tensor([950.0, 530.0 - 150], dtype=F64))  # up


def test_cameras_left_out_with_a_warning(tmp_path: Path) -> None:
    """Marker cameras (no video), inactive and uncalibrated cameras: left out, named in one
    warning; the rest in the file's order."""
    cams = rig()
    elems = [
        qualisys_camera(cams[0], "101", model="Miqus M3"),
        qualisys_camera(cams[1], cams[1].name),
        qualisys_camera(cams[2], "103").replace('active="1"', 'active="0"'),
        qualisys_camera(cams[3], cams[3].name, model="none"),  # as Pose2Sim's writer has it
        qualisys_camera(cams[0], "105").replace('calibrated="true"', 'calibrated="false"'),
    ]
    path = write_qualisys(tmp_path / "cal.qca.txt", elems)
    with pytest.warns(UserWarning) as caught:
        got = read_qualisys_rig(path)
    (message,) = [str(w.message) for w in caught]
    assert "3 Qualisys camera(s) left out" in message
    assert "101 (model 'Miqus M3': a marker camera, no video)" in message
    assert '103 (active="0")' in message and '105 (calibrated="false")' in message
    assert f"the rig holds {cams[1].name}, {cams[3].name}" in message
    assert_same_cameras(got, [cams[1], cams[3]])
    only_markers = write_qualisys(tmp_path / "m.qca.txt", elems[:1])
    with pytest.raises(FormatError, match=r"m\.qca\.txt:1: no calibrated video camera: 101 \(mo"):
        read_qualisys_rig(only_markers)


def test_a_video_recorded_below_the_sensor_resolution(tmp_path: Path) -> None:
    """``video_resolution="720p"`` of a 1920 x 1088 sensor grid: the pixels scaled by 720/1080
    about the image's corner; "1080p" (the grid's own) and "N/A" leave them."""
    c = rig()[0]
    c = Camera(c.K, c.R, c.t, c.dist, (1920, 1088), "1")
    for res, s in (("720p", 720 / 1080), ("1080p", 1.0), ("N/A", 1.0)):
        elem = qualisys_camera(c, "1", attrs=f' video_resolution="{res}"')
        (got,) = read_qualisys_rig(write_qualisys(tmp_path / "v.qca.txt", [elem]))
        A = torch.tensor([[s, 0, s / 2 - 0.5], [0, s, s / 2 - 0.5], [0, 0, 1]], dtype=F64)
        torch.testing.assert_close(got.K, A @ c.K)
        assert got.image_size == (round(1920 * s), round(1088 * s))
        torch.testing.assert_close(got.R, c.R) and torch.testing.assert_close(got.t, c.t)
    elem = qualisys_camera(c, "1", attrs=' video_resolution="HD"')
    with pytest.raises(FormatError, match=r"v\.qca\.txt:5: camera '1': 'video_resolution' must"):
        read_qualisys_rig(write_qualisys(tmp_path / "v.qca.txt", [elem]))


def test_a_turned_camera_is_read_as_exported_with_a_warning(tmp_path: Path) -> None:
    cams = rig()[:2]
    path = write(tmp_path, cams)
    path.write_text(path.read_text().replace('viewrotation="0"', 'viewrotation="90"', 1))
    with pytest.warns(UserWarning, match=r"camera\(s\) 26580 \(90 deg\) have a viewrotation"):
        assert_same_cameras(read_qualisys_rig(path), cams)


def line_in_camera(path: Path, serial: str, pattern: str) -> int:
    """The first line matching ``pattern`` after the start of camera ``serial``."""
    lines = path.read_text().splitlines()
    first = next(i for i, s in enumerate(lines) if f'serial="{serial}"' in s)
    return next(n for n, s in enumerate(lines, 1) if n > first and re.search(pattern, s))


def test_malformed_attributes_name_file_line_serial_and_attribute(tmp_path: Path) -> None:
    """Attributes one per line (as some exports have them) are found at their own line; a
    missing one at the line its tag ends on."""
    cams = rig()[:2]
    good = [qualisys_camera(c, c.name, one_per_line=True) for c in cams]
    path = tmp_path / "cal.qca.txt"
    serial = cams[1].name
    for old, new, where, message in [
        ('focalLengthV="', 'focalLengthV="x', r"\bfocalLengthV=", "<intrinsic> 'focalLengthV' "
         "must be a number, got 'x"),
        ('r23="', 'r23="nan" r23_was="', r"\br23=", "<transform> 'r23' is not finite ('nan"),
        ('focalLengthU="', 'focalLengthU="-', r"\bfocalLengthU=", "<intrinsic> 'focalLengthU' "
         "must be positive, got '-"),
        ('centerPointU="', 'centerPointX="', r"tangentalDistortion2=", "<intrinsic> has no "
         "'centerPointU'"),
    ]:  # fmt: skip
        write_qualisys(path, [good[0], good[1].replace(old, new, 1)])
        n = line_in_camera(path, serial, where)
        with pytest.raises(FormatError) as e:
            read_qualisys_rig(path)
        assert str(e.value).startswith(f"{path}:{n}: camera '{serial}': {message}"), str(e.value)


def negated(camera: str, names: tuple[str, ...]) -> str:
    def flip(m: re.Match) -> str:
        return f'{m.group(1)}="{-float(m.group(2))!r}"'

    return re.sub(rf'\b({"|".join(names)})="([^"]*)"', flip, camera)


def test_a_transform_that_is_no_rotation(tmp_path: Path) -> None:
    """A reflection (QTM's y axis negated) and a matrix scaled by 2: errors at the transform's
    line, naming the camera and the attributes."""
    cam = qualisys_camera(rig()[0], "9")
    reflection = negated(cam, ("r21", "r22", "r23"))
    scaled = re.sub(r'\b(r\d\d)="([^"]*)"', lambda m: f'{m[1]}="{2 * float(m[2])!r}"', cam)
    for bad, what in ((reflection, "determinant -1"), (scaled, "|R R^T - I| = 3")):
        path = write_qualisys(tmp_path / "cal.qca.txt", [bad])
        with pytest.raises(FormatError) as e:
            read_qualisys_rig(path)
        assert str(e.value).startswith(
            f"{path}:10: camera '9': <transform> 'r11'..'r33' not a rotation"
        )
        assert what in str(e.value)


def test_not_a_qualisys_calibration(tmp_path: Path) -> None:
    bad = tmp_path / "cal.qca.txt"
    bad.write_text("<calibration>\n<cameras>\n<camera serial='1'>\n</cameras>\n")
    with pytest.raises(FormatError, match=r"cal\.qca\.txt:4:3: invalid XML: mismatched tag"):
        read_qualisys_rig(bad)
    other = tmp_path / "settings.xml"
    other.write_text("<settings><cameras/></settings>")
    assert not is_qualisys_calibration(other)
    with pytest.raises(FormatError, match=r"settings\.xml:1: root <settings> holds no <calib"):
        read_qualisys_rig(other)
    empty = tmp_path / "empty.qca.txt"
    empty.write_text('<?xml version="1.0"?>\n<calibration><cameras></cameras></calibration>\n')
    with pytest.raises(FormatError, match=r"empty\.qca\.txt:2: no <cameras><camera> element"):
        read_qualisys_rig(empty)
    with pytest.raises(FormatError, match=r"missing\.qca\.txt: no such file"):
        read_qualisys_rig(tmp_path / "missing.qca.txt")


def test_a_file_in_pixels_is_no_qtm_export(tmp_path: Path) -> None:
    """Theia3D's calibration files take QTM's layout but count pixels (and hold the transform
    the other way round): refused, where dividing by 64 would make a 23-pixel focal length."""
    path = write(tmp_path, rig())
    text = path.read_text()

    def in_pixels(m: re.Match) -> str:
        return f'{m.group(1)}="{float(m.group(2)) / 64!r}"'

    keys = "sensorMaxU|sensorMaxV|focalLengthU|focalLengthV|centerPointU|centerPointV"
    path.write_text(re.sub(rf'({keys})="([^"]+)"', in_pixels, text))
    with pytest.raises(
        FormatError,
        match=r"cal\.qca\.txt:\d+: camera '\w+': the sensor spans "
        r"1919\.98 units .*pixels, not QTM's subpixels .*Theia3D",
    ):
        read_qualisys_rig(path)


def test_told_by_name_or_content_and_mm_by_its_format(tmp_path: Path) -> None:
    cams = rig()
    renamed = write(tmp_path, cams, name="calibration_export.xml")
    assert is_qualisys_calibration(renamed) and is_qualisys_calibration(tmp_path / "x.qca.txt")
    assert_same_cameras(read_rig(renamed), cams)
    assert_same_cameras(read_rig(renamed, units="mm"), cams)
    with pytest.raises(ValueError, match="a Qualisys calibration holds mm by its format"):
        read_rig(renamed, units="m")


def test_the_real_demo_export_reads_as_pose2sim_converted_it(pose2sim_demo: Path) -> None:
    """The Pose2Sim demo's own QTM export against Pose2Sim's conversion of it: the same cameras
    but for the distortion, which Pose2Sim divides by 64 and this reader does not."""
    ours = read_rig(pose2sim_demo / "calibration" / "Calib.qca.txt", "auto")
    theirs = read_rig(pose2sim_demo / "calibration" / "Calib_qualisys.toml", "auto")
    assert len(ours) == len(theirs) == 4
    for a, b in zip(ours, theirs, strict=True):
        assert torch.allclose(a.K.double(), b.K.double(), atol=1e-9)
        assert torch.allclose(a.R.double(), b.R.double(), atol=1e-12)
        assert torch.allclose(a.t.double(), b.t.double(), atol=1e-9)
        assert torch.allclose(a.dist.double()[:4], 64 * b.dist.double()[:4], rtol=1e-6)
