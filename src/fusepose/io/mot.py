"""OpenSim motion files (``.mot``, the Storage format): a header, then ``time`` and columns.

The header :func:`write_mot` writes is OpenSim's own: the name line, ``version=1``, ``nRows``,
``nColumns`` (the time column included), ``inDegrees=yes|no``, free comment lines (units and
axes), ``endheader``; then a tab-separated row of column labels starting with ``time`` and one row
per frame. Missing values are written ``NaN``. :func:`read_mot` reads such a file back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.atomic import atomic_write_text
from fusepose.io.errors import FormatError


@dataclass(frozen=True)
class MotData:
    """A ``.mot`` file: ``values (T, C)`` of ``columns`` at ``times (T,)`` s."""

    name: str
    columns: list[str]
    times: torch.Tensor
    values: torch.Tensor
    in_degrees: bool
    comments: list[str]


def _cell(x: float) -> str:
    return f"{x:.8f}" if math.isfinite(x) else "NaN"


def write_mot(
    path: str | PathLike[str],
    times: torch.Tensor,
    columns: Sequence[str],
    values: torch.Tensor,
    name: str | None = None,
    in_degrees: bool = True,
    comments: Sequence[str] = (),
) -> Path:
    """``values (T, C)`` of ``columns`` at ``times (T,)`` seconds -> an OpenSim ``.mot`` file.

    ``comments`` are lines written before ``endheader`` (units and axes, say).
    """
    if values.ndim != 2 or values.shape != (len(times), len(columns)):
        raise ValueError(
            f"values must be (T={len(times)}, C={len(columns)}), got {tuple(values.shape)}"
        )
    bad = [c for c in columns if not c or any(ch.isspace() for ch in c)]
    if bad or "time" in columns:
        raise ValueError(f"column names must be non-empty, without spaces, not 'time': {bad}")
    lines = [
        name or Path(path).stem,
        "version=1",
        f"nRows={len(times)}",
        f"nColumns={len(columns) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        *(c for c in comments if c.strip() != "endheader"),
        "endheader",
        "\t".join(["time", *columns]),
    ]
    rows = torch.cat([times.reshape(-1, 1).to(torch.float64), values.to(torch.float64)], dim=1)
    lines += ["\t".join(_cell(v) for v in row) for row in rows.cpu().tolist()]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_mot(path: str | PathLike[str]) -> MotData:
    """Read a ``.mot``/``.sto`` file written by OpenSim or :func:`write_mot`."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    end = next((i for i, t in enumerate(lines) if t.strip().lower() == "endheader"), None)
    if end is None:
        raise FormatError(f"{path}:{len(lines)}: no 'endheader' line")
    meta = {}
    for t in lines[1:end]:
        key, eq, value = t.partition("=")
        if eq:
            meta[key.strip()] = value.strip()
    if end + 1 >= len(lines):
        raise FormatError(f"{path}:{end + 2}: no column labels after 'endheader'")
    labels = lines[end + 1].split("\t")
    if labels[0].strip().lower() != "time":
        raise FormatError(f"{path}:{end + 2}: the first column must be 'time', got {labels[0]!r}")
    if "nColumns" in meta and meta["nColumns"] != str(len(labels)):
        raise FormatError(f"{path}:{end + 2}: {len(labels)} labels for nColumns={meta['nColumns']}")
    data = []
    for n, t in enumerate(lines[end + 2 :], start=end + 3):
        if not t.strip():
            continue
        cells = t.split("\t")
        if len(cells) != len(labels):
            raise FormatError(f"{path}:{n}: {len(cells)} columns, the labels name {len(labels)}")
        try:
            data.append([float(c) for c in cells])
        except ValueError:
            raise FormatError(f"{path}:{n}: non-numeric value") from None
    if "nRows" in meta and meta["nRows"] != str(len(data)):
        raise FormatError(f"{path}:{end + 3}: {len(data)} rows for nRows={meta['nRows']}")
    table = torch.tensor(data, dtype=torch.float64).reshape(-1, len(labels))
    comments = [t for t in lines[1:end] if "=" not in t]
    return MotData(
        lines[0].strip(),
        [c.strip() for c in labels[1:]],
        table[:, 0],
        table[:, 1:],
        meta.get("inDegrees", "no").lower() == "yes",
        comments,
    )
