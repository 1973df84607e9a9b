"""Readers for the small text formats users bring: OpenPose JSON, TRC marker files, simple TOML.

- :func:`read_openpose_json`: one OpenPose ``*_keypoints.json`` -> ``(P, K, 3)`` (x, y, confidence)
  per detected person; undetected keypoints are ``(0, 0, 0)`` as OpenPose writes them.
- :func:`read_trc`: a ``.trc`` marker file -> names, frame numbers, times, ``(F, M, 3)`` positions
  in the file's units (see ``units``) and its axes, unconverted.
- :func:`parse_toml`: the TOML subset rig files use (tables, ``key = value``, strings, numbers,
  booleans, nested and multi-line arrays, comments), with the line of every table for messages.

Malformed files raise :class:`FormatError` (a ``ValueError``) naming the file and the line.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import torch

#: OpenPose BODY_25B keypoint order (the experimental model Pose2Sim uses).
BODY_25B = (
    "Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist",
    "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck", "Head", "LBigToe",
    "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)


class FormatError(ValueError):
    """A malformed input file; the message starts with ``path:line:``."""


# ------------------------------------------------------------------ OpenPose
def read_openpose_json(path: str | PathLike[str], key: str = "pose_keypoints_2d",
                       dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(P, K, 3)`` keypoints (x px, y px, confidence) of the ``P`` people in one OpenPose file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise FormatError(f"{path}:{e.lineno}: not valid JSON: {e.msg}") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise FormatError(f"{path}:1: no 'people' list")
    rows = []
    for i, person in enumerate(people):
        values = person.get(key) if isinstance(person, dict) else None
        if not isinstance(values, list) or len(values) % 3:
            raise FormatError(f"{path}:1: person {i} '{key}' must be a list of x, y, c triples")
        rows.append(torch.tensor(values, dtype=dtype).reshape(-1, 3))
    if not rows:
        return torch.zeros(0, 0, 3, dtype=dtype)
    if len({r.shape[0] for r in rows}) != 1:
        raise FormatError(f"{path}:1: people have different numbers of keypoints")
    return torch.stack(rows)


# ------------------------------------------------------------------ TRC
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
            data.append([float(c) if c.strip() else float("nan")
                         for c in cells[: 2 + 3 * n_markers]])
        except ValueError:
            raise FormatError(f"{path}:{n}: non-numeric value") from None
    table = torch.tensor(data, dtype=dtype).reshape(-1, 2 + 3 * n_markers)
    return TrcData(names, table[:, 0], table[:, 1], table[:, 2:].reshape(-1, n_markers, 3),
                   units, rate)


# ------------------------------------------------------------------ TOML subset
_NUMBER = re.compile(r"[+-]?(\d[\d_]*(\.[\d_]+)?([eE][+-]?\d+)?|inf|nan|\.\d+([eE][+-]?\d+)?)")


class _ValueParser:
    def __init__(self, text: str, where: str) -> None:
        self.s, self.i, self.where = text, 0, where

    def fail(self, msg: str) -> FormatError:
        return FormatError(f"{self.where}: {msg} at {self.s[self.i:self.i + 20]!r}")

    def skip(self) -> None:
        while self.i < len(self.s):
            if self.s[self.i] in " \t\r\n":
                self.i += 1
            elif self.s[self.i] == "#":
                while self.i < len(self.s) and self.s[self.i] != "\n":
                    self.i += 1
            else:
                return

    def value(self) -> Any:
        self.skip()
        s, i = self.s, self.i
        if i >= len(s):
            raise self.fail("missing value")
        if s[i] == "[":
            self.i += 1
            items = []
            while True:
                self.skip()
                if self.s[self.i:self.i + 1] == "]":
                    self.i += 1
                    return items
                items.append(self.value())
                self.skip()
                if self.s[self.i:self.i + 1] == ",":
                    self.i += 1
                elif self.s[self.i:self.i + 1] != "]":
                    raise self.fail("expected ',' or ']'")
        if s[i] in "\"'":
            end = s.find(s[i], i + 1)
            while s[i] == '"' and end > 0 and s[end - 1] == "\\":
                end = s.find('"', end + 1)
            if end < 0:
                raise self.fail("unterminated string")
            self.i = end + 1
            raw = s[i + 1:end]
            return raw.replace('\\"', '"').replace("\\\\", "\\") if s[i] == '"' else raw
        for word, val in (("true", True), ("false", False)):
            if s.startswith(word, i):
                self.i += len(word)
                return val
        m = _NUMBER.match(s, i)
        if not m:
            raise self.fail("expected a string, number, boolean or array")
        self.i = m.end()
        text = m.group(0).replace("_", "")
        is_int = re.fullmatch(r"[+-]?\d+", text) is not None
        return int(text) if is_int else float(text)


def parse_toml(text: str, path: str | PathLike[str]) -> tuple[dict[str, Any], dict[str, int]]:
    """Parse the TOML subset of rig files: ``(tables, lines)``.

    ``lines`` maps each table name, and each ``"table.key"``, to its (first) line number.

    Top-level keys go into the ``""`` table. Inline tables, dotted keys and arrays of tables are
    not supported and raise :class:`FormatError`.
    """
    tables: dict[str, Any] = {"": {}}
    lines_of: dict[str, int] = {"": 1}
    current, table = tables[""], ""
    lines = text.splitlines()
    n = 0
    while n < len(lines):
        line, start = lines[n].strip(), n + 1
        n += 1
        if not line or line.startswith("#"):
            continue
        m = re.fullmatch(r"\[\s*([A-Za-z0-9_\-]+|\"[^\"]*\")\s*\]\s*(#.*)?", line)
        if m:
            name = m.group(1).strip('"')
            if name in tables:
                raise FormatError(f"{path}:{start}: table [{name}] defined twice")
            tables[name], lines_of[name] = {}, start
            current, table = tables[name], name
            continue
        m = re.fullmatch(r"([A-Za-z0-9_\-]+|\"[^\"]*\")\s*=\s*(.*)", line)
        if not m:
            raise FormatError(f"{path}:{start}: expected '[table]' or 'key = value', got {line!r}")
        key, rest = m.group(1).strip('"'), m.group(2)
        while rest.count("[") > rest.count("]") and n < len(lines):  # multi-line array
            rest += "\n" + lines[n]
            n += 1
        parser = _ValueParser(rest, f"{path}:{start}")
        current[key] = parser.value()
        lines_of[f"{table}.{key}" if table else key] = start
        parser.skip()
        if parser.i != len(parser.s):
            raise parser.fail("unexpected text after the value")
    if not tables[""]:
        del tables[""]
    return tables, lines_of
