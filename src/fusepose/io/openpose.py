"""OpenPose JSON: one ``*_keypoints.json`` file -> ``(P, K, 3)`` (x, y, confidence) per person.

Undetected keypoints are ``(0, 0, 0)`` as OpenPose writes them; ``NaN`` and ``Infinity`` (which
Python's ``json`` writes) are read as they are and treated as missing by the capture pipeline.
Every version's layout is read: ``pose_keypoints_2d`` (1.1 and later, beside ``person_id``,
``part_candidates``, the face and hand arrays, all ignored) and ``pose_keypoints`` (the files of
the versions before, ``"version": 0.1`` to ``1.0``). A person whose body array is empty is no
person (OpenPose run with its face or hand detector only writes that for everyone: an error,
since fusepose needs the body). Malformed files raise :class:`~fusepose.io.errors.FormatError`
naming the file and the line.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError, read_frame_files
from fusepose.io.text import read_text

#: OpenPose BODY_25B keypoint order (the experimental model Pose2Sim uses).
BODY_25B = (
    "Nose",
    "LEye",
    "REye",
    "LEar",
    "REar",
    "LShoulder",
    "RShoulder",
    "LElbow",
    "RElbow",
    "LWrist",
    "RWrist",
    "LHip",
    "RHip",
    "LKnee",
    "RKnee",
    "LAnkle",
    "RAnkle",
    "Neck",
    "Head",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
)

#: OpenPose's COCO model (``--model_pose COCO``), 18 keypoints; AlphaPose's ``--format open`` and
#: ``--format cmu`` write its COCO-17 detections in this order, ``Neck`` the shoulder midpoint.
#: OpenPose's MPI model (``--model_pose MPI``, 15 keypoints written; trained on MPII): ``Head``
#: is the head top, ``Neck`` the upper neck under it, ``Chest`` the thorax.
MPI_15 = (
    "Head", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
    "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "Chest",
)  # fmt: skip
COCO_18 = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
    "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
)  # fmt: skip


def _body(person: object, key: str) -> object:
    """``person[key]``, or the key without ``_2d`` that OpenPose wrote before version 1.1."""
    if not isinstance(person, dict):
        return None
    if key not in person and key.endswith("_2d"):
        return person.get(key.removesuffix("_2d"))
    return person.get(key)


#: The value types of a number in parsed JSON (``bool``, a subclass of ``int``, is not one).
_NUMBERS = frozenset((int, float))


def read_openpose_json(
    path: str | PathLike[str], key: str = "pose_keypoints_2d", dtype: torch.dtype = torch.float64
) -> torch.Tensor:
    """``(P, K, 3)`` keypoints (x px, y px, confidence) of the ``P`` people in one OpenPose file."""
    path = path if isinstance(path, Path) else Path(path)  # once per frame file: not parsed again
    try:
        data = json.loads(read_text(path, "OpenPose JSON file"))
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}:{e.lineno}: not valid JSON: {e.msg}") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise FormatError(f"{path}:1: no 'people' list")
    rows = []
    for i, person in enumerate(people):
        values = _body(person, key)
        if not isinstance(values, list) or len(values) % 3:
            raise FormatError(f"{path}:1: person {i} '{key}' must be a list of x, y, c triples")
        if not values:  # no body of this person (face or hands only)
            continue
        bad = None
        if not set(map(type, values)) <= _NUMBERS:  # json gives int and float for numbers
            bad = next(k for k, v in enumerate(values) if type(v) not in _NUMBERS)
        if bad is not None:
            raise FormatError(
                f"{path}:1: person {i} '{key}' value {bad} (keypoint {bad // 3}) "
                f"is {json.dumps(values[bad])}, not a number"
            )
        rows.append(torch.tensor(values, dtype=dtype).reshape(-1, 3))
    if not rows and people:
        raise FormatError(
            f"{path}:1: every person's '{key}' is empty: no body keypoints (OpenPose run with "
            "--body 0, face or hands only?); fusepose needs the body"
        )
    if not rows:
        return torch.zeros(0, 0, 3, dtype=dtype)
    if len({r.shape[0] for r in rows}) != 1:
        raise FormatError(f"{path}:1: people have different numbers of keypoints")
    return torch.stack(rows)


def read_openpose_files(
    paths: Sequence[str | PathLike[str]], key: str = "pose_keypoints_2d"
) -> tuple[list[torch.Tensor], list[str]]:
    """Each file's ``(P, K, 3)`` keypoints (:func:`read_openpose_json`), in order, an unreadable
    one as nobody seen and its error in the second list
    (:func:`~fusepose.io.errors.read_frame_files`)."""
    return read_frame_files(
        paths, lambda p: read_openpose_json(p, key), lambda: torch.zeros(0, 0, 3).double()
    )
