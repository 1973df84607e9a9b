"""FreeMoCap's 2D array of every camera: one view per camera, NaN as missing, a Holistic array cut
to BlazePose's body, and a file that is no such array named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.io.errors import FormatError
from fusepose.io.freemocap import BLAZEPOSE_33, read_freemocap_npy

NAME = "mediapipe_2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy"


def test_a_holistic_array_is_one_view_per_camera_of_the_body(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    data = rng.uniform(0, 1000, (3, 5, 553, 3))  # x, y and MediaPipe's depth
    data[1, 2] = np.nan  # camera 1 saw nobody at frame 2
    data[0, 3, 11, :2] = np.nan  # camera 0 lost the left shoulder at frame 3
    data[2, 4, 40:] = np.nan  # a hand lost: not the body's
    np.save(tmp_path / NAME, data)
    views = read_freemocap_npy(tmp_path / NAME)
    assert len(views) == 3 and all(v.frames == [0, 1, 2, 3, 4] for v in views)
    assert views[0].keypoints == BLAZEPOSE_33 and views[0].num_keypoints == 33
    assert views[1].people[2].shape == (0, 33, 3)  # nobody, not a person of NaNs
    p = views[0].people[3]
    assert p.shape == (1, 33, 3) and float(p[0, 11, 2]) == 0.0 and float(p[0, 12, 2]) == 1.0
    assert torch.equal(views[2].people[0][0, :, :2], torch.from_numpy(data[2, 0, :33, :2]))
    assert float(views[2].people[4][0, :, 2].min()) == 1.0  # the depth column is no confidence
    assert views[1].source.endswith(f"{NAME} camera 1")


def test_another_trackers_array_keeps_its_points(tmp_path: Path) -> None:
    data = np.full((2, 4, 17, 2), 300.0, dtype=np.float32)  # YOLO's COCO-17, x and y only
    path = tmp_path / "yolo_2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy"
    np.save(path, data)
    views = read_freemocap_npy(path)
    assert views[1].keypoints is None and views[1].num_keypoints == 17
    assert views[1].people[0].dtype == torch.float64


@pytest.mark.parametrize(
    "content, message",
    [
        (np.zeros((4, 17, 2)), r"shape \(cameras, frames, points, 2 or 3\), this one \(4, 17, 2\)"),
        (np.zeros((2, 4, 17, 4)), r"this one \(2, 4, 17, 4\)"),
        (np.array([[[["a", "b"]]]]), "holds <U1, not pixel coordinates"),
        (np.array([None, 1], dtype=object), "not a NumPy .npy array of numbers"),
        (b"x,y\n1,2\n", "not a NumPy .npy array of numbers"),
    ],
)
def test_what_is_no_freemocap_array_names_the_file(tmp_path: Path, content, message: str) -> None:
    path = tmp_path / NAME
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        np.save(path, content, allow_pickle=True)
    with pytest.raises(FormatError, match=rf"{NAME}:1: .*{message}"):
        read_freemocap_npy(path)
    with pytest.raises(FormatError, match="no such file"):
        read_freemocap_npy(tmp_path / "absent.npy")
