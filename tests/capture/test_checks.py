"""Each silent wrong result of a capture turned into an error or a warning (synthetic capture)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from synthetic_capture import FPS, SKEL, make_capture

from fusepose.capture.checks import CaptureWarning, order_from_names
from fusepose.capture.imu_files import read_imu_csv, write_imu_csv
from fusepose.capture.pipeline import fuse_capture


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    return make_capture(tmp_path_factory.mktemp("checks"))


def dirs_of(c: dict) -> list[Path]:
    return sorted((c["root"] / "pose").iterdir())


def run(c: dict, dirs=None, **kw):
    kw = {"layout": SKEL.names, "fps": FPS, "method": "none", **kw}
    with pytest.warns(UserWarning):
        return fuse_capture(c["root"] / "rig.toml", dirs or dirs_of(c), **kw)


def test_camera_order_is_checked_by_names() -> None:
    assert order_from_names(["cam01", "cam02"], ["cam1_json", "cam2_json"]) == [0, 1]
    assert order_from_names(["cam01", "cam02"], ["cam2_json", "cam1_json"]) == [1, 0]
    assert order_from_names(["left", "right"], ["a", "b"]) is None  # names say nothing


def test_swapped_cameras_are_an_error(capture) -> None:
    d = dirs_of(capture)
    with pytest.raises(ValueError, match="not in the rig's camera order.*give them as cam1_json"):
        run(capture, [d[1], d[0], d[2], d[3]])


def test_swapped_unnamed_cameras_are_caught_by_reprojection(capture, tmp_path: Path) -> None:
    # folders and files renamed so that names say nothing: the reprojection decides
    anon = []
    for v, d in enumerate(dirs_of(capture)):
        new = tmp_path / f"view_{'abcd'[v]}"
        new.mkdir()
        for f in d.glob("*.json"):
            shutil.copy(f, new / f"frame{f.name.split('.')[1]}.json")
        anon.append(new)
    r = run(capture, anon)
    assert r.diagnostics["camera_order"] == "verified by reprojection"
    with pytest.raises(ValueError, match=r"reprojection .* order view_a view_b view_c view_d"):
        run(capture, [anon[1], anon[0], anon[2], anon[3]])


def test_normalised_coordinates_are_named_not_left_to_fail_triangulation(
    capture, tmp_path: Path
) -> None:
    """OpenPose ``--keypoint_scale 3`` writes x, y in [0, 1]: without the check every bone
    'was never triangulated'; through one person's folders and through the several-person path
    (``fusepose fuse --person all``) the error names the cameras and the option."""
    import json

    from typer.testing import CliRunner

    from fusepose.capture.checks import check_pixel_coordinates
    from fusepose.cli import app

    scaled = []
    for d in dirs_of(capture):
        new = tmp_path / d.name
        new.mkdir()
        for f in d.glob("*.json"):
            data = json.loads(f.read_text())
            for person in data["people"]:
                k = person["pose_keypoints_2d"]
                k[0::3] = [x / 1920.0 for x in k[0::3]]
                k[1::3] = [y / 1080.0 for y in k[1::3]]
            (new / f.name).write_text(json.dumps(data))
        scaled.append(new)
    with pytest.raises(ValueError, match=r"cam1_json \(\d+ keypoints\).* --keypoint_scale 3"):
        run(capture, scaled)
    rig = str(capture["root"] / "rig.toml")
    args = ["fuse", rig, *map(str, scaled), "--layout", ",".join(SKEL.names), "--fps", str(FPS)]
    out = CliRunner().invoke(app, [*args, "--method", "none", "--person", "all"])
    assert out.exit_code == 2 and "lies within [-1, 1]" in out.output, out.output
    pixels = torch.tensor([[[500.0, 0.5, 0.9]] * 20])
    check_pixel_coordinates(["cam"], [pixels])  # one coordinate over 1: pixels
    centred = torch.tensor([[[-0.5, 0.9, 0.9]] * 20])
    with pytest.raises(ValueError, match=r"in cam \(20 keypoints\)"):  # --keypoint_scale 4
        check_pixel_coordinates(["cam"], [centred])
    check_pixel_coordinates(["cam"], [centred[:, :9]])  # too few to say


def test_few_triangulated_joints_warn(capture) -> None:
    r = run(capture)
    assert r.diagnostics["joint_valid_fraction"] > 0.9 and "warnings" not in r.diagnostics
    lengths = SKEL.default_bone_lengths(torch.float64)
    r = run(capture, min_confidence=0.95, bone_lengths=lengths)  # every detection is at 0.9
    assert r.diagnostics["joint_valid_fraction"] == 0.0
    assert any("joints were triangulated" in w for w in r.diagnostics["warnings"])


def test_body25_on_body25b_names_the_layout() -> None:
    from fusepose.capture.checks import suggest_layout

    with pytest.raises(ValueError, match="look like 'body25b' .*--layout body25b"):
        suggest_layout("body25", 0.3, {"body25": lambda: 0.3, "body25b": lambda: 0.99})
    suggest_layout("body25b", 0.99, {"body25": lambda: 0.3})  # fine: nothing raised


def test_fps_is_required_unless_frame_times_are_given(capture) -> None:
    with pytest.raises(ValueError, match="fps is required"):
        run(capture, fps=None)
    times = torch.arange(40, dtype=torch.float64) / FPS
    r = run(capture, fps=None, frame_times=times)
    assert r.diagnostics["fps"] == pytest.approx(FPS)


def imu_run(c: dict, **kw):
    root = c["root"]
    with pytest.warns(UserWarning) as got:
        r = fuse_capture(
            root / "rig.toml",
            dirs_of(c),
            kw.pop("imu", root / "imu.csv"),
            root / "imu_calibration.toml",
            layout=SKEL.names,
            fps=FPS,
            **kw,
        )
    return r, [str(w.message) for w in got if issubclass(w.category, CaptureWarning)]


def test_imu_time_offset_without_overlap_warns(capture) -> None:
    r, msgs = imu_run(capture, imu_time_offset=100.0)
    assert r.diagnostics["imu_coverage"] == 0.0 and r.diagnostics["imu_time_overlap"] == 0.0
    assert any("covers 0% of the camera frames" in m for m in msgs)
    assert any("IMU readings on only 0%" in m for m in msgs)
    assert r.diagnostics["warnings"] == msgs
    r, msgs = imu_run(capture)
    assert not msgs and "warnings" not in r.diagnostics


def test_imus_replacing_most_bones_warn(capture, tmp_path: Path) -> None:
    s = read_imu_csv(capture["root"] / "imu.csv")
    q = s.quaternions.clone()
    q[..., :] = torch.tensor([0.3, 0.5, 0.1, 0.8]) / torch.tensor([0.3, 0.5, 0.1, 0.8]).norm()
    write_imu_csv(tmp_path / "imu.csv", s.times, s.bones, q)
    r, msgs = imu_run(capture, imu=tmp_path / "imu.csv")
    assert r.diagnostics["imu_replaced_fraction"] > 0.5
    assert any("the IMUs replaced" in m for m in msgs)


@pytest.mark.parametrize("factor", [1000.0, 0.001])
def test_a_rig_read_in_the_wrong_unit_warns(capture, tmp_path: Path, factor: float) -> None:
    """Every camera translation ``factor`` times too large: the triangulated subject is scaled by
    it, and its bone lengths say so (the rig declares metres, so its own unit check passes)."""
    import dataclasses

    from fusepose.io.rigs import read_toml_rig, write_toml_rig

    cams = read_toml_rig(capture["root"] / "rig.toml")
    scaled = [dataclasses.replace(c, t=c.t * factor) for c in cams]
    write_toml_rig(scaled, tmp_path / "rig.toml")
    kw = {"layout": SKEL.names, "fps": FPS, "method": "none", "max_bone_deviation": None}
    with pytest.warns(UserWarning, match=r"bones are .* times a typical adult's: the rig's"):
        r = fuse_capture(tmp_path / "rig.toml", dirs_of(capture), **kw)
    assert any("another unit" in w for w in r.diagnostics["warnings"])
    plain = run(capture)  # the true scale: no such warning
    assert not any("another unit" in w for w in plain.diagnostics.get("warnings", []))


def test_detections_of_some_cameras_are_matched_to_them_by_name(tmp_path: Path) -> None:
    """Three of the rig's four cameras' folders, by their names: fused with those cameras (a
    warning says which were left out), the poses as through a rig of those three; folders
    that do not name the cameras stay an error."""
    from fusepose.capture.sources import fuse_people
    from fusepose.io.rigs import read_toml_rig, write_toml_rig

    (tmp_path / "c").mkdir()
    root = make_capture(tmp_path / "c")["root"]
    dirs = sorted((root / "pose").iterdir())
    some = [dirs[0], dirs[2], dirs[3]]
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning, match=r"3 of the rig's 4 cameras, matched by name: cam1, cam3"):
        got = fuse_capture(root / "rig.toml", some, **kw)
    assert got.diagnostics["cameras_used"] == ["cam1", "cam3", "cam4"]
    cams = read_toml_rig(root / "rig.toml")
    write_toml_rig([cams[0], cams[2], cams[3]], tmp_path / "three.toml")
    with pytest.warns(UserWarning):
        ref = fuse_capture(tmp_path / "three.toml", some, **kw)
    both = ref.valid & got.valid
    diff = (got.triangulated[both] - ref.triangulated[both]).abs()
    assert bool(both.any()) and float(diff.max()) < 1e-6  # mm: the rig file rounds a little
    with pytest.warns(UserWarning, match="matched by name"):
        (person,) = fuse_people(root / "rig.toml", some, person=0, **kw).values()
    assert person.diagnostics["cameras_used"] == ["cam1", "cam3", "cam4"]
    unnamed = [tmp_path / f"view{i}" for i in "abc"]
    for d, src in zip(unnamed, some, strict=True):
        shutil.copytree(src, d)
        for f in d.iterdir():
            f.rename(d / f.name.replace("cam0", "shot"))
    with pytest.raises(ValueError, match="3 keypoint folders for 4 cameras"):
        fuse_capture(root / "rig.toml", unnamed, **kw)
