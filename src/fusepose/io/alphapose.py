"""AlphaPose results -> one camera's :class:`~fusepose.io.people.PeopleFrames`.

Its default output (``alphapose-results.json``, COCO-style) is one JSON list with an entry per
detected person::

    [{"image_id": "000042.jpg", "category_id": 1, "keypoints": [x1, y1, c1, x2, ...],
      "score": 2.91, "box": [x, y, w, h], "idx": [0]}, ...]

``image_id`` names the frame (its last number; an integer id as it is), ``keypoints`` holds
``K`` triples in the model's order: COCO-17, HALPE-26, COCO-WholeBody 133 or Halpe 136
(``--layout auto`` tells them apart by count). Entries of one image are its people; images
without a detection are absent (the frame, if another camera has it, counts as nobody seen).

``--format cmu`` writes instead one object keyed by image name, ``{"000042.jpg": {"version":
"AlphaPose v0.3", "bodies": [{"joints": [x1, y1, c1, ...]}, ...]}, ...}``, and the same per image
in ``sep-json/`` (``000042.json``, one file a frame: give the folder; AlphaPose's output folder
itself stands for its ``alphapose-results.json``); ``--format open`` the same
with ``people[].pose_keypoints_2d`` (its ``sep-json/`` folder is read as OpenPose). Both hold 18
keypoints in OpenPose's COCO order (:data:`fusepose.io.openpose.COCO_18`, ``Neck`` the shoulder
midpoint), taken from a COCO-17 model.

Hand-written: AlphaPose ships no reader of its own results; this is one JSON list or object.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError, read_frame_files, warn_unreadable
from fusepose.io.people import PeopleFrames, numbered_files
from fusepose.io.text import read_json

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")
#: The start of a ``--format cmu``/``open`` results object: its first image's ``version``.
_BY_IMAGE = re.compile(r'^\{\s*"[^"]*"\s*:\s*\{\s*"version"\s*:\s*"AlphaPose')
#: The results file AlphaPose writes into its output folder.
RESULTS_FILE = "alphapose-results.json"
#: The per-person list and keypoint key of an image's object, by ``--format``.
_FORMS = (("bodies", "joints"), ("people", "pose_keypoints_2d"))


def looks_like_alphapose(head: str) -> bool:
    """Whether the start of a JSON file (a few kB are enough) is AlphaPose results: a list whose
    first entry has an ``image_id`` (MMPose's lists have ``frame_id``/``instances``), or the
    object of ``--format cmu``/``open`` (its first image's ``version`` names AlphaPose). Read
    this way, a large results file is parsed once, by its reader."""
    text = head.lstrip("\ufeff \t\r\n")
    if _BY_IMAGE.match(text):
        return True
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


def _triples(values: object, path: Path, where: str) -> torch.Tensor:
    """A flat ``[x1, y1, c1, ...]`` list -> ``(K, 3)``."""
    if (
        not isinstance(values, list)
        or len(values) % 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    ):
        raise FormatError(f"{path}:1: {where} must be x, y, score triples")
    return torch.tensor(values, dtype=torch.float64).reshape(-1, 3)


def _stack(rows: list[torch.Tensor], path: Path, where: str) -> torch.Tensor:
    if len({r.shape[0] for r in rows}) > 1:
        raise FormatError(f"{path}:1: {where}: people have different keypoint counts")
    return torch.stack(rows) if rows else torch.zeros(0, 0, 3, dtype=torch.float64)


def is_alphapose_image(data: object) -> bool:
    """Whether parsed JSON is one image's object of ``--format cmu`` (``bodies``)."""
    return isinstance(data, dict) and isinstance(data.get("bodies"), list)


def _image(data: object, path: Path, at: str = "") -> torch.Tensor:
    """One image's ``{"bodies": [{"joints"}]}`` (or ``people``/``pose_keypoints_2d``) ->
    ``(P, K, 3)``; ``at`` is the JSON path of the object in its file."""
    for people, key in _FORMS:
        if isinstance(data, dict) and isinstance(data.get(people), list):
            rows = []
            for i, person in enumerate(data[people]):
                values = person.get(key) if isinstance(person, dict) else None
                rows.append(_triples(values, path, f"{at}{people}[{i}].{key}"))
            return _stack(rows, path, f"{at}{people}")
    raise FormatError(f"{path}:1: {at or 'the file'} has no 'bodies' list (AlphaPose --format cmu)")


def _is_by_image(data: object) -> bool:
    """Whether parsed JSON is the results object of ``--format cmu``/``open`` (image objects)."""
    return (
        isinstance(data, dict)
        and bool(data)
        and all(isinstance(v, dict) for v in data.values())
        and any(isinstance(v.get(p), list) for v in data.values() for p, _ in _FORMS)
    )


def _by_image(data: dict, path: Path) -> PeopleFrames:
    """The results object of ``--format cmu``/``open``: ``{image name: image object}``."""
    by_frame: dict[int, torch.Tensor] = {}
    for i, (name, image) in enumerate(data.items()):
        n = _frame(name, path, i)
        if n in by_frame:
            raise FormatError(f"{path}:1: image {name!r}: frame {n} appears twice")
        by_frame[n] = _image(image, path, f"[{name!r}].")
    counts = {p.shape[1] for p in by_frame.values() if p.shape[0]}
    if len(counts) > 1:
        raise FormatError(f"{path}:1: images have different keypoint counts {sorted(counts)}")
    frames = sorted(by_frame)
    return PeopleFrames(frames, [by_frame[n] for n in frames], None, str(path))


class _ResultsInFolder(ValueError):
    """Not a broken frame: a whole results file among per-image files (never tolerated)."""


def _image_file(path: Path) -> torch.Tensor:
    data = read_json(path, "AlphaPose --format cmu image file")
    if isinstance(data, list) or _is_by_image(data):
        raise _ResultsInFolder(
            f"{path}:1: AlphaPose results of several images in a folder of one file per image; "
            "give the file itself"
        )
    if not is_alphapose_image(data):
        raise FormatError(f"{path}:1: no 'bodies' list: not an AlphaPose --format cmu image file")
    return _image(data, path)


def read_alphapose(path: str | PathLike[str]) -> PeopleFrames:
    """One camera's AlphaPose results (module docstring): the results file of any ``--format``
    (or the output folder holding it), or ``--format cmu``'s ``sep-json`` folder of one file a
    frame; errors name the entry."""
    path = Path(path)
    if path.is_dir() and (path / RESULTS_FILE).is_file():
        return read_alphapose(path / RESULTS_FILE)
    if path.is_dir():
        files = numbered_files(path)
        people, unreadable = read_frame_files(
            list(files.values()), _image_file, lambda: torch.zeros(0, 0, 3).double()
        )
        warn_unreadable(path, unreadable)
        return PeopleFrames(list(files), people, None, str(path))
    data = read_json(path, "AlphaPose results file")
    if _is_by_image(data):
        return _by_image(data, path)
    if not isinstance(data, list):
        raise FormatError(
            f"{path}:1: expected AlphaPose's list of detections (or --format cmu's object of "
            "images)"
        )
    by_frame: dict[int, list[torch.Tensor]] = {}
    count = None
    for i, entry in enumerate(data):
        if not isinstance(entry, dict) or "keypoints" not in entry or "image_id" not in entry:
            raise FormatError(f"{path}:1: entry [{i}] has no 'image_id' and 'keypoints'")
        k = _triples(entry["keypoints"], path, f"entry [{i}]: 'keypoints'")
        if count is not None and len(k) != count:
            raise FormatError(f"{path}:1: entry [{i}] has {len(k)} keypoints, the others {count}")
        count = len(k)
        by_frame.setdefault(_frame(entry["image_id"], path, i), []).append(k)
    frames = sorted(by_frame)
    people = [torch.stack(by_frame[n]) for n in frames]
    return PeopleFrames(frames, people, None, str(path))
