"""AlphaPose results (``alphapose-results.json``, its default COCO-style output) -> one camera's
:class:`~fusepose.io.people.PeopleFrames`.

The file is one JSON list with an entry per detected person::

    [{"image_id": "000042.jpg", "category_id": 1, "keypoints": [x1, y1, c1, x2, ...],
      "score": 2.91, "box": [x, y, w, h], "idx": [0]}, ...]

``image_id`` names the frame (its last number; an integer id as it is), ``keypoints`` holds
``K`` triples in the model's order: COCO-17, HALPE-26 or COCO-WholeBody 133 (``--layout auto``
tells them apart by count). Entries of one image are its people; images without a detection are
absent (the frame, if another camera has it, counts as nobody seen). AlphaPose's per-image
OpenPose-style output (``--format open``) is read as OpenPose.

Hand-written: AlphaPose ships no reader of its own results; this is one JSON list.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError
from fusepose.io.people import PeopleFrames
from fusepose.io.text import read_json

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def looks_like_alphapose(head: str) -> bool:
    """Whether the start of a JSON file (a few kB are enough) is AlphaPose results: a list whose
    first entry has an ``image_id`` (MMPose's lists have ``frame_id``/``instances``). Read this
    way, a large results file is parsed once, by its reader."""
    text = head.lstrip("\ufeff \t\r\n")
    if not text.startswith("["):
        return False
    first = text.split("}", 1)[0]
    return '"image_id"' in first and '"instances"' not in first


def _frame(image_id: object, path: Path, i: int) -> int:
    if isinstance(image_id, int) and not isinstance(image_id, bool):
        return image_id
    m = _LAST_NUMBER.search(Path(str(image_id)).stem)
    if m is None:
        raise FormatError(f"{path}:1: entry [{i}]: no frame number in image_id {image_id!r}")
    return int(m.group(1))


def read_alphapose(path: str | PathLike[str]) -> PeopleFrames:
    """One camera's AlphaPose results file (module docstring); errors name the entry."""
    path = Path(path)
    data = read_json(path, "AlphaPose results file")
    if not isinstance(data, list):
        raise FormatError(f"{path}:1: expected AlphaPose's list of detections")
    by_frame: dict[int, list[torch.Tensor]] = {}
    count = None
    for i, entry in enumerate(data):
        if not isinstance(entry, dict) or "keypoints" not in entry or "image_id" not in entry:
            raise FormatError(f"{path}:1: entry [{i}] has no 'image_id' and 'keypoints'")
        values = entry["keypoints"]
        if (
            not isinstance(values, list)
            or len(values) % 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        ):
            raise FormatError(f"{path}:1: entry [{i}]: 'keypoints' must be x, y, score triples")
        if count is not None and len(values) // 3 != count:
            raise FormatError(
                f"{path}:1: entry [{i}] has {len(values) // 3} keypoints, the others {count}"
            )
        count = len(values) // 3
        k = torch.tensor(values, dtype=torch.float64).reshape(-1, 3)
        by_frame.setdefault(_frame(entry["image_id"], path, i), []).append(k)
    frames = sorted(by_frame)
    people = [torch.stack(by_frame[n]) for n in frames]
    return PeopleFrames(frames, people, None, str(path))
