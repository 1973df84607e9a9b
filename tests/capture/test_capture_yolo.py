"""Ultralytics YOLO pose labels fused as they are: one ``labels/`` folder holding every camera's
video (or one folder a camera), COCO-17 by count, the normalised coordinates made pixels by the
rig's image sizes; a rig without them is an error saying so."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
from synthetic_capture import FPS, SKEL, keypoints_3d, make_capture
from typer.testing import CliRunner

from fusepose.capture.keypoints import LAYOUTS
from fusepose.cli import app
from fusepose.io.rigs import read_toml_rig


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    root = tmp_path_factory.mktemp("yolo")
    (root / "c").mkdir()
    made = make_capture(root / "c")
    return root / "c", read_toml_rig(root / "c" / "rig.toml"), made["truth"]


def write_labels(
    folder: Path, cams, truth: torch.Tensor, per_camera: bool, visibility: bool = True
) -> list[Path]:
    """The capture as YOLO's ``save_txt`` writes a predict over each camera's video
    (``cam1.mp4``...): ``cam1_<frame>.txt``, frames from 1, normalised, a file only where
    someone was seen, ``save_conf`` on; keypoints ``x y`` only for a model trained without
    visibility (``visibility=False``)."""
    pts = keypoints_3d(truth, LAYOUTS["coco17"])
    g = torch.Generator().manual_seed(9)
    out = []
    for v, cam in enumerate(cams):
        W, H = cam.image_size
        where = folder / f"cam{v + 1}" / "labels" if per_camera else folder / "labels"
        where.mkdir(parents=True, exist_ok=True)
        uv = cam.project(pts) + torch.randn(*pts.shape[:2], 2, generator=g).double()
        for f in range(truth.shape[0]):
            if v == 1 and f == 4:
                continue  # nobody in camera 2's frame 5: no file
            xy = uv[f] / torch.tensor([W, H]).double()
            vis = torch.full((17, 1), 0.95).double()
            kp = torch.cat([xy, vis], -1)
            if f == 6:
                kp[9] = torch.tensor([0.0, 0.0, 0.2])  # the left wrist under 0.5: 0 0
            if not visibility:
                kp = kp[:, :2]
            values = [0, 0.5, 0.5, 0.3, 0.8, *kp.flatten().tolist(), 0.91]
            line = ("%g " * len(values)).rstrip() % tuple(values)
            (where / f"cam{v + 1}_{f + 1}.txt").write_text(line + "\n")
        out.append(where)
    return sorted(set(out))


def _fuse(root: Path, sources, out: Path):
    args = ["fuse", str(root / "rig.toml"), *map(str, sources), "--fps", str(FPS)]
    return CliRunner().invoke(app, [*args, "--method", "none", "--out", str(out)])


def _triangulated(out: Path, T: int) -> torch.Tensor:
    """The triangulated CSV's joints by frame: its frame numbers are the files' (from 1)."""
    got = torch.full((T, SKEL.num_joints, 3), torch.nan, dtype=torch.float64)
    for line in (out / "capture_triangulated.csv").read_text().splitlines()[2:]:
        f, joint, *xyz = line.split(",")
        got[int(f) - 1, SKEL.index(joint)] = torch.tensor([float(x or "nan") for x in xyz]).double()
    return got


@pytest.mark.parametrize("per_camera, visibility", [(False, True), (True, True), (False, False)])
def test_yolo_labels_fuse_as_pixels(
    capture, tmp_path: Path, per_camera: bool, visibility: bool
) -> None:
    root, cams, truth = capture
    sources = write_labels(tmp_path, cams, truth, per_camera, visibility)
    run = _fuse(root, sources, tmp_path / "out")
    assert run.exit_code == 0, run.output
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["layout"] == "coco17"
    # cam1_<frame>.txt ~ the rig's cam1; each camera's own labels/ folder: by reprojection
    by = "reprojection" if per_camera else "names"
    assert report["camera_order"] == f"verified by {by}"
    got = _triangulated(tmp_path / "out", truth.shape[0])
    err = (got - truth).norm(dim=-1)
    limbs = [SKEL.index(j) for j in ("lelb", "rwri", "lkne", "rank")]
    assert float(err[:, limbs].nanmedian()) < 10.0  # mm: normalised coordinates made pixels


def test_a_rig_without_image_sizes_is_an_error(capture, tmp_path: Path) -> None:
    root, cams, truth = capture
    (sources,) = (write_labels(tmp_path, cams, truth, False),)
    rig = tmp_path / "nosize"
    rig.mkdir()
    text = (root / "rig.toml").read_text()
    (rig / "rig.toml").write_text(re.sub(r"size = \[[^\]]*\]", "size = [ 0, 0]", text))
    run = _fuse(rig, sources, tmp_path / "out")
    assert run.exit_code == 2, run.output
    assert "normalised by the image size" in run.output and "'size'" in run.output
