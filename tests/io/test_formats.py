"""OpenPose JSON, TRC and TOML-subset readers on small generated files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from fusepose.io.errors import FormatError
from fusepose.io.openpose import BODY_25B, read_openpose_json
from fusepose.io.toml import parse_toml, read_toml
from fusepose.io.trc import read_trc


def test_openpose_json(tmp_path: Path) -> None:
    people = [
        {"pose_keypoints_2d": [float(i) for i in range(75)]},
        {"pose_keypoints_2d": [0.0] * 75},
    ]
    path = tmp_path / "f_keypoints.json"
    path.write_text(json.dumps({"version": 1.3, "people": people}))
    kp = read_openpose_json(path)
    assert kp.shape == (2, 25, 3) and kp.dtype == torch.float64
    assert kp[0, 1].tolist() == [3.0, 4.0, 5.0] and (kp[1] == 0).all()
    path.write_text(json.dumps({"people": []}))
    assert read_openpose_json(path).shape == (0, 0, 3)
    assert len(BODY_25B) == 25 and BODY_25B[17] == "Neck"


def test_openpose_json_of_every_version(tmp_path: Path) -> None:
    """1.1+: ``person_id``, ``part_candidates``, empty face/hand/3D arrays beside the body; 0.1
    to 1.0: ``pose_keypoints``; a person without a body (face or hands only) is nobody."""
    body = [float(i) for i in range(75)]
    empty = {k: [] for k in ("face_keypoints_2d", "hand_left_keypoints_2d", "pose_keypoints_3d")}
    path = tmp_path / "v_000000000003_keypoints.json"
    path.write_text(
        json.dumps(
            {
                "version": 1.3,
                "people": [
                    {"person_id": [-1], "pose_keypoints_2d": body, **empty},
                    {"person_id": [-1], "pose_keypoints_2d": [], "face_keypoints_2d": [1, 2, 3]},
                ],
                "part_candidates": [{str(j): [1.0, 2.0, 0.5] for j in range(25)}],
            }
        )
    )
    kp = read_openpose_json(path)
    assert kp.shape == (1, 25, 3) and kp[0, 2].tolist() == [6.0, 7.0, 8.0]
    old = {"pose_keypoints": body, "face_keypoints": [], "hand_left_keypoints": []}
    path.write_text(json.dumps({"version": 1.0, "people": [old]}))
    assert read_openpose_json(path)[0, 24].tolist() == [72.0, 73.0, 74.0]
    face_only = {"person_id": [-1], "pose_keypoints_2d": [], "face_keypoints_2d": [1.0, 2.0, 0.5]}
    path.write_text(json.dumps({"version": 1.3, "people": [face_only]}))
    with pytest.raises(FormatError, match=r"_keypoints\.json:1: every person's .* --body 0"):
        read_openpose_json(path)


@pytest.mark.parametrize(
    "text,message",
    [
        ('{"people": [', "not valid JSON"),
        ('{"persons": []}', "people"),
        ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "triples"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, true]}]}', r"value 2 \(keypoint 0\) is true"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, 3, 4, "5", 6]}]}', r"value 4 .* \"5\", not a"),
        (
            '{"people": [{"pose_keypoints_2d": [1, 2, 3, null, 5, 6]}]}',
            r"value 3 \(keypoint 1\) is null",
        ),
    ],
)
def test_openpose_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(FormatError, match=f"bad.json:1: .*{message}"):
        read_openpose_json(path)


TRC = (
    "PathFileType\t4\t(X/Y/Z)\tdemo.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\n"
    "60\t60\t2\t2\tm\t60\n"
    "Frame#\tTime\tA\t\t\tB\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
    "1\t0.0\t1\t2\t3\t4\t5\t6\n"
    "2\t0.0166\t7\t8\t9\t\t\t\n"
)


def test_trc(tmp_path: Path) -> None:
    path = tmp_path / "m.trc"
    path.write_text(TRC)
    trc = read_trc(path)
    assert trc.names == ["A", "B"] and trc.units == "m" and trc.rate == 60.0
    assert trc.positions.shape == (2, 2, 3) and trc.positions[0, 1].tolist() == [4.0, 5.0, 6.0]
    assert torch.isnan(trc.positions[1, 1]).all()  # empty cells: a missing marker
    assert trc.frames.tolist() == [1.0, 2.0]


def test_trc_errors_name_the_line(tmp_path: Path) -> None:
    path = tmp_path / "m.trc"
    path.write_text(TRC.replace("1\t0.0\t1\t2", "1\t0.0\tx\t2"))
    with pytest.raises(FormatError, match="m.trc:6: non-numeric"):
        read_trc(path)
    path.write_text(TRC.replace("\t8\t9\t\t\t", "\t8"))
    with pytest.raises(FormatError, match="m.trc:7: expected 8 columns"):
        read_trc(path)
    path.write_text(TRC.replace("\tB\t\t", ""))
    with pytest.raises(FormatError, match="m.trc:4: 1 marker names"):
        read_trc(path)


def test_toml_subset_values() -> None:
    text = (
        'top = 1\n[a]\ns = "x \\" y" # comment\nt = \'lit\\eral\'\nb = true\n'
        "n = [ -1.5e3, +2, 3_000, inf, [ ] ]\nm = [\n  [1, 2],\n  [3, 4],\n]\n"
        '["quoted name"]\nk = false\n'
    )
    tables, lines = parse_toml(text, "x.toml")
    assert tables[""] == {"top": 1}
    assert tables["a"] == {
        "s": 'x " y',
        "t": "lit\\eral",
        "b": True,
        "n": [-1500.0, 2, 3000, float("inf"), []],
        "m": [[1, 2], [3, 4]],
    }
    assert tables["quoted name"] == {"k": False}
    assert lines["a"] == 2 and lines["a.m"] == 7 and lines["quoted name.k"] == 12


@pytest.mark.parametrize(
    "text,line,message",
    [
        ("[a]\n[a]\n", 2, "twice"),
        ('[a]\nx = "open\n', 2, "Illegal character"),
        ("[a]\nx = [1 2]\n", 2, "Unclosed array"),
        ("[a]\njust words\n", 2, "Expected '='"),
    ],
)
def test_toml_errors_name_line_and_column(text: str, line: int, message: str) -> None:
    with pytest.raises(FormatError, match=f"x.toml:{line}:[0-9]+: invalid TOML: .*{message}"):
        parse_toml(text, "x.toml")


def test_toml_is_full_toml_with_key_lines() -> None:
    tables, lines = parse_toml("[a]\nx = {y = 1}\n[a.b]\nz = 2\n", "x.toml")
    assert tables["a"] == {"x": {"y": 1}, "b": {"z": 2}}
    assert lines["a.x"] == 2 and lines["a.b"] == 3 and lines["a.b.z"] == 4


def test_read_toml_names_the_file(tmp_path) -> None:
    binary = tmp_path / "rig.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    with pytest.raises(FormatError, match="rig.toml:1: not UTF-8"):
        read_toml(binary)
    with pytest.raises(FormatError, match="missing.toml: no such file"):
        read_toml(tmp_path / "missing.toml")
    with pytest.raises(FormatError, match="is a directory"):
        read_toml(tmp_path)
    bom = tmp_path / "bom.toml"
    bom.write_bytes("\ufeff[a]\nk = 1\n".encode())
    assert read_toml(bom)[0] == {"a": {"k": 1}}
