"""DeepLabCut CSV predictions -> :class:`~fusepose.io.people.PeopleFrames`.

The CSV's header is several rows: ``scorer``, then ``individuals`` (multi-animal projects
only), ``bodyparts`` and ``coords`` (``x, y, likelihood``; labelled data has ``x, y`` only, read
as likelihood 1). The first columns index the frames: a frame number, or an image path (one or
three columns, ``labeled-data/<video>/img0042.png``) whose last number is the frame. Empty or
``NaN`` cells are missing keypoints. Body part names are kept as written; :func:`canonical_names`
turns the usual ones (``left_shoulder``, ``LShoulder``, ``r_knee``...) into the OpenPose-style
names of :mod:`fusepose.capture.keypoints`. In a multi-animal file, the ``single`` individual
(the project's unique body parts, not an animal or person) is left out beside the others.

DeepLabCut's ``.h5`` output (the default of ``analyze_videos``: a pandas table under the key
``df_with_missing``) is read through h5py by :mod:`fusepose.io.pandas_hdf` (the extra
``deeplabcut``; neither pandas nor PyTables, and none of the pickles in the file run): the table
is turned into the CSV DeepLabCut would have written (its CSV is that table's ``to_csv``) and read
as one. Without h5py it is refused with the pip line and the way to export the CSV instead.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError
from fusepose.io.pandas_hdf import INSTALL, frame_keys, h5py_available, read_hdf_frame
from fusepose.io.people import PeopleFrames
from fusepose.io.text import read_text

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")
_PARTS = {
    "shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist", "hip": "Hip", "knee": "Knee",
    "ankle": "Ankle", "eye": "Eye", "ear": "Ear", "heel": "Heel", "bigtoe": "BigToe",
    "smalltoe": "SmallToe",
}  # fmt: skip
_SINGLE = {
    "nose": "Nose", "neck": "Neck", "head": "Head", "midhip": "MidHip", "pelvis": "MidHip",
    "hip": "Hip",  # HALPE-26's hip midpoint (MMPose's meta_info names it 'hip')
}  # fmt: skip
#: The individual of a multi-animal file that holds the unique body parts.
UNIQUE_PARTS = "single"
#: How to get a CSV from DeepLabCut instead of its ``.h5`` file.
EXPORT_CSV = (
    "deeplabcut.analyze_videos(..., save_as_csv=True), or "
    "deeplabcut.analyze_videos_converth5_to_csv(<video folder>) for the .h5 files already made"
)


def canonical_names(names: Sequence[str]) -> tuple[str, ...]:
    """Body part names -> OpenPose-style (``left_shoulder`` -> ``LShoulder``); a name that is not
    a usual one is kept as it is."""
    out = []
    for name in names:
        key = re.sub(r"[^a-z]", "", name.lower())
        side = ""
        for prefix, s in (("left", "L"), ("right", "R"), ("l", "L"), ("r", "R")):
            if key.startswith(prefix) and key[len(prefix) :] in _PARTS:
                side, key = s, key[len(prefix) :]
                break
        if side:
            out.append(side + _PARTS[key])
        else:
            out.append(_SINGLE.get(key, name))
    return tuple(out)


def read_deeplabcut_csv(path: str | PathLike[str], individual: str | None = None) -> PeopleFrames:
    """A DeepLabCut CSV (or ``.h5``: module docstring) -> :class:`PeopleFrames` (one person per
    individual of the file).

    Args:
        individual: keep only this individual of a multi-animal file.
    """
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        text = _h5_as_csv(path)
    else:
        text = read_text(path, "DeepLabCut CSV file")
    rows = list(csv.reader(io.StringIO(text)))
    heads = {}
    for n, row in enumerate(rows[:4]):
        if row and row[0].strip().lower() in ("scorer", "individuals", "bodyparts", "coords"):
            heads[row[0].strip().lower()] = n
    expected = {
        "scorer": 1,
        "bodyparts": heads.get("individuals", heads.get("scorer", 0)) + 2,
        "coords": heads.get("bodyparts", 1) + 2,
    }
    for key, line in expected.items():
        if key not in heads:
            raise FormatError(
                f"{path}:{line}:1: expected the header row '{key}' "
                "(DeepLabCut: scorer, [individuals,] bodyparts, coords)"
            )
    coords = rows[heads["coords"]]
    first = next((k for k, c in enumerate(coords) if c.strip() in ("x", "y", "likelihood")), None)
    if first is None:
        raise FormatError(f"{path}:{heads['coords'] + 1}: the coords row names no x, y")
    width = len(coords)
    parts_row = rows[heads["bodyparts"]]
    ind_row = rows[heads["individuals"]] if "individuals" in heads else ["single"] * width
    columns: dict[tuple[str, str], dict[str, int]] = {}
    for k in range(first, width):
        what = coords[k].strip()
        if what not in ("x", "y", "likelihood"):
            raise FormatError(
                f"{path}:{heads['coords'] + 1}:{k + 1}: coords must be x, y or "
                f"likelihood, got {what!r}"
            )
        if k >= len(parts_row) or k >= len(ind_row):
            raise FormatError(f"{path}:{heads['bodyparts'] + 1}:{k + 1}: header rows are short")
        key = (ind_row[k].strip(), parts_row[k].strip())
        if what in columns.setdefault(key, {}):
            raise FormatError(f"{path}:{heads['coords'] + 1}:{k + 1}: {what} of {key[1]!r} repeats")
        columns[key][what] = k
    individuals = list(dict.fromkeys(i for i, _ in columns))
    if "individuals" in heads and len(individuals) > 1 and individual != UNIQUE_PARTS:
        individuals = [i for i in individuals if i != UNIQUE_PARTS]
        columns = {k: v for k, v in columns.items() if k[0] != UNIQUE_PARTS}
    parts = list(dict.fromkeys(p for _, p in columns))
    if individual is not None:
        if individual not in individuals:
            raise ValueError(f"{path}: no individual {individual!r}; the file has {individuals}")
        individuals = [individual]
    for key, have in columns.items():
        if "x" not in have or "y" not in have:
            raise FormatError(f"{path}:{heads['coords'] + 1}: body part {key[1]!r} lacks x or y")
    top = max(heads.values()) + 1
    frames, people = [], []
    for n, row in enumerate(rows[top:], start=top + 1):
        if not any(c.strip() for c in row):
            continue
        if len(row) != width:
            raise FormatError(f"{path}:{n}: {len(row)} columns, the header has {width}")
        m = _LAST_NUMBER.search(" ".join(row[:first]))
        if m is None:
            raise FormatError(f"{path}:{n}:1: no frame number in {row[:first]}")
        frame = int(m.group(1))
        if frames and frame <= frames[-1]:
            raise FormatError(f"{path}:{n}:1: frame {frame} after frame {frames[-1]}")
        kp = torch.zeros(len(individuals), len(parts), 3, dtype=torch.float64)
        for i, ind in enumerate(individuals):
            for j, part in enumerate(parts):
                have = columns.get((ind, part))
                if have is None:
                    continue
                vals = []
                for what in ("x", "y", "likelihood"):
                    k = have.get(what)
                    cell = row[k].strip() if k is not None else "1"
                    try:
                        vals.append(float(cell) if cell else math.nan)
                    except ValueError:
                        raise FormatError(
                            f"{path}:{n}:{k + 1}: {what} of {part!r} is not a number: {cell!r}"
                        ) from None
                ok = all(math.isfinite(v) for v in vals)
                kp[i, j] = torch.tensor(vals if ok else [0.0, 0.0, 0.0], dtype=torch.float64)
        frames.append(frame)
        people.append(kp[(kp[..., 2] > 0).any(-1)])  # individuals not seen in the frame: nobody
    return PeopleFrames(frames, people, tuple(parts), str(path))


def _h5_as_csv(path: Path) -> str:
    """The CSV text DeepLabCut would have written for its ``.h5`` file ``path``."""
    if not h5py_available():
        raise FormatError(
            f"{path}: DeepLabCut's .h5 predictions are read through h5py, which is not installed "
            f"({INSTALL}); or give the CSV of the same predictions: {EXPORT_CSV}"
        )
    keys = frame_keys(path)
    key = "/df_with_missing" if "/df_with_missing" in keys else None
    if key is None and len(keys) != 1:
        raise FormatError(
            f"{path}: not a DeepLabCut predictions file: tables {keys or 'none'} "
            "(DeepLabCut writes one, 'df_with_missing')"
        )
    table = read_hdf_frame(path, key or keys[0])
    names = list(table.level_names)
    if "bodyparts" not in names or "coords" not in names:
        raise FormatError(
            f"{path}: the table's columns are {names}, not DeepLabCut's scorer, [individuals,] "
            "bodyparts, coords"
        )
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    pad = [""] * (max((len(i) for i in table.index), default=1) - 1)
    for level, name in enumerate(names):
        writer.writerow([name, *pad, *(str(c[level]) for c in table.columns)])
    for labels, row in zip(table.index, table.values.tolist(), strict=True):
        writer.writerow([*(str(v) for v in labels), *(repr(v) for v in row)])
    return out.getvalue()
