"""MMPose / RTMPose JSON predictions -> :class:`~fusepose.io.people.PeopleFrames`.

The layouts MMPose writes, all read by :func:`read_mmpose`:

- a video's predictions (``topdown_demo_with_mmdet.py --save-predictions``): an object with
  ``meta_info`` (optional; ``keypoint_id2name`` names the keypoints) and ``instance_info``, a list
  of ``{"frame_id": n, "instances": [...]}``;
- the inferencer's video output: that list of ``{"frame_id", "instances"}`` alone;
- an image's predictions (``topdown_demo_with_mmdet.py --save-predictions`` of one image,
  ``results_<image>.json``): ``meta_info`` and ``instance_info``, the list of the image's
  instances; a folder of them is one camera, one file per frame;
- the inferencer's per-image output, one file per frame in a folder: a list of instances (or an
  object with ``instances``).

In a folder, the frame number is taken from each file's name (one image's file alone: from its
name too, else frame 0).

An instance holds ``keypoints`` (``K x [x, y]``) and ``keypoint_scores`` (``K``). The keypoint
sets: COCO-17, HALPE-26 (COCO-17 then ``Head, Neck, Hip`` and the feet) and COCO-WholeBody (133:
its body part is the first 23, COCO-17 then the feet); see :data:`HALPE_26` and
:data:`COCO_WHOLEBODY_BODY` and :func:`layout_for`. Errors name the file, the JSON path of the
field and, where the parser gives one, the line.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.io.errors import FormatError, read_frame_files, warn_unreadable
from fusepose.io.people import PeopleFrames, numbered_files
from fusepose.io.text import read_json

COCO_17 = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle",
)  # fmt: skip
_FEET = ("LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
#: HALPE-26 (AlphaPose, RTMPose body8-halpe26), in Pose2Sim's names: ``Hip`` is the hip midpoint.
HALPE_26 = COCO_17 + (
    "Head", "Neck", "Hip", "LBigToe", "RBigToe", "LSmallToe", "RSmallToe", "LHeel", "RHeel",
)  # fmt: skip
#: The body part of COCO-WholeBody's 133 keypoints: COCO-17, then the six foot keypoints.
COCO_WHOLEBODY_BODY = COCO_17 + _FEET
_BY_COUNT = {17: COCO_17, 26: HALPE_26, 133: COCO_WHOLEBODY_BODY}
_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def layout_for(num_keypoints: int) -> tuple[str, ...]:
    """The body keypoint names of an MMPose model by its keypoint count (17, 26 or 133)."""
    if num_keypoints not in _BY_COUNT:
        raise ValueError(
            f"{num_keypoints} keypoints match no known MMPose set (COCO-17, "
            "HALPE-26, COCO-WholeBody 133); give the layout's names"
        )
    return _BY_COUNT[num_keypoints]


def _load(path: Path) -> Any:
    return read_json(path, "MMPose predictions file")


def _instances(items: Any, path: Path, where: str) -> torch.Tensor:
    """A list of MMPose instances -> ``(P, K, 3)``."""
    if not isinstance(items, list):
        raise FormatError(f"{path}:1: {where} must be a list of instances")
    rows = []
    for i, inst in enumerate(items):
        at = f"{where}[{i}]"
        if not isinstance(inst, dict) or "keypoints" not in inst:
            raise FormatError(f"{path}:1: {at} has no 'keypoints'")
        try:
            xy = torch.tensor(inst["keypoints"], dtype=torch.float64)
            if xy.ndim == 3 and xy.shape[0] == 1:  # [[...]] of one instance
                xy = xy[0]
            scores = inst.get("keypoint_scores", [1.0] * len(xy))
            c = torch.tensor(scores, dtype=torch.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise FormatError(f"{path}:1: {at}: keypoints must be numbers: {e}") from None
        if xy.ndim != 2 or xy.shape[1] not in (2, 3) or c.shape != (len(xy),):
            raise FormatError(
                f"{path}:1: {at}.keypoints must be K x [x, y] with K "
                f"keypoint_scores, got {tuple(xy.shape)} and {tuple(c.shape)}"
            )
        rows.append(torch.cat([xy[:, :2], c[:, None]], dim=1))
    if len({r.shape[0] for r in rows}) > 1:
        raise FormatError(f"{path}:1: {where}: instances have different keypoint counts")
    return torch.stack(rows) if rows else torch.zeros(0, 0, 3, dtype=torch.float64)


def _names(meta: Any, path: Path) -> tuple[str, ...] | None:
    names = meta.get("keypoint_id2name") if isinstance(meta, dict) else None
    if not isinstance(names, dict):
        return None
    try:
        return tuple(str(names[k]) for k in sorted(names, key=int))
    except ValueError:
        raise FormatError(f"{path}:1: meta_info.keypoint_id2name keys must be numbers") from None


def _is_image(data: Any) -> bool:
    """Whether a parsed file is one image's ``{"instance_info": [instance, ...]}``."""
    items = data.get("instance_info") if isinstance(data, dict) else None
    return (
        isinstance(items, list)
        and bool(items)
        and not any(isinstance(e, dict) and ("instances" in e or "frame_id" in e) for e in items)
    )


def _frames(entries: Any, path: Path) -> tuple[list[int], list[torch.Tensor]]:
    if not isinstance(entries, list):
        raise FormatError(f"{path}:1: instance_info must be a list of frames")
    frames, people = [], []
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or "instances" not in e:
            raise FormatError(f"{path}:1: frame entry [{i}] has no 'instances'")
        n = e.get("frame_id", i)
        if not isinstance(n, int) or (frames and n <= frames[-1]):
            raise FormatError(
                f"{path}:1: frame entry [{i}]: frame_id {n!r} must be an integer "
                "above the previous one"
            )
        frames.append(n)
        people.append(_instances(e["instances"], path, f"[{i}].instances"))
    return frames, people


class _VideoInFolder(ValueError):
    """Not a broken frame: the wrong kind of file (never tolerated as unreadable)."""


def _per_image(f: Path) -> torch.Tensor:
    data = _load(f)
    key = "instance_info" if isinstance(data, dict) and "instance_info" in data else "instances"
    items = data.get(key) if isinstance(data, dict) else data
    if (
        isinstance(items, list)
        and items
        and isinstance(items[0], dict)
        and ("frame_id" in items[0] or "instances" in items[0])
    ):
        raise _VideoInFolder(
            f"{f}:1: a video's predictions in a per-image folder; give the file itself"
        )
    return _instances(items, f, key)


def _video(data: Any, path: Path) -> PeopleFrames | None:
    """A parsed video's (or one image's) predictions file, None when it is neither."""
    if _is_image(data):
        frame = int(m.group(1)) if (m := _LAST_NUMBER.search(path.stem)) else 0
        people = [_instances(data["instance_info"], path, "instance_info")]
        return PeopleFrames([frame], people, _names(data.get("meta_info"), path), str(path))
    if isinstance(data, dict) and "instance_info" in data:
        frames, people = _frames(data["instance_info"], path)
        return PeopleFrames(frames, people, _names(data.get("meta_info"), path), str(path))
    if isinstance(data, list) and all(isinstance(e, dict) and "instances" in e for e in data):
        frames, people = _frames(data, path)
        return PeopleFrames(frames, people, None, str(path))
    return None


def read_mmpose(path: str | PathLike[str]) -> PeopleFrames:
    """One camera's MMPose predictions: a video JSON file, or a folder of per-image JSON files
    (module docstring for the layouts); a folder holding one video's file alone (the
    inferencer's ``--pred-out-dir`` of a video) stands for that file."""
    path = Path(path)
    if path.is_dir():
        found = [f for f in path.glob("*.json") if f.is_file()]
        if len(found) == 1 and (data := _load(found[0])) and _is_video_file(data):
            return _video(data, found[0])
        files = numbered_files(path)
        people, unreadable = read_frame_files(
            list(files.values()), _per_image, lambda: torch.zeros(0, 0, 3).double()
        )
        warn_unreadable(path, unreadable)
        return PeopleFrames(list(files), people, None, str(path))
    found = _video(_load(path), path)
    if found is not None:
        return found
    raise FormatError(
        f"{path}:1: not MMPose predictions: expected 'instance_info' or a list of "
        "{frame_id, instances}; a per-image file goes in a folder, one per frame"
    )


def _is_video_file(data: Any) -> bool:
    """Whether parsed JSON is a video's list of frames (alone or as ``instance_info``)."""
    frames = data.get("instance_info") if isinstance(data, dict) else data
    return (
        isinstance(frames, list)
        and bool(frames)
        and all(isinstance(e, dict) and "instances" in e for e in frames)
    )
