"""AlphaPose results files: people grouped by image, frames from the image ids, errors naming the
entry; recognised by --format auto."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fusepose.capture.sources import detect_format
from fusepose.io.alphapose import read_alphapose
from fusepose.io.errors import FormatError


def entry(image_id, x: float, k: int = 17) -> dict:
    kp = [v for j in range(k) for v in (x + j, 50.0 + j, 0.8)]
    return {"image_id": image_id, "category_id": 1, "keypoints": kp, "score": 2.5, "idx": [0]}


def test_people_by_image_and_frame_numbers(tmp_path: Path) -> None:
    p = tmp_path / "alphapose-results.json"
    data = [entry("000007.jpg", 1.0), entry("000007.jpg", 300.0), entry("000009.jpg", 5.0)]
    p.write_text(json.dumps(data))
    assert detect_format(p) == "alphapose"
    v = read_alphapose(p)
    assert v.frames == [7, 9] and v.num_keypoints == 17
    assert v.people[0].shape == (2, 17, 3) and float(v.people[0][1, 0, 0]) == 300.0
    assert float(v.people[1][0, 16, 1]) == 66.0
    q = tmp_path / "ids.json"
    q.write_text(json.dumps([entry(3, 1.0), entry(4, 1.0)]))  # integer ids
    assert read_alphapose(q).frames == [3, 4]


@pytest.mark.parametrize(
    "data, what",
    [
        ([entry("1.jpg", 1.0), {"image_id": "2.jpg"}], r"entry \[1\] has no 'image_id' and"),
        ([entry("1.jpg", 1.0), entry("2.jpg", 1.0, k=26)], r"entry \[1\] has 26 keypoints"),
        ([{**entry("1.jpg", 1.0), "keypoints": [1, 2]}], r"entry \[0\]: 'keypoints' must be"),
        ([entry("img.jpg", 1.0)], r"entry \[0\]: no frame number in image_id 'img.jpg'"),
    ],
)
def test_malformed_entries_are_named(tmp_path: Path, data, what) -> None:
    p = tmp_path / "a.json"
    p.write_text(json.dumps(data))
    with pytest.raises(FormatError, match=what) as e:
        read_alphapose(p)
    assert str(e.value).startswith(f"{p}:1:"), str(e.value)


def cmu_image(*xs: float, key: str = "bodies") -> dict:
    joint = "joints" if key == "bodies" else "pose_keypoints_2d"
    people = [{joint: [v for j in range(18) for v in (x + j, 50.0 + j, 0.7)]} for x in xs]
    return {"version": "AlphaPose v0.3", key: people}


@pytest.mark.parametrize("key", ["bodies", "people"])
def test_format_cmu_and_open_results_object(tmp_path: Path, key: str) -> None:
    """``--format cmu`` (``bodies[].joints``) and ``--format open`` (``people[]``) write one
    object keyed by image name, 18 keypoints a person."""
    p = tmp_path / "alphapose-results.json"
    data = {"0.jpg": cmu_image(1.0, 400.0, key=key), "2.jpg": cmu_image(7.0, key=key)}
    p.write_text(json.dumps(data))
    assert detect_format(p) == "alphapose"
    v = read_alphapose(p)
    assert v.frames == [0, 2] and v.num_keypoints == 18
    assert v.people[0].shape == (2, 18, 3) and v.people[0][1, 3].tolist() == [403.0, 53.0, 0.7]
    data["3.jpg"] = {"version": "AlphaPose v0.3", key: [{"joints": [1, 2]}]}
    p.write_text(json.dumps(data))
    with pytest.raises(FormatError, match=rf"{p}:1: \['3.jpg'\]\.{key}\[0\]\.\w+ must be x, y"):
        read_alphapose(p)


def test_format_cmu_sep_json_folder(tmp_path: Path) -> None:
    """``sep-json/``: one ``{"version", "bodies"}`` file per image; a broken one is a frame
    nobody was seen in, the wrong kind of file is named."""
    folder = tmp_path / "sep-json"
    folder.mkdir()
    for n in range(4):
        (folder / f"{n}.json").write_text(json.dumps(cmu_image(10.0 * n)))
    (folder / "2.json").write_text('{"version": "AlphaPose v0.3", "bodies": [{"joi')
    assert detect_format(folder) == "alphapose"
    with pytest.warns(UserWarning, match=r"1 detection file\(s\).*2\.json:1:\d+: invalid JSON"):
        v = read_alphapose(folder)
    assert v.frames == [0, 1, 2, 3] and [p.shape[0] for p in v.people] == [1, 1, 0, 1]
    assert float(v.people[3][0, 0, 0]) == 30.0
    for n in range(4):
        (folder / f"{n}.json").write_text(json.dumps({"people": []}))
    with pytest.raises(FormatError, match=r"0\.json:1: no 'bodies' list"):
        read_alphapose(folder)


def test_the_output_folder_stands_for_its_results_file(tmp_path: Path) -> None:
    """AlphaPose's ``--outdir`` holds ``alphapose-results.json`` (and ``vis/``, ``sep-json/``):
    given the folder, the file is read; a results file among per-image files is named."""
    out = tmp_path / "alphapose_cam1"
    (out / "vis").mkdir(parents=True)
    (out / "alphapose-results.json").write_text(json.dumps([entry("5.jpg", 1.0)]))
    assert detect_format(out) == "alphapose"
    assert read_alphapose(out).frames == [5]
    images = tmp_path / "sep-json"
    images.mkdir()
    (images / "0.json").write_text(json.dumps(cmu_image(1.0)))
    (images / "1.json").write_text(json.dumps({"1.jpg": cmu_image(1.0)}))
    with pytest.raises(ValueError, match=r"1\.json:1: AlphaPose results of several images"):
        read_alphapose(images)


def test_a_directory_named_json_first_in_a_folder_is_not_its_format(tmp_path: Path) -> None:
    """``--format auto`` looks at the first JSON *file*: a sub-folder named ``0.json`` sorted
    before it neither hides the format nor raises a bare IsADirectoryError."""
    folder = tmp_path / "sep-json"
    (folder / "0.json").mkdir(parents=True)
    (folder / "1.json").write_text(json.dumps(cmu_image(1.0)))
    assert detect_format(folder) == "alphapose"
