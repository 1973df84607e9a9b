"""Reading an input text file with errors that name it (the one place readers open files)."""

from __future__ import annotations

import itertools
import json
import math
import warnings
from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import numpy as np

from fusepose.io.errors import FormatError


def read_bytes(path: str | PathLike[str], what: str = "file") -> bytes:
    """The bytes of ``path``; a missing, directory or unreadable ``path`` is a
    :class:`FormatError` naming it (``what``: what the file should have been)."""
    path = path if isinstance(path, Path) else Path(path)  # once per frame file: not parsed again
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{path}: is a directory, not a {what}") from None
    except OSError as e:
        raise FormatError(f"{path}: cannot read: {e.strerror or e}") from None


def read_text(path: str | PathLike[str], what: str = "text file") -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped).

    Raises:
        FormatError: ``path`` is missing, a directory, unreadable, or not UTF-8 (naming the line
            of the first bad byte); ``what`` says what the file should have been.
    """
    path = path if isinstance(path, Path) else Path(path)  # once per frame file: not parsed again
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise FormatError(f"{path}:{line}: not UTF-8 text (byte {e.start}): not a {what}") from None


def float_table(rows: Sequence[Sequence[str]], width: int) -> np.ndarray | None:
    """``(N, width)`` float64 of text cells, each ``float(cell)`` and an empty cell NaN, converted
    in one pass; None where a row has another width or a cell is no number: the caller then
    reads cell by cell, with errors naming the cell (whether NaN or infinite values may stand
    is its check too). A fast path for long recordings: a minute of an 8-sensor suit at 100 Hz
    is 200,000 cells."""
    if any(len(r) != width for r in rows):
        return None
    cells = [c or "nan" for c in itertools.chain.from_iterable(rows)]
    try:
        values = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
    except ValueError:
        return None
    return values.reshape(len(rows), width)


def numeric_rows(
    path: str | PathLike[str], lines: Sequence[str], width: int, first_line: int = 2
) -> np.ndarray:
    """``(N, width)`` float64 of comma-separated ``lines`` (blank ones skipped), every cell a
    finite number; ``first_line``: the file's line number of ``lines[0]``. A row of another
    width, a cell that is no number or not finite is a :class:`FormatError` naming
    ``file:line:column``."""
    table = float_table([line.split(",") for line in lines if line.strip()], width)
    if table is not None and bool(np.isfinite(table).all()):
        return table
    rows = []  # the cell-by-cell reading, which names what is wrong
    for n, line in enumerate(lines, start=first_line):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != width:
            raise FormatError(
                f"{path}:{n}:{min(len(cells), width) + 1}: expected {width} columns, "
                f"got {len(cells)}"
            )
        row = []
        for c, cell in enumerate(cells, start=1):
            try:
                v = float(cell)
            except ValueError:
                raise FormatError(f"{path}:{n}:{c}: not a number: {cell.strip()!r}") from None
            if not math.isfinite(v):
                raise FormatError(f"{path}:{n}:{c}: not finite: {cell.strip()!r}")
            row.append(v)
        rows.append(row)
    return np.array(rows, dtype=np.float64).reshape(-1, width)


def read_json(path: str | PathLike[str], what: str = "JSON file") -> object:
    """The parsed JSON of ``path`` (:func:`read_text`); invalid JSON is a :class:`FormatError`
    naming ``file:line:column``."""
    try:
        return json.loads(read_text(path, what))
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None


def without_cut_last_row(
    rows: list[tuple[int, Sequence[str]]], width: int, path: str | PathLike[str]
) -> list[tuple[int, Sequence[str]]]:
    """``(line, cells)`` data rows without a last one of fewer than ``width`` cells (a recording
    stopped while writing it), left out with a warning naming its line; kept when fewer than
    three rows would make it the bulk of the file."""
    if len(rows) > 2 and 0 < len(rows[-1][1]) < width:
        n, cells = rows[-1]
        warnings.warn(
            f"{path}:{n}: the last line has {len(cells)} of {width} columns (the recording "
            "stopped while writing it?): left out",
            stacklevel=3,
        )
        return rows[:-1]
    return rows


def is_number(text: str) -> bool:
    """Whether ``float(text)`` reads ``text`` (to name the first cell of a row that is not)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def array_json(values: object, decimals: int | None = None) -> str:
    """A numeric array (any shape) as compact JSON text, ``null`` where not finite.

    Encoded by the json module's C encoder (nested lists of the numbers' shortest repr) and the
    non-finite tokens it writes replaced after, instead of a Python walk over every number:
    an hour of capture is millions of numbers. ``decimals`` rounds first.
    """
    a = np.asarray(values)
    if a.dtype.kind not in "fc":
        return json.dumps(a.tolist(), separators=(",", ":"))
    a = a.astype(np.float64)
    if decimals is not None:
        a = np.round(a, decimals)
    text = json.dumps(a.tolist(), separators=(",", ":"))
    if bool(np.isfinite(a).all()):
        return text
    # a list of numbers holds no other letters: plain replaces, a quarter of the regex's time
    return text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
