"""Ultralytics YOLO pose predictions (``save_txt=True``) -> ``PeopleFrames``, one per camera.

The format, as Ultralytics' ``Results.save_txt`` writes it: one text file per image in the run's
``labels/`` folder, ``<stem>.txt``, for a video ``<video stem>_<frame>.txt``, and a file only
where someone was detected. One line per person, numbers separated by spaces::

    class x_c y_c w h  x1 y1 v1  x2 y2 v2 ...  [box confidence] [track id]

the box and the keypoints normalised by the image's width and height (``x / W``, ``y / H``), a
keypoint under visibility 0.5 written at ``0 0`` (missing here, as OpenPose's zeros are), the box
confidence where ``save_conf=True`` and the track id where tracking. The keypoint count follows
from a line's length ``n``: ``(n - 5 - e) / 3`` keypoints with ``e`` (0, 1 or 2) the extras that
make it whole: 56, 57 or 58 numbers for the COCO-17 models. The visibility is the keypoint's
confidence; the box confidence and the track id are not used (fusepose associates people itself).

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
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError
from fusepose.io.people import PeopleFrames, last_number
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
        if len(values) < _BOX + 3:
            raise FormatError(
                f"{path}:{n}: {len(values)} numbers; a YOLO pose line is class, box (4) and "
                "x, y, visibility per keypoint"
            )
        rows.append(values)
    return rows


def _keypoints(path: Path, rows: list[list[float]], K: int | None) -> tuple[torch.Tensor, int]:
    """``(P, K, 3)`` normalised ``x, y, visibility`` of a file's lines (module docstring)."""
    out = []
    for n, values in enumerate(rows, start=1):
        extra = (len(values) - _BOX) % 3
        k = (len(values) - _BOX - extra) // 3
        if K is None:
            K = k
        if k != K:
            raise FormatError(
                f"{path}:{n}: {k} keypoints ({len(values)} numbers), the files before had {K}"
            )
        kp = torch.tensor(values[_BOX : _BOX + 3 * k], dtype=torch.float64).reshape(k, 3)
        zero = (kp[:, :2] == 0).all(-1)  # under visibility 0.5: written at 0, 0
        kp[:, 2] = torch.where(zero, 0.0, kp[:, 2].clamp(0.0, 1.0))
        out.append(kp)
    return torch.stack(out) if out else torch.zeros(0, K or 0, 3, dtype=torch.float64), K or 0


def read_yolo_labels(folder: str | PathLike[str]) -> list[PeopleFrames]:
    """A YOLO labels folder (module docstring) -> one :class:`PeopleFrames` per camera (per
    file stem), ``normalized`` coordinates.

    Raises:
        FormatError: naming the file, line and column of a cell that is not a number, a line too
            short for a keypoint, or a keypoint count that changes between lines.
    """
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
    stems = sorted(by_stem, key=lambda s: (n if (n := last_number(s)) is not None else -1, s))
    K: int | None = None
    out = []
    for stem in stems:
        files = dict(sorted(by_stem[stem].items()))
        people = []
        for path in files.values():
            kp, K = _keypoints(path, _read_file(path), K)
            people.append(kp)
        name = stem.rstrip("_-. ") or folder.name
        source = str(folder / name) if len(stems) > 1 else str(folder)
        out.append(PeopleFrames(list(files), people, None, source, normalized=True))
    return out
