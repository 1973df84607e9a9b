"""Ultralytics YOLO pose labels: lines of a box and normalised keypoints, their count from the
line's length (box confidence and track id or not), a labels folder of several videos as one
camera each, and each malformed line named with its file, line and column."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.io.errors import FormatError
from fusepose.io.yolo import read_yolo_labels


def _line(kp: list[tuple[float, float, float]], extra: tuple = ()) -> str:
    values = [0, 0.5, 0.5, 0.2, 0.6, *[v for p in kp for v in p], *extra]
    return ("%g " * len(values)).rstrip() % tuple(values)


def test_lines_with_and_without_confidence_and_track_id(tmp_path: Path) -> None:
    kp = [(0.1 * k / 17 + 0.4, 0.3, 0.9) for k in range(17)]
    kp[5] = (0.0, 0.0, 0.3)  # under visibility 0.5: written at 0, 0
    (tmp_path / "walk_1.txt").write_text(_line(kp) + "\n" + _line(kp, (0.87,)) + "\n")
    (tmp_path / "walk_2.txt").write_text(_line(kp, (0.87, 4)) + "\n")
    (tmp_path / "walk_10.txt").write_text(_line(kp) + "\n")
    (view,) = read_yolo_labels(tmp_path)
    assert view.frames == [1, 2, 10] and view.normalized and view.source == str(tmp_path)
    assert [p.shape for p in view.people] == [(2, 17, 3), (1, 17, 3), (1, 17, 3)]
    p = view.people[0][1]
    assert float(p[5, 2]) == 0.0 and float(p[6, 2]) == 0.9  # the zeros are missing
    assert torch.allclose(p[:, 0], torch.tensor([k[0] for k in kp], dtype=torch.float64))


@pytest.mark.parametrize("extra", [(), (0.87,), (0.87, 4)])
def test_keypoints_without_visibility(tmp_path: Path, extra: tuple) -> None:
    """A model trained on ``kpt_shape: [17, 2]`` writes ``x y``: 39-41 numbers a line, which as
    ``x y visibility`` would be 11 keypoints; told apart by the keypoint counts known, or said."""
    kp = [(0.1 * k / 17 + 0.4, 0.3) for k in range(17)]
    kp[5] = (0.0, 0.0)  # not seen
    (tmp_path / "walk_1.txt").write_text(_line(kp, extra) + "\n")
    (tmp_path / "walk_2.txt").write_text(_line(kp) + "\n")  # no extras in another file
    views = [read_yolo_labels(tmp_path, keypoint_counts=(17, 25, 26))[0]]
    if len(extra) < 2:  # 2 extras: 17 keypoints, or 18 and none; the counts known tell
        views.append(read_yolo_labels(tmp_path, keypoint_dims=2)[0])
    for view in views:
        assert [p.shape for p in view.people] == [(1, 17, 3), (1, 17, 3)]
        p = view.people[0][0]
        assert torch.allclose(p[:, 0], torch.tensor([k[0] for k in kp], dtype=torch.float64))
        assert float(p[5, 2]) == 0.0 and bool((p[torch.arange(17) != 5, 2] == 1).all())
    if not extra:  # a count known for x y visibility wins: 39 numbers are 11 keypoints and one
        assert read_yolo_labels(tmp_path, keypoint_counts=(11,))[0].people[0].shape == (1, 11, 3)


def test_a_labels_folder_of_several_videos_is_a_camera_each(tmp_path: Path) -> None:
    kp = [(0.5, 0.5, 0.9)] * 17
    for cam in (10, 2, 1):
        for f in (1, 2):
            (tmp_path / f"cam{cam}_{f}.txt").write_text(_line(kp) + "\n")
    views = read_yolo_labels(tmp_path)
    assert [Path(v.source).name for v in views] == ["cam1", "cam2", "cam10"]
    assert all(v.frames == [1, 2] for v in views)


@pytest.mark.parametrize(
    "text, message",
    [
        ("0 0.5 0.5 0.2 0.6 0.1 x 0.9\n", r"walk_1\.txt:1:7: not a number: 'x'"),
        ("0 0.5 0.5 0.2 0.6 0.1\n", r"walk_1\.txt:1: 6 numbers; a YOLO pose line"),
        (None, r"walk_1\.txt:2: 53 numbers, not 17 keypoints of 3 numbers .*as the lines before"),
    ],
)
def test_malformed_lines_name_file_line_and_column(tmp_path: Path, text, message) -> None:
    kp = [(0.5, 0.5, 0.9)] * 17
    if text is None:
        text = _line(kp) + "\n" + _line(kp[:16]) + "\n"
    (tmp_path / "walk_1.txt").write_text(text)
    with pytest.raises(FormatError, match=message):
        read_yolo_labels(tmp_path)
    (tmp_path / "walk_1.txt").unlink()
    (tmp_path / "walk.txt").write_text(_line(kp) + "\n")
    with pytest.raises(FormatError, match=r"walk\.txt:1: no frame number"):
        read_yolo_labels(tmp_path)
