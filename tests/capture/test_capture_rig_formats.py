"""A capture in another tool's formats triangulates exactly as through the same rig in TOML and
the same detections as OpenPose files (EasyMocap's intri.yml/extri.yml and annots; Anipose's and
Pose2Sim's calibration TOMLs, whose translations are in mm and metres; Caliscope's
camera_array.toml in metres and a Qualisys .qca.txt in mm and subpixels, each with a camera the
reader leaves out)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic_capture import FPS, SKEL, capture_root
from typer.testing import CliRunner

from fusepose.capture import fuse_capture
from fusepose.capture.sources import fuse_people
from fusepose.cli import app
from fusepose.io.openpose import read_openpose_json
from fusepose.io.rigs import read_toml_rig
from rig_files import (
    qualisys_camera,
    write_anipose_toml,
    write_caliscope_array,
    write_easymocap,
    write_pose2sim_toml,
    write_qualisys,
)


def test_a_capture_through_the_easymocap_rig(tmp_path: Path) -> None:
    root = capture_root(tmp_path)
    folder = write_easymocap(tmp_path / "calib", read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    with pytest.warns(UserWarning):
        got = fuse_capture(folder, dirs, **kw)
    assert got.diagnostics["camera_order"].startswith(
        "verified"
    )  # '01' ~ cam1_json: by reprojection
    both = ref.valid
    assert float((got.triangulated[both] - ref.triangulated[both]).abs().max()) < 1e-6


def test_an_easymocap_capture_rig_and_annotations(tmp_path: Path) -> None:
    """EasyMocap's layout: ``intri.yml``/``extri.yml`` and ``annots/<camera>/<frame>.json`` with
    the cameras named ``01``...; fused (person 0) as the OpenPose files through the TOML rig."""
    root = capture_root(tmp_path)
    folder = write_easymocap(tmp_path / "calib", read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    for v, d in enumerate(dirs):  # the same detections as EasyMocap annotation files
        cam = tmp_path / "annots" / f"{v + 1:02d}"
        cam.mkdir(parents=True)
        for f in sorted(d.glob("*.json")):
            people = read_openpose_json(f)
            annots = [{"personID": i, "keypoints": p.tolist()} for i, p in enumerate(people)]
            (cam / f"{f.stem.split('.')[-1]}.json").write_text(json.dumps({"annots": annots}))
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    got = fuse_people(folder, [tmp_path / "annots"], person=0, **kw)[0]
    assert got.diagnostics["camera_order"] == "verified by names"  # 01 ~ annots/01
    both = ref.valid & got.valid
    assert int(both.sum()) >= int(ref.valid.sum()) - 1
    assert float((got.triangulated[both] - ref.triangulated[both]).abs().max()) < 1e-6


@pytest.mark.parametrize("writer", [write_anipose_toml, write_pose2sim_toml])
def test_a_capture_through_anipose_and_pose2sim_calibrations(tmp_path: Path, writer) -> None:
    """``fusepose fuse`` on the rig as Anipose (mm) and Pose2Sim (metres) write it: the same
    poses in mm as through fusepose's own TOML. Anipose's mm were read as metres: every
    triangulated point came out 1000 times too far from the origin, with no error."""
    root = capture_root(tmp_path)
    rig = writer(tmp_path / "calibration.toml", read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    out = tmp_path / "out"
    args = ["fuse", str(rig), *map(str, dirs), "--fps", str(FPS), "--method", "none"]
    run = CliRunner().invoke(app, [*args, "--layout", ",".join(SKEL.names), "--out", str(out)])
    assert run.exit_code == 0, run.output
    got = np.load(out / "capture.npz")
    both = ref.valid.numpy() & got["valid"]
    assert both.sum() == int(ref.valid.sum())
    diff = np.abs(got["triangulated"][both] - ref.triangulated.numpy()[both]).max()
    assert diff < 1e-6, diff


def test_the_rig_unit_given_on_the_command_line(tmp_path: Path) -> None:
    """``--rig-units``: an Anipose rig read as mm by its span gives the same poses when told mm,
    the poses 1000 times farther out when told metres (the unit is what the user says), and the
    resolved value is written back into ``fuse.toml``; an unknown unit is a one-line error."""
    import tomllib

    root = capture_root(tmp_path)
    rig = write_anipose_toml(tmp_path / "calibration.toml", read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    base = ["fuse", str(rig), *map(str, dirs), "--fps", str(FPS), "--method", "none"]
    base += ["--layout", ",".join(SKEL.names)]
    poses = {}
    for units in ("auto", "mm"):
        out = tmp_path / units
        run = CliRunner().invoke(app, [*base, "--rig-units", units, "--out", str(out)])
        assert run.exit_code == 0, run.output
        poses[units] = np.load(out / "capture.npz")["triangulated"]
        written = tomllib.loads((out / "fuse.toml").read_text())
        assert written["rig_units"] == units
    np.testing.assert_array_equal(poses["auto"], poses["mm"])
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        metres = fuse_capture(rig, dirs, rig_units="m", **kw)
    ratio = np.nanmedian(
        np.linalg.norm(metres.triangulated.numpy(), axis=-1) / np.linalg.norm(poses["mm"], axis=-1)
    )
    assert 990 < ratio < 1010
    run = CliRunner().invoke(app, [*base, "--rig-units", "cm", "--out", str(tmp_path / "cm")])
    assert run.exit_code == 2 and "rig units must be 'auto', 'm' or 'mm'" in run.output


def caliscope_rig(path: Path, cams) -> Path:
    """The rig as Caliscope's camera_array.toml, with a fifth camera not calibrated yet."""
    return write_caliscope_array(path, [*cams, cams[0]], uncalibrated={4: "missing"})


def qualisys_rig(path: Path, cams) -> Path:
    """The rig as a QTM export: a marker camera first, the video cameras' fields of view off the
    sensor's corner."""
    elems = [qualisys_camera(cams[0], "300", model="Oqus 300+")]
    elems += [qualisys_camera(c, f"2658{i}", (8 * i, 4 * i)) for i, c in enumerate(cams)]
    return write_qualisys(path, elems)


@pytest.mark.parametrize(
    ("writer", "name", "left_out"),
    [(caliscope_rig, "camera_array.toml", "cam_4"), (qualisys_rig, "cal.qca.txt", "300 (model")],
)
def test_a_capture_through_caliscope_and_qualisys_calibrations(
    tmp_path: Path, writer, name: str, left_out: str
) -> None:
    """``fusepose fuse`` on the rig as Caliscope and QTM write it: the poses of fusepose's own
    TOML rig, the camera the reader leaves out named in the warning shown."""
    root = capture_root(tmp_path)
    rig = writer(tmp_path / name, read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    with pytest.warns(UserWarning) as caught:
        got_api = fuse_capture(rig, dirs, **kw)
    assert any("left out of the rig" in str(w.message) and left_out in str(w.message)
               for w in caught)  # fmt: skip
    both = ref.valid & got_api.valid
    assert int(both.sum()) == int(ref.valid.sum())
    assert float((got_api.triangulated[both] - ref.triangulated[both]).abs().max()) < 1e-6
    out = tmp_path / "out"
    args = ["fuse", str(rig), *map(str, dirs), "--fps", str(FPS), "--method", "none"]
    run = CliRunner().invoke(app, [*args, "--layout", ",".join(SKEL.names), "--out", str(out)])
    assert run.exit_code == 0, run.output
    got = np.load(out / "capture.npz")
    both = ref.valid.numpy() & got["valid"]
    assert both.sum() == int(ref.valid.sum())
    diff = np.abs(got["triangulated"][both] - ref.triangulated.numpy()[both]).max()
    assert diff < 1e-6, diff


def test_a_capture_through_a_vicon_calibration(tmp_path: Path) -> None:
    """Noise-free detections made by Vicon's lens (its own formula, inverted step by step), fused
    through the ``.xcp`` (an optical camera in it left out): the poses within a fraction of a mm
    of the truth, several times closer than the same rig read without its lens."""
    from synthetic_capture import make_capture

    from fusepose.geometry.cameras import Camera
    from rig_files import optical_vicon_camera, vicon_camera, vicon_project, write_vicon

    (tmp_path / "c").mkdir()
    truth = make_capture(tmp_path / "c")["truth"]
    pinholes = [
        Camera(c.K, c.R, c.t, image_size=c.image_size, name=c.name)
        for c in read_toml_rig(tmp_path / "c" / "rig.toml")
    ]
    lenses = [(960.0 + 4 * i, 540.0 - 3 * i, -8e-8, 1e-14, 0.0) for i in range(len(pinholes))]
    elems = [optical_vicon_camera("2200001")]
    elems += [
        vicon_camera(c, f"210734{i}", lens)
        for i, (c, lens) in enumerate(zip(pinholes, lenses, strict=True))
    ]
    rig = write_vicon(tmp_path / "Calibration.xcp", elems)
    dirs = []
    for v, (cam, lens) in enumerate(zip(pinholes, lenses, strict=True)):
        uv = vicon_project(cam, truth, lens)
        dirs.append(tmp_path / "pose" / f"cam{v + 1}_json")
        dirs[-1].mkdir(parents=True)
        for f in range(truth.shape[0]):
            kp = torch.cat([uv[f], torch.full((SKEL.num_joints, 1), 0.9).double()], -1)
            data = {"people": [{"pose_keypoints_2d": kp.flatten().tolist()}]}
            (dirs[-1] / f"cam{v + 1:02d}.{f:04d}.json").write_text(json.dumps(data))
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning, match="1 Vicon camera"):
        got = fuse_capture(rig, dirs, **kw)
    err = (got.triangulated - truth).norm(dim=-1)
    plain = write_vicon(
        tmp_path / "plain.xcp", [vicon_camera(c, f"{i}") for i, c in enumerate(pinholes)]
    )
    without = (fuse_capture(plain, dirs, **kw).triangulated - truth).norm(dim=-1)
    print(f"Vicon lens: {float(err.nanmedian()):.3f} mm median from the truth, read without it "
          f"{float(without.nanmedian()):.2f} mm")  # fmt: skip
    assert float(err.nanmedian()) < 0.1 and float(without.nanmedian()) > 10 * float(err.nanmedian())


def test_a_capture_through_opencap_calibrations(tmp_path: Path) -> None:
    """OpenCap's pickles hold a world whose up is a board axis (the board stands upright): the
    same capture in such a world, fused with that axis as the world's up, triangulates as
    through the TOML rig."""
    from fusepose.capture.world_up import rotate_cameras
    from rig_files import write_opencap

    root = capture_root(tmp_path)
    cams = read_toml_rig(root / "rig.toml")
    upright = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]).double()
    folder = write_opencap(tmp_path / "Videos", rotate_cameras(cams, upright))  # z up -> y up
    dirs = sorted((root / "pose").iterdir())
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    with pytest.warns(UserWarning):
        got = fuse_capture(folder, dirs, world_up="y", **kw)
    both = ref.valid
    assert float((got.triangulated[both] - ref.triangulated[both]).abs().max()) < 1e-6
