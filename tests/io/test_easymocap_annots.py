"""EasyMocap's per-image annotation files: people per frame, errors naming the file, recognised by
--format auto; a broken file is a frame nobody was seen in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fusepose.capture.sources import detect_format
from fusepose.io.easymocap import read_easymocap_annots
from fusepose.io.errors import FormatError


def annot(x: float, pid: int, k: int = 25) -> dict:
    kp = [[x + j, 40.0 + j, 0.7] for j in range(k)]
    return {"bbox": [0, 0, 10, 10, 0.9], "personID": pid, "keypoints": kp, "isKeyframe": False}


def write(folder: Path, frame: int, people: list[dict]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / f"{frame:06d}.json"
    data = {"filename": f"images/01/{frame:06d}.jpg", "height": 1080, "width": 1920}
    p.write_text(json.dumps({**data, "annots": people, "isKeyframe": False}))
    return p


def test_people_per_frame_and_a_broken_file(tmp_path: Path) -> None:
    cam = tmp_path / "annots" / "01"
    write(cam, 0, [annot(1.0, 0), annot(500.0, 1)])
    write(cam, 1, [])
    write(cam, 2, [annot(3.0, 0)])
    assert detect_format(cam) == "easymocap" and detect_format(tmp_path / "annots") == "easymocap"
    v = read_easymocap_annots(cam)
    assert v.frames == [0, 1, 2] and v.num_keypoints == 25
    assert v.people[0].shape == (2, 25, 3) and v.people[1].shape[0] == 0
    assert float(v.people[2][0, 24, 1]) == 64.0
    bad = write(cam, 3, [annot(1.0, 0)])
    bad.write_text(bad.read_text()[:30])
    with pytest.warns(UserWarning, match=r"000003\.json:1:\d+: invalid JSON"):
        assert read_easymocap_annots(cam).people[3].shape[0] == 0


def test_malformed_keypoints_name_the_file(tmp_path: Path) -> None:
    cam = tmp_path / "01"
    p = write(cam, 0, [{**annot(1.0, 0), "keypoints": [[1, 2]] * 25}])
    write(cam, 1, [annot(1.0, 0)])
    write(cam, 2, [annot(2.0, 0)])
    with pytest.warns(UserWarning, match=r"000000\.json:1: annots\[0\]\.keypoints must be K rows"):
        read_easymocap_annots(cam)  # one of three: a frame nobody was seen in
    q = write(cam, 2, [{**annot(1.0, 0), "keypoints": [[1, 2, 3]] * 24}, annot(2.0, 1)])
    with pytest.raises(FormatError, match=r"000000\.json:1: annots\[0\]"):  # two of three
        read_easymocap_annots(cam)
    p.unlink()
    with pytest.warns(UserWarning, match=rf"{q.name}:1: annots have different keypoint counts"):
        read_easymocap_annots(cam)
