"""OpenPose JSON: one ``*_keypoints.json`` file -> ``(P, K, 3)`` (x, y, confidence) per person.

Undetected keypoints are ``(0, 0, 0)`` as OpenPose writes them. Malformed files raise
:class:`~fusepose.io.errors.FormatError` naming the file and the line.
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError

#: OpenPose BODY_25B keypoint order (the experimental model Pose2Sim uses).
BODY_25B = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck", "Head", "LBigToe",
    "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)


def read_openpose_json(path: str | PathLike[str], key: str = "pose_keypoints_2d",
                       dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(P, K, 3)`` keypoints (x px, y px, confidence) of the ``P`` people in one OpenPose file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}:{e.lineno}: not valid JSON: {e.msg}") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise FormatError(f"{path}:1: no 'people' list")
    rows = []
    for i, person in enumerate(people):
        values = person.get(key) if isinstance(person, dict) else None
        if not isinstance(values, list) or len(values) % 3:
            raise FormatError(f"{path}:1: person {i} '{key}' must be a list of x, y, c triples")
        rows.append(torch.tensor(values, dtype=dtype).reshape(-1, 3))
    if not rows:
        return torch.zeros(0, 0, 3, dtype=dtype)
    if len({r.shape[0] for r in rows}) != 1:
        raise FormatError(f"{path}:1: people have different numbers of keypoints")
    return torch.stack(rows)
