"""TRC marker files: names, frame numbers, times, ``(F, M, 3)`` positions in the file's units.

Positions are returned unconverted, with the file's ``units`` and ``rate``. Malformed files raise
:class:`~fusepose.io.errors.FormatError` naming the file and the line.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError


@dataclass(frozen=True)
class TrcData:
    """A TRC file: ``positions (F, M, 3)`` in ``units`` (NaN where a marker is missing)."""

    names: list[str]
    frames: torch.Tensor  # (F,) frame numbers
    times: torch.Tensor  # (F,) seconds
    positions: torch.Tensor
    units: str
    rate: float


def read_trc(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> TrcData:
    """Read a ``.trc`` file (header of 5 lines, then ``Frame# Time x1 y1 z1 ...`` rows)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    if len(lines) < 5:
        raise FormatError(f"{path}:{len(lines) + 1}: a TRC file has a 5-line header")
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    meta = dict(zip((k.strip() for k in keys), (v.strip() for v in values), strict=False))
    try:
        n_markers, units, rate = int(meta["NumMarkers"]), meta["Units"], float(meta["DataRate"])
    except (KeyError, ValueError):
        raise FormatError(f"{path}:3: header needs NumMarkers, Units and DataRate") from None
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    if len(names) != n_markers:
        raise FormatError(f"{path}:4: {len(names)} marker names for NumMarkers={n_markers}")
    data = []
    for n, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.rstrip("\n").split("\t")
        if len(cells) < 2 + 3 * n_markers:
            raise FormatError(f"{path}:{n}: expected {2 + 3 * n_markers} columns, got {len(cells)}")
        try:
            data.append(
                [float(c) if c.strip() else float("nan") for c in cells[: 2 + 3 * n_markers]]
            )
        except ValueError:
            raise FormatError(f"{path}:{n}: non-numeric value") from None
    table = torch.tensor(data, dtype=dtype).reshape(-1, 2 + 3 * n_markers)
    return TrcData(
        names, table[:, 0], table[:, 1], table[:, 2:].reshape(-1, n_markers, 3), units, rate
    )
