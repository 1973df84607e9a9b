"""EasyMocap's 2D annotations: a folder per camera (``annots/<camera>/``) of one JSON file per
image -> :class:`~fusepose.io.people.PeopleFrames`.

Each file is a dict whose ``annots`` list holds one entry per person::

    {"filename": "images/01/000042.jpg", "height": 1080, "width": 1920, "isKeyframe": false,
     "annots": [{"personID": 0, "bbox": [l, t, r, b, score],
                 "keypoints": [[x, y, c], ... 25 rows ...], "isKeyframe": false}]}

``keypoints`` is ``K x 3`` in the detector's order (EasyMocap converts OpenPose's BODY_25 this
way; ``--layout auto`` reads the count); ``face2d``/``handl2d``/``handr2d`` are ignored. The frame
is the last number of the file name. Files that cannot be read are frames nobody was seen in
(:func:`~fusepose.io.errors.read_frame_files`). The rig of such a capture is EasyMocap's
``intri.yml``/``extri.yml`` (:mod:`fusepose.io.opencv_yaml`).

Hand-written: EasyMocap reads its annotations with its own code; this is one JSON object a file.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError, read_frame_files, warn_unreadable
from fusepose.io.people import PeopleFrames, numbered_files
from fusepose.io.text import read_json


def is_easymocap_annots(data: object) -> bool:
    """Whether parsed JSON is one of EasyMocap's per-image annotation files."""
    return isinstance(data, dict) and isinstance(data.get("annots"), list)


def _read(path: Path) -> torch.Tensor:
    data = read_json(path, "EasyMocap annotation file")
    if not is_easymocap_annots(data):
        raise FormatError(f"{path}:1: no 'annots' list: not an EasyMocap annotation file")
    rows = []
    for i, person in enumerate(data["annots"]):
        kp = person.get("keypoints") if isinstance(person, dict) else None
        try:
            k = torch.tensor(kp, dtype=torch.float64)
        except (TypeError, ValueError):
            k = None
        if k is None or k.ndim != 2 or k.shape[1] != 3 or not bool(torch.isfinite(k).all()):
            raise FormatError(f"{path}:1: annots[{i}].keypoints must be K rows of [x, y, c]")
        rows.append(k)
    if len({r.shape[0] for r in rows}) > 1:
        raise FormatError(f"{path}:1: annots have different keypoint counts")
    return torch.stack(rows) if rows else torch.zeros(0, 0, 3, dtype=torch.float64)


def read_easymocap_annots(folder: str | PathLike[str]) -> PeopleFrames:
    """One camera's folder of EasyMocap annotation files (module docstring)."""
    folder = Path(folder)
    files = numbered_files(folder)
    people, unreadable = read_frame_files(
        list(files.values()), _read, lambda: torch.zeros(0, 0, 3).double()
    )
    warn_unreadable(folder, unreadable)
    return PeopleFrames(list(files), people, None, str(folder))
