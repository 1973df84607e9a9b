"""Ultralytics YOLO pose predictions (``save_txt=True``) -> ``PeopleFrames``, one per camera.

The format, as Ultralytics' ``Results.save_txt`` writes it: one text file per image in the run's
``labels/`` folder, ``<stem>.txt``, for a video ``<video stem>_<frame>.txt``, and a file only
where someone was detected. One line per person, numbers separated by spaces::

    class x_c y_c w h  x1 y1 v1  x2 y2 v2 ...  [box confidence] [track id]

the box and the keypoints normalised by the image's width and height (``x / W``, ``y / H``), a
keypoint under visibility 0.5 written at ``0 0`` (missing here, as OpenPose's zeros are), the box
confidence where ``save_conf=True`` and the track id where tracking. A model trained on
keypoints without visibility (``kpt_shape: [K, 2]`` in its dataset YAML) writes ``x y`` only. The
keypoint count follows from a line's length ``n``: ``(n - 5 - e) / d`` keypoints of ``d`` numbers
(3, or 2) with ``e`` (0, 1 or 2) the extras: 56, 57 or 58 numbers for the COCO-17 models, 39, 40
or 41 for a COCO-17 model without visibility. Which ``d`` a file has is the first line's: 3
unless only 2 gives one of the keypoint counts the caller knows (``keypoint_counts``: fusepose's
layouts), or as the caller says (``keypoint_dims``). The visibility is the keypoint's confidence
(1 where not written); the box confidence and the track id are not used (fusepose associates
people itself).

The coordinates are normalised: ``PeopleFrames.normalized`` says so, and
:func:`fusepose.capture.sources.read_people` multiplies them by each camera's image size from
the rig (a rig without one is an error saying so). A folder of ``.txt`` files is one camera; a
``labels/`` folder holding several videos' files (one ``predict`` over a folder of videos) stands
for each video, one camera per stem (the name before the frame number), in their numbers' order.
Written by hand: the format is a few lines of numbers and Ultralytics has no reader of its own
output apart from its whole package.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Collection
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError
from fusepose.io.people import PeopleFrames, number_order
from fusepose.io.text import is_number, read_text

_STEM_FRAME = re.compile(r"^(.*?)(\d+)$")
_BOX = 5  # class, x_c, y_c, w, h


def is_yolo_labels(folder: str | PathLike[str]) -> bool:
    """Whether ``folder`` holds YOLO ``.txt`` label files and no ``.json``."""
    folder = Path(folder)
    return (
        folder.is_dir()
        and next(folder.glob("*.txt"), None) is not None
        and next(folder.glob("*.json"), None) is None
    )


def _read_file(path: Path) -> list[list[float]]:
    rows = []
    for n, line in enumerate(read_text(path, "YOLO labels").splitlines(), start=1):
        cells = line.split()
        if not cells:
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            bad = next(i for i, c in enumerate(cells) if not is_number(c))
            raise FormatError(f"{path}:{n}:{bad + 1}: not a number: {cells[bad]!r}") from None
        if len(values) < _BOX + 2:
            raise FormatError(
                f"{path}:{n}: {len(values)} numbers; a YOLO pose line is class, box (4) and "
                "x, y[, visibility] per keypoint"
            )
        rows.append(values)
    return rows


#: A file's keypoint shape: ``(keypoints per person, numbers per keypoint)``.
Shape = tuple[int, int]


def _line_shape(n: int, known: Collection[int], dims: int | None) -> Shape | None:
    """The keypoint count and numbers per keypoint of a line of ``n`` numbers (module docstring);
    ``None`` where no split gives a keypoint."""
    splits = {
        d: [(n - _BOX - e) // d for e in (0, 1, 2) if (n - _BOX - e) % d == 0 and n - _BOX - e > 0]
        for d in ((dims,) if dims else (3, 2))
    }
    if dims is None and not any(k in known for k in splits[3]):
        two = [k for k in splits[2] if k in known]
        if two:
            return two[0], 2
    d = dims or 3
    ks = sorted(splits[d], key=lambda k: k not in known)  # x y: 18 and no extras, or 17 and 2
    return (ks[0], d) if ks else None


def _keypoints(
    path: Path,
    rows: list[list[float]],
    shape: Shape | None,
    known: Collection[int] = (),
    dims: int | None = None,
) -> tuple[torch.Tensor, Shape | None]:
    """``(P, K, 3)`` normalised ``x, y, visibility`` of a file's lines (module docstring), and the
    keypoint shape of the files so far."""
    out = []
    for n, values in enumerate(rows, start=1):
        if shape is None:
            shape = _line_shape(len(values), known, dims)
            if shape is None:
                raise FormatError(
                    f"{path}:{n}: {len(values)} numbers: no whole keypoints of {dims} numbers"
                )
        k, d = shape
        if not 0 <= len(values) - _BOX - k * d <= 2:
            raise FormatError(
                f"{path}:{n}: {len(values)} numbers, not {k} keypoints of {d} numbers (and up to 2 "
                f"extras) as the lines before"
            )
        kp = torch.ones(k, 3, dtype=torch.float64)
        kp[:, :d] = torch.tensor(values[_BOX : _BOX + d * k], dtype=torch.float64).reshape(k, d)
        zero = (kp[:, :2] == 0).all(-1)  # under visibility 0.5: written at 0, 0
        kp[:, 2] = torch.where(zero, 0.0, kp[:, 2].clamp(0.0, 1.0))
        out.append(kp)
    K = shape[0] if shape else 0
    return torch.stack(out) if out else torch.zeros(0, K, 3, dtype=torch.float64), shape


def read_yolo_labels(
    folder: str | PathLike[str],
    keypoint_counts: Collection[int] = (),
    keypoint_dims: int | None = None,
) -> list[PeopleFrames]:
    """A YOLO labels folder (module docstring) -> one :class:`PeopleFrames` per camera (per
    file stem), ``normalized`` coordinates.

    Args:
        keypoint_counts: the keypoint counts of the layouts the caller reads (a line of ``x y``
            keypoints is read so only where ``x y visibility`` gives none of them).
        keypoint_dims: 3 (``x y visibility``) or 2 (``x y``); ``None``: from the first line.

    Raises:
        FormatError: naming the file, line and column of a cell that is not a number, a line too
            short for a keypoint, or a keypoint count that changes between lines.
    """
    if keypoint_dims not in (None, 2, 3):
        raise ValueError(f"keypoint_dims must be 2, 3 or None, got {keypoint_dims!r}")
    folder = Path(folder)
    by_stem: dict[str, dict[int, Path]] = defaultdict(dict)
    for p in sorted(folder.glob("*.txt")):
        m = _STEM_FRAME.match(p.stem)
        if m is None:
            raise FormatError(f"{p}:1: no frame number at the end of the file name")
        stem, frame = m.group(1), int(m.group(2))
        if frame in by_stem[stem]:
            raise FormatError(f"{p}:1: frame {frame} also in {by_stem[stem][frame].name}")
        by_stem[stem][frame] = p
    if not by_stem:
        raise ValueError(f"YOLO labels folder {folder} holds no .txt files")
    stems = sorted(by_stem, key=number_order)
    shape: Shape | None = None
    out = []
    for stem in stems:
        files = dict(sorted(by_stem[stem].items()))
        people = []
        for path in files.values():
            kp, shape = _keypoints(path, _read_file(path), shape, keypoint_counts, keypoint_dims)
            people.append(kp)
        name = stem.rstrip("_-. ") or folder.name
        source = str(folder / name) if len(stems) > 1 else str(folder)
        out.append(PeopleFrames(list(files), people, None, source, normalized=True))
    return out
