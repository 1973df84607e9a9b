"""Keypoint layouts -> skeletons on hand-made arrays; OpenPose folders with gaps and two people."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from fusepose.capture.keypoints import (
    BODY_25,
    COCO_17,
    keypoint_map,
    map_keypoints,
    read_openpose_folders,
)
from fusepose.io.errors import FormatError
from fusepose.io.openpose import BODY_25B
from fusepose.skeleton import Skeleton
from helpers import assert_close


def layout_points(layout: tuple[str, ...], seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(len(layout), 2, generator=g, dtype=torch.float64) * 1000
    conf = torch.rand(len(layout), generator=g, dtype=torch.float64) * 0.5 + 0.5
    return pts, conf


@pytest.mark.parametrize(
    "layout, names", [("body25", BODY_25), ("body25b", BODY_25B), ("coco17", COCO_17)]
)
@pytest.mark.parametrize("skeleton", ["totalcapture16", "human36m17"])
def test_every_joint_is_the_mean_of_its_named_sources(layout, names, skeleton) -> None:
    kmap = keypoint_map(layout, skeleton)
    pts, conf = layout_points(names)
    out, c = map_keypoints(pts, conf, kmap)
    skel = Skeleton.preset(skeleton)
    assert out.shape == (skel.num_joints, 2) and c.shape == (skel.num_joints,)
    at = {n: i for i, n in enumerate(names)}
    mid_hip = pts[at["MidHip"]] if "MidHip" in at else (pts[at["LHip"]] + pts[at["RHip"]]) / 2
    root = "root" if skeleton == "totalcapture16" else "Pelvis"
    assert_close(out[skel.index(root)], mid_hip, 1e-12, "root = mid-hip")
    belly = "belly" if skeleton == "totalcapture16" else "Spine"
    four = pts[[at["LHip"], at["RHip"], at["LShoulder"], at["RShoulder"]]]
    assert_close(out[skel.index(belly)], four.mean(0), 1e-12, "belly = hips and shoulders")
    assert float(c[skel.index(belly)]) == float(
        conf[[at["LHip"], at["RHip"], at["LShoulder"], at["RShoulder"]]].min()
    )
    elbow = "lelb" if skeleton == "totalcapture16" else "LElb"
    assert_close(out[skel.index(elbow)], pts[at["LElbow"]], 0.0, "left elbow one to one")
    if skeleton == "human36m17":
        head = pts[at["Head"]] if "Head" in at else (pts[at["LEar"]] + pts[at["REar"]]) / 2
        assert_close(out[skel.index("Head")], head, 1e-12, "head")


def test_product_confidence_and_batch_dims_and_3d() -> None:
    kmap = keypoint_map("coco17", "totalcapture16")
    pts = torch.randn(5, 3, 17, 3, dtype=torch.float64)  # 3D works the same as 2D
    conf = torch.rand(5, 3, 17, dtype=torch.float64) + 0.1
    out, c = map_keypoints(pts, conf, kmap, combine="product")
    assert out.shape == (5, 3, 16, 3)
    hips = [COCO_17.index("LHip"), COCO_17.index("RHip")]
    assert_close(c[..., 0], conf[..., hips].prod(-1), 1e-12, "product of the hips")
    with pytest.raises(ValueError, match="combine"):
        map_keypoints(pts, conf, kmap, combine="mean")
    with pytest.raises(ValueError, match="J_src=17"):
        map_keypoints(pts[..., :10, :], conf[..., :10], kmap)


def test_a_missing_source_makes_the_joint_missing_not_the_others() -> None:
    kmap = keypoint_map("body25b", "totalcapture16")
    pts, conf = layout_points(BODY_25B)
    conf[BODY_25B.index("LHip")] = 0.0
    pts[BODY_25B.index("RWrist")] = torch.nan
    out, c = map_keypoints(pts, conf, kmap)
    skel = Skeleton.preset("totalcapture16")
    for j in ("root", "lhip", "belly", "rwri"):
        assert torch.isnan(out[skel.index(j)]).all() and c[skel.index(j)] == 0, j
    assert torch.isfinite(out[skel.index("rhip")]).all() and c[skel.index("lelb")] > 0


def test_user_map_overrides_and_custom_layout() -> None:
    kmap = keypoint_map("body25b", "totalcapture16", map={"neck": ["LShoulder", "RShoulder"]})
    pts, conf = layout_points(BODY_25B)
    out, _ = map_keypoints(pts, conf, kmap)
    sho = pts[[BODY_25B.index("LShoulder"), BODY_25B.index("RShoulder")]].mean(0)
    assert_close(out[Skeleton.preset("totalcapture16").index("neck")], sho, 1e-12, "user neck")
    skel = Skeleton.preset("totalcapture16")
    identity = keypoint_map(skel.names, skel, map={n: n for n in skel.names})
    p = torch.randn(16, 2, dtype=torch.float64)
    assert_close(map_keypoints(p, torch.ones(16), identity)[0], p, 0.0, "identity map")
    with pytest.raises(ValueError, match="no source keypoints for joint 'root'"):
        keypoint_map(("a", "b"), skel, map={"rhip": "a"})
    with pytest.raises(ValueError, match="not in the layout"):
        keypoint_map("coco17", skel, map={"neck": "Neck"})
    with pytest.raises(ValueError, match="not a joint"):
        keypoint_map("coco17", skel, map={"pelvis": "LHip"})
    with pytest.raises(ValueError, match="unknown keypoint layout"):
        keypoint_map("body99", skel)


def write_frame(folder: Path, frame: int, people: list[list[float]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    data = {"version": 1.3, "people": [{"pose_keypoints_2d": p} for p in people]}
    (folder / f"cam.{frame:04d}.json").write_text(json.dumps(data))


def person(x: float, conf: float, J: int = 17) -> list[float]:
    return [v for j in range(J) for v in (x + j, 100.0 + j, conf)]


def test_folders_choose_a_person_and_report_missing_frames(tmp_path: Path) -> None:
    a, b = tmp_path / "cam1", tmp_path / "cam2"
    for f in range(4):
        # camera 1: a confident person at x=100 and a weaker one at x=500 that comes closer
        write_frame(a, f, [person(500.0 - 100 * f, 0.4), person(100.0 + 5 * f, 0.9)])
    for f in (0, 1, 3):  # camera 2 lacks frame 2 and sees nobody in frame 3
        write_frame(b, f, [person(300.0, 0.8)] if f != 3 else [])
    with pytest.warns(UserWarning, match="no detection"):
        det = read_openpose_folders([a, b], layout="coco17")
    assert det.points.shape == (4, 2, 17, 2) and det.confidences.shape == (4, 2, 17)
    assert det.frames.tolist() == [0, 1, 2, 3]
    assert det.missing.tolist() == [[False, False], [False, False], [False, True], [False, True]]
    assert torch.isnan(det.points[2:, 1]).all() and (det.confidences[2:, 1] == 0).all()
    assert_close(det.points[:, 0, 0, 0], torch.tensor([100.0, 105, 110, 115]), 0.0, "confident")
    assert det.num_people[:, 0].tolist() == [2, 2, 2, 2]
    tracked = read_openpose_folders([a], layout="coco17", select="track")
    assert_close(tracked.points[:, 0, 0, 0], torch.tensor([100.0, 105, 110, 115]), 0.0, "track")


def test_track_follows_the_previous_frame_not_the_confidence(tmp_path: Path) -> None:
    a = tmp_path / "cam1"
    write_frame(a, 0, [person(100.0, 0.9), person(800.0, 0.3)])
    write_frame(a, 1, [person(104.0, 0.3), person(800.0, 0.9)])  # the subject is less confident
    by_conf = read_openpose_folders([a], layout="coco17")
    track = read_openpose_folders([a], layout="coco17", select="track")
    assert float(by_conf.points[1, 0, 0, 0]) == 800.0
    assert float(track.points[1, 0, 0, 0]) == 104.0


def test_zero_coordinates_are_missing_and_bad_files_are_named(tmp_path: Path) -> None:
    a = tmp_path / "cam1"
    p = person(100.0, 0.9)
    p[0] = 0.0  # x = 0 with a confidence: an OpenPose artefact
    write_frame(a, 0, [p])
    det = read_openpose_folders([a], layout="coco17")
    assert torch.isnan(det.points[0, 0, 0]).all() and det.confidences[0, 0, 0] == 0
    assert det.confidences[0, 0, 1] == 0.9
    write_frame(a, 1, [person(1.0, 0.9, J=25)])
    with pytest.raises(FormatError, match=r"cam\.0001\.json:1: 25 keypoints"):
        read_openpose_folders([a], layout="coco17")
    with pytest.raises(ValueError, match="does not exist"):
        read_openpose_folders([tmp_path / "nope"])


def test_an_unreadable_file_is_a_missing_frame_not_a_lost_capture(tmp_path: Path) -> None:
    a, b = tmp_path / "cam1", tmp_path / "cam2"
    for f in range(4):
        write_frame(a, f, [person(100.0 + f, 0.9)])
        write_frame(b, f, [person(300.0 + f, 0.8)])
    cut = b / "cam.0002.json"
    cut.write_text(cut.read_text()[:40])  # a detector killed while writing
    unreadable = r"1 detection file\(s\) could not be read.*cam\.0002\.json:1"
    with (
        pytest.warns(UserWarning, match="no detection"),
        pytest.warns(UserWarning, match=unreadable),
    ):
        det = read_openpose_folders([a, b], layout="coco17")
    assert det.missing.tolist() == [[False, False], [False, False], [False, True], [False, False]]
    assert len(det.unreadable) == 1 and "cam.0002.json:1: not valid JSON" in det.unreadable[0]
    assert float(det.points[3, 1, 0, 0]) == 303.0  # the frames after it are read
    (b / "cam.0000.json").write_text("")
    (b / "cam.0001.json").write_text("{}")
    with pytest.raises(FormatError, match=r"cam\.0000\.json:1: not valid JSON"):  # 3 of 4: refused
        read_openpose_folders([a, b], layout="coco17")


def test_folders_of_old_openpose_and_of_face_only_files(tmp_path: Path) -> None:
    """OpenPose before 1.1 wrote ``pose_keypoints``; a run without the body (``--body 0``) gives
    every person an empty body: the error says so instead of 'nobody was detected'."""
    old, faces = tmp_path / "old", tmp_path / "faces"
    old.mkdir()
    faces.mkdir()
    for f in range(3):
        data = {"version": 1.0, "people": [{"pose_keypoints": person(10.0 * f, 0.9, J=25)}]}
        (old / f"v_{f:012d}_keypoints.json").write_text(json.dumps(data))
        face = {"pose_keypoints_2d": [], "face_keypoints_2d": person(1.0, 0.9, J=70)}
        (faces / f"v_{f:012d}_keypoints.json").write_text(json.dumps({"people": [face]}))
    det = read_openpose_folders([old], "auto", warn=False)
    assert det.layout == BODY_25B and det.points[2, 0, 1].tolist() == [21.0, 101.0]
    with pytest.raises(ValueError, match=r"nobody was detected.*000000000000_keypoints\.json:1: "):
        read_openpose_folders([faces], "auto", warn=False)
    with pytest.raises(FormatError, match=r"every person's 'pose_keypoints_2d' is empty"):
        read_openpose_folders([faces], "coco17", warn=False)
