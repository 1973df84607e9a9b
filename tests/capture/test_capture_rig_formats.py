"""A capture in another tool's formats triangulates exactly as through the same rig in TOML and
the same detections as OpenPose files (EasyMocap's intri.yml/extri.yml and annots)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from synthetic_capture import FPS, SKEL, make_capture

from fusepose.capture import fuse_capture
from fusepose.capture.sources import fuse_people
from fusepose.io.openpose import read_openpose_json
from fusepose.io.rigs import read_toml_rig
from rig_files import write_easymocap


def test_a_capture_through_the_easymocap_rig(tmp_path: Path) -> None:
    (tmp_path / "c").mkdir()
    root = make_capture(tmp_path / "c")["root"]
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
    (tmp_path / "c").mkdir()
    root = make_capture(tmp_path / "c")["root"]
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
