"""MMPose/RTMPose JSON and DeepLabCut CSV readers: every layout they write, errors naming the
file, the line and the field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fusepose.capture.sources import detect_format, read_views
from fusepose.io.deeplabcut import canonical_names, read_deeplabcut_csv
from fusepose.io.errors import FormatError
from fusepose.io.mmpose import COCO_17, HALPE_26, layout_for, read_mmpose
from fusepose.io.people import read_openpose_people


def instance(k: int, shift: float) -> dict:
    return {
        "keypoints": [[shift + i, 2.0 * i] for i in range(k)],
        "keypoint_scores": [0.5 + 0.01 * i for i in range(k)],
        "bbox": [[0, 0, 1, 1]],
    }


def test_mmpose_video_file_with_meta_info(tmp_path: Path) -> None:
    data = {
        "meta_info": {
            "dataset_name": "coco",
            "keypoint_id2name": {
                str(i): n for i, n in enumerate(["nose", "left_eye", "right_eye"])
            },
        },
        "instance_info": [
            {"frame_id": 1, "instances": [instance(3, 0.0), instance(3, 50.0)]},
            {"frame_id": 2, "instances": []},
            {"frame_id": 4, "instances": [instance(3, 10.0)]},
        ],
    }
    path = tmp_path / "cam1.json"
    path.write_text(json.dumps(data))
    v = read_mmpose(path)
    assert v.frames == [1, 2, 4] and v.keypoints == ("nose", "left_eye", "right_eye")
    assert [p.shape for p in v.people] == [(2, 3, 3), (0, 0, 3), (1, 3, 3)]
    assert v.people[0][1, 2].tolist() == [52.0, 4.0, 0.52]
    # the inferencer's video output: the list of frames alone
    path.write_text(json.dumps(data["instance_info"]))
    assert read_mmpose(path).frames == [1, 2, 4] and read_mmpose(path).keypoints is None


def test_mmpose_per_image_folder(tmp_path: Path) -> None:
    folder = tmp_path / "cam2"
    folder.mkdir()
    for n in (7, 8):
        (folder / f"frame_{n:06d}.json").write_text(json.dumps([instance(26, n)]))
    v = read_mmpose(folder)
    assert v.frames == [7, 8] and v.num_keypoints == 26 and layout_for(26) == HALPE_26
    assert float(v.people[1][0, 0, 0]) == 8.0
    assert layout_for(17) == COCO_17 and len(layout_for(133)) == 23
    with pytest.raises(ValueError, match="match no known MMPose set"):
        layout_for(18)
    for n in (9, 10):
        (folder / f"frame_{n:06d}.json").write_text(json.dumps([instance(26, n)]))
    (folder / "frame_000009.json").write_text('[{"keypoints": [[1, 2]')  # cut short
    with pytest.warns(UserWarning, match=r"1 detection file\(s\).*frame_000009\.json:1:\d+"):
        v = read_mmpose(folder)
    assert v.frames == [7, 8, 9, 10] and v.people[2].shape[0] == 0  # nobody seen in frame 9
    assert float(v.people[3][0, 0, 0]) == 10.0
    (folder / "frame_000010.json").write_text(json.dumps([{"frame_id": 0, "instances": []}]))
    with pytest.raises(ValueError, match=r"frame_000010\.json:1: a video's predictions"):
        read_mmpose(folder)  # the wrong kind of file is no broken frame


def test_mmpose_pred_out_dir_of_a_video(tmp_path: Path) -> None:
    """``inferencer_demo.py video.mp4 --pred-out-dir preds`` writes ``preds/video.json`` alone:
    the folder stands for it (its name has no frame number to read)."""
    preds = tmp_path / "preds"
    preds.mkdir()
    frames = [{"frame_id": n, "instances": [instance(17, 3.0 * n)]} for n in range(3)]
    (preds / "video.json").write_text(json.dumps(frames))
    (preds / "vis").mkdir()
    v = read_mmpose(preds)
    assert v.frames == [0, 1, 2] and v.source.endswith("video.json")
    assert float(v.people[2][0, 0, 0]) == 6.0
    (preds / "other.json").write_text(json.dumps(frames))
    with pytest.raises(FormatError, match=r"other\.json:1: no frame number"):
        read_mmpose(preds)  # two files: a folder of per-image files, each needing a number


def test_mmpose_image_predictions_file_and_folder(tmp_path: Path) -> None:
    """``topdown_demo_with_mmdet.py --save-predictions`` of an image: ``instance_info`` is the
    image's list of instances (not of frames); one file per image in a folder is a camera."""
    image = {"meta_info": {"dataset_name": "coco"}, "instance_info": [instance(17, 5.0)]}
    one = tmp_path / "results_000012.json"
    one.write_text(json.dumps(image))
    v = read_mmpose(one)
    assert v.frames == [12] and v.people[0].shape == (1, 17, 3)
    assert v.people[0][0, 3].tolist() == [8.0, 6.0, 0.53]
    folder = tmp_path / "cam1"
    folder.mkdir()
    for n in range(3):
        shifted = {**image, "instance_info": [instance(17, 10.0 * n)] if n != 1 else []}
        (folder / f"results_img{n:04d}.json").write_text(json.dumps(shifted))
    v = read_mmpose(folder)
    assert v.frames == [0, 1, 2] and [p.shape[0] for p in v.people] == [1, 0, 1]
    assert float(v.people[2][0, 0, 0]) == 20.0
    bad = {**image, "instance_info": [{"bbox": [[0, 0, 1, 1]]}]}
    one.write_text(json.dumps(bad))
    no_keypoints = r"results_000012\.json:1: instance_info\[0\] has no 'keypoints'"
    with pytest.raises(FormatError, match=no_keypoints):
        read_mmpose(one)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            '{"instance_info": [\n{"frame_id": 0,\n "instances": [}]}',
            r"a\.json:3:\d+: invalid JSON",
        ),
        (
            '{"instance_info": [{"frame_id": 0, "instances": [{"bbox": []}]}]}',
            r"a\.json:1: \[0\]\.instances\[0\] has no 'keypoints'",
        ),
        (
            '{"instance_info": [{"frame_id": 0, "instances": [{"keypoints": [[1, 2]], '
            '"keypoint_scores": [1, 2]}]}]}',
            r"\[0\]\.instances\[0\]\.keypoints must be K x",
        ),
        (
            '{"instance_info": [{"frame_id": 3, "instances": []}, '
            '{"frame_id": 3, "instances": []}]}',
            r"frame entry \[1\]: frame_id 3 must be an integer above",
        ),
        ('{"people": []}', r"a\.json:1: not MMPose predictions"),
    ],
)
def test_mmpose_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "a.json"
    path.write_text(text)
    with pytest.raises(FormatError, match=message):
        read_mmpose(path)


def test_deeplabcut_single_and_multi_animal(tmp_path: Path) -> None:
    path = tmp_path / "camA_DLC.csv"
    path.write_text(
        "scorer,DLC,DLC,DLC,DLC,DLC,DLC\n"
        "bodyparts,left_knee,left_knee,left_knee,Nose,Nose,Nose\n"
        "coords,x,y,likelihood,x,y,likelihood\n"
        "0,10.5,20.5,0.9,30,40,0.8\n"
        "1,,,,31,41,0.7\n"
    )
    v = read_deeplabcut_csv(path)
    assert v.frames == [0, 1] and v.keypoints == ("left_knee", "Nose")
    assert v.people[0].tolist() == [[[10.5, 20.5, 0.9], [30.0, 40.0, 0.8]]]
    assert v.people[1][0, 0, 2] == 0.0 and v.people[1][0, 1].tolist() == [31.0, 41.0, 0.7]
    assert canonical_names(v.keypoints) == ("LKnee", "Nose")
    assert canonical_names(["r_shoulder", "RightWrist", "LHip", "tail"]) == (
        "RShoulder",
        "RWrist",
        "LHip",
        "tail",
    )
    multi = tmp_path / "multi.csv"
    multi.write_text(
        "scorer,S,S,S,S,S,S\n"
        "individuals,a,a,a,b,b,b\n"
        "bodyparts,nose,nose,nose,nose,nose,nose\n"
        "coords,x,y,likelihood,x,y,likelihood\n"
        "labeled-data/v1/img003.png,1,2,0.9,5,6,0.8\n"
        "labeled-data/v1/img004.png,1,2,0.9,NaN,NaN,NaN\n"
    )
    m = read_deeplabcut_csv(multi)
    assert m.frames == [3, 4] and [p.shape[0] for p in m.people] == [2, 1]
    assert read_deeplabcut_csv(multi, individual="b").people[0].tolist() == [[[5.0, 6.0, 0.8]]]
    labelled = tmp_path / "CollectedData.csv"  # newer labelled data: 3 index columns, no scores
    labelled.write_text(
        "scorer,,,me,me\nbodyparts,,,nose,nose\ncoords,,,x,y\nlabeled-data,v1,img0012.png,7,8\n"
    )
    assert read_deeplabcut_csv(labelled).people[0].tolist() == [[[7.0, 8.0, 1.0]]]
    assert read_deeplabcut_csv(labelled).frames == [12]


def test_deeplabcut_unique_parts_h5_and_missing_files(tmp_path: Path) -> None:
    """A multi-animal file's ``single`` individual (the unique body parts) is no person; an
    ``.h5`` file or a missing CSV is one error naming the file (the h5 one saying how to get
    the CSV)."""
    multi = tmp_path / "ma.csv"
    multi.write_text(
        "scorer,S,S,S,S,S,S,S,S,S\n"
        "individuals,ind1,ind1,ind1,ind2,ind2,ind2,single,single,single\n"
        "bodyparts,nose,nose,nose,nose,nose,nose,ball,ball,ball\n"
        "coords,x,y,likelihood,x,y,likelihood,x,y,likelihood\n"
        "0,1,2,0.9,5,6,0.8,40,41,0.99\n"
        "1,,,,7,8,0.7,42,43,0.99\n"
    )
    v = read_deeplabcut_csv(multi)
    assert v.keypoints == ("nose",) and [p.shape for p in v.people] == [(2, 1, 3), (1, 1, 3)]
    assert v.people[1].tolist() == [[[7.0, 8.0, 0.7]]]
    ball = read_deeplabcut_csv(multi, individual="single")
    assert ball.keypoints == ("nose", "ball") and ball.people[0][0, 1].tolist() == [40, 41, 0.99]
    h5 = tmp_path / "camA_DLC_resnet50.h5"
    h5.write_bytes(b"\x89HDF\r\n\x1a\n")
    assert detect_format(h5) == "deeplabcut"
    with pytest.raises(FormatError, match=r"DLC_resnet50\.h5: not a readable HDF5 file"):
        read_views([h5])
    with pytest.raises(FormatError, match=r"nope\.csv: no such file"):
        read_deeplabcut_csv(tmp_path / "nope.csv")
    halpe = [n.lower() for n in HALPE_26[:17]] + ["head", "neck", "hip"]
    assert canonical_names(halpe)[17:] == ("Head", "Neck", "Hip")  # MMPose's HALPE-26 names


@pytest.mark.parametrize(
    "text, message",
    [
        ("bodyparts,a,a\ncoords,x,y\n0,1,2\n", r"x\.csv:1:1: expected the header row 'scorer'"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,z\n0,1,2\n", r"x\.csv:3:3: coords must be x, y"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1,oops\n", r"x\.csv:4:3: y of 'a' is not a num"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n0,1\n", r"x\.csv:4: 2 columns, the header has 3"),
        ("scorer,s,s\nbodyparts,a,a\ncoords,x,y\n2,1,1\n1,1,1\n", r"x\.csv:5:1: frame 1 after"),
    ],
)
def test_deeplabcut_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "x.csv"
    path.write_text(text)
    with pytest.raises(FormatError, match=message):
        read_deeplabcut_csv(path)


def test_openpose_people_keep_everyone(tmp_path: Path) -> None:
    folder = tmp_path / "cam1"
    folder.mkdir()
    person = [1.0, 2.0, 0.9, 0.0, 5.0, 0.8]  # the second keypoint has x = 0: missing
    (folder / "cam01.0003.json").write_text(
        json.dumps({"people": [{"pose_keypoints_2d": person}, {"pose_keypoints_2d": person}]})
    )
    v = read_openpose_people(folder)
    assert v.frames == [3] and v.people[0].shape == (2, 2, 3)
    assert v.people[0][:, 1, 2].tolist() == [0.0, 0.0] and v.people[0][0, 0, 2] == 0.9
