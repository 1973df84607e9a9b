"""``layout="auto"`` (the default): the preset of the files' keypoint count, BODY_25B and BODY_25
told apart by which triangulates; an unknown count names the file and the known ones."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from synthetic_capture import FPS, SKEL, keypoints_3d, make_capture

from fusepose.capture import fuse_capture
from fusepose.capture.keypoints import LAYOUTS
from fusepose.capture.sources import fuse_people
from fusepose.io.errors import FormatError


def write_layout(root: Path, cams, truth: torch.Tensor, names, extra: int = 0) -> list[Path]:
    """One OpenPose JSON folder per camera of the poses as ``names`` keypoints, plus ``extra``
    keypoints at the end (a whole-body file's face and hands)."""
    pts = keypoints_3d(truth, names)
    g = torch.Generator().manual_seed(5)
    dirs = []
    for v, cam in enumerate(cams):
        uv = cam.project(pts) + torch.randn(*pts.shape[:2], 2, generator=g).double()
        folder = root / f"cam{v + 1}_json"
        folder.mkdir(parents=True)
        for f in range(len(truth)):
            kp = torch.cat([uv[f], torch.full((len(names), 1), 0.9).double()], -1).flatten()
            flat = kp.tolist() + [500.0, 500.0, 0.9] * extra
            data = {"people": [{"pose_keypoints_2d": flat}]}
            (folder / f"cam{v + 1:02d}.{f:04d}.json").write_text(json.dumps(data))
        dirs.append(folder)
    return dirs


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    from fusepose.io.rigs import read_toml_rig

    root = tmp_path_factory.mktemp("layouts")
    made = make_capture(root)
    return root, read_toml_rig(root / "rig.toml"), made["truth"]


@pytest.mark.parametrize(
    "name, extra",
    [
        ("body25b", 0),
        ("body25", 0),
        ("coco18", 0),  # OpenPose's COCO model; AlphaPose --format open
        ("mpi15", 0),  # OpenPose's MPI model: no nose, the head top instead
        ("coco17", 0),
        ("halpe26", 0),
        ("wholebody", 110),
        ("halpe26", 110),  # Halpe 136 (AlphaPose halpe136): its 26 body keypoints
        ("body25b", 110),  # OpenPose BODY_135: BODY_25B's 25 body keypoints
        ("blazepose", 0),  # MediaPipe Pose's 33 landmarks
        ("blazepose", 520),  # MediaPipe Holistic's 553: the body's 33
    ],
)
def test_auto_layout_reads_every_preset(capture, tmp_path: Path, name: str, extra: int) -> None:
    root, cams, truth = capture
    dirs = write_layout(tmp_path, cams, truth, LAYOUTS[name], extra)
    result = fuse_capture(root / "rig.toml", dirs, method="none", fps=FPS)
    assert result.diagnostics["layout"] == name
    assert result.diagnostics["joint_valid_fraction"] > 0.95
    err = (result.triangulated - truth).norm(dim=-1)
    limbs = [SKEL.index(j) for j in ("lelb", "rwri", "lkne", "rank")]
    assert float(err[:, limbs].nanmedian()) < 10.0  # mm: the keypoints were read by their names
    if name == "body25":  # given, a wrong preset of the same count is still an error
        with pytest.raises(ValueError, match="look like 'body25'"):
            fuse_capture(root / "rig.toml", dirs, method="none", fps=FPS, layout="body25b")


def test_unknown_keypoint_count_names_the_file(capture, tmp_path: Path) -> None:
    root, cams, truth = capture
    dirs = write_layout(tmp_path, cams, truth, LAYOUTS["coco17"], extra=3)  # 20 keypoints
    with pytest.raises(FormatError, match=r"cam01\.0000\.json:1: 20 keypoints per person match"):
        fuse_capture(root / "rig.toml", dirs, method="none", fps=FPS)
    halpe = write_layout(tmp_path / "halpe", cams, truth, LAYOUTS["halpe26"])
    with pytest.raises(FormatError, match=r"26 .* layout has 17 \(--layout halpe26, or auto\)"):
        fuse_capture(root / "rig.toml", halpe, method="none", fps=FPS, layout="coco17")


def test_alphapose_results_fuse_by_count(capture, tmp_path: Path) -> None:
    """One AlphaPose results file per camera (COCO-17), --format auto and --layout auto."""
    root, cams, truth = capture
    pts = keypoints_3d(truth, LAYOUTS["coco17"])
    g = torch.Generator().manual_seed(6)
    files = []
    for v, cam in enumerate(cams):
        uv = cam.project(pts) + torch.randn(*pts.shape[:2], 2, generator=g).double()
        entries = []
        for f in range(len(truth)):
            kp = torch.cat([uv[f], torch.full((17, 1), 0.9).double()], -1).flatten().tolist()
            entries.append({"image_id": f"{f:06d}.jpg", "category_id": 1, "keypoints": kp})
        files.append(tmp_path / f"cam{v + 1}" / "alphapose-results.json")
        files[-1].parent.mkdir()
        files[-1].write_text(json.dumps(entries))
    (result,) = fuse_people(root / "rig.toml", files, method="none", fps=FPS).values()
    assert result.diagnostics["layout"] == "coco17"
    err = (result.triangulated - truth).norm(dim=-1)
    limbs = [SKEL.index(j) for j in ("lelb", "rwri", "lkne", "rank")]
    assert float(err[:, limbs].nanmedian()) < 10.0


def test_alphapose_format_cmu_fuses_as_coco18(capture, tmp_path: Path) -> None:
    """AlphaPose ``--format cmu`` per camera, through ``fusepose fuse``: the results object, its
    ``sep-json`` folder and the output folder holding both, 18 keypoints in OpenPose's COCO
    order (``Neck`` the shoulders' midpoint, as AlphaPose makes it) read by count."""
    from typer.testing import CliRunner

    from fusepose.cli import app

    root, cams, truth = capture
    names = LAYOUTS["coco18"]
    pts = keypoints_3d(truth, LAYOUTS["coco17"])
    g = torch.Generator().manual_seed(7)
    objects, folders = [], []
    for v, cam in enumerate(cams):
        uv17 = cam.project(pts) + torch.randn(*pts.shape[:2], 2, generator=g).double()
        at = {n: uv17[:, i] for i, n in enumerate(LAYOUTS["coco17"])}
        at["Neck"] = (at["LShoulder"] + at["RShoulder"]) / 2
        uv = torch.stack([at[n] for n in names], 1)
        kp = torch.cat([uv, torch.full((*uv.shape[:2], 1), 0.9).double()], -1).flatten(1)
        images = {
            f"{f}.jpg": {"version": "AlphaPose v0.3", "bodies": [{"joints": kp[f].tolist()}]}
            for f in range(len(truth))
        }
        objects.append(tmp_path / f"cam{v + 1}" / "alphapose-results.json")
        folders.append(tmp_path / f"cam{v + 1}" / "sep-json")
        folders[-1].mkdir(parents=True)
        objects[-1].write_text(json.dumps(images))
        for name, image in images.items():
            (folders[-1] / name.replace(".jpg", ".json")).write_text(json.dumps(image))
    for sources in (objects, folders, [o.parent for o in objects]):
        out = tmp_path / f"out_{sources[0].name}"
        args = ["fuse", str(root / "rig.toml"), *map(str, sources), "--fps", str(FPS)]
        run = CliRunner().invoke(app, [*args, "--method", "none", "--out", str(out)])
        assert run.exit_code == 0, run.output
        lines = (out / "capture_triangulated.csv").read_text().splitlines()[2:]
        got = torch.full_like(truth, torch.nan)
        for line in lines:
            f, joint, *xyz = line.split(",")
            got[int(f), SKEL.index(joint)] = torch.tensor([float(x) for x in xyz]).double()
        err = (got - truth).norm(dim=-1)
        limbs = [SKEL.index(j) for j in ("lelb", "rwri", "lkne", "rank")]
        assert float(err[:, limbs].nanmedian()) < 10.0, sources[0].name
