"""BVH text parsing: the HIERARCHY tree and the MOTION block, with errors naming file and line."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from fusepose.io.errors import FormatError

_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}


class BvhFormatError(FormatError):
    """Malformed BVH input (a :class:`~fusepose.io.errors.FormatError`); the message starts
    with ``file:line:``."""

    def __init__(self, path: str, line: int, message: str) -> None:
        super().__init__(f"{path}:{line}: {message}")
        self.path, self.line = path, line


@dataclass
class Joint:
    """One HIERARCHY entry (a JOINT, the ROOT or an End Site), as written."""

    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    channels: tuple[str, ...] = ()
    end_site: bool = False


_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}


def _tokens(lines: list[str], stop: int) -> list[tuple[str, int]]:
    """Whitespace tokens of ``lines[:stop]`` with their 1-based line numbers."""
    return [(tok, i + 1) for i, text in enumerate(lines[:stop]) for tok in text.split()]


def parse_hierarchy(lines: list[str], stop: int, path: str) -> list[Joint]:
    """The joints of ``lines[:stop]`` (``HIERARCHY`` up to ``MOTION``), parents first; any
    layout of braces and line breaks, names may contain spaces (the rest of the JOINT line)."""
    toks = _tokens(lines, stop)
    last = toks[-1][1] if toks else 1
    pos = 0

    def take(what: str) -> tuple[str, int]:
        nonlocal pos
        if pos >= len(toks):
            raise BvhFormatError(path, last, f"unexpected end of HIERARCHY, expected {what}")
        pos += 1
        return toks[pos - 1]

    def number(what: str) -> float:
        tok, line = take(what)
        try:
            value = float(tok)
        except ValueError:
            raise BvhFormatError(path, line, f"expected a number for {what}, got {tok!r}") from None
        if not math.isfinite(value):
            raise BvhFormatError(path, line, f"expected a finite number for {what}, got {tok!r}")
        return value

    tok, line = take("HIERARCHY")
    if tok != "HIERARCHY":
        raise BvhFormatError(path, line, f"expected HIERARCHY, got {tok!r}")
    joints: list[Joint] = []

    def joint(parent: int, line: int, name: str, end_site: bool) -> None:
        nonlocal pos
        index = len(joints)
        joints.append(Joint(name=name, parent=parent, line=line, end_site=end_site))
        tok, l2 = take("{")
        if tok != "{":
            raise BvhFormatError(path, l2, f"expected '{{' after joint {name!r}, got {tok!r}")
        while True:
            tok, l2 = take("OFFSET, CHANNELS, JOINT, End Site or '}'")
            if tok == "}":
                return
            if tok == "OFFSET":
                joints[index].offset = tuple(number(f"OFFSET of {name!r}") for _ in range(3))
            elif tok == "CHANNELS" and not end_site:
                n_tok, l3 = take("channel count")
                if not n_tok.isdigit():
                    raise BvhFormatError(path, l3, f"expected a channel count, got {n_tok!r}")
                chans = tuple(take("channel name")[0] for _ in range(int(n_tok)))
                bad = [c for c in chans if c not in _CHANNELS]
                if bad:
                    raise BvhFormatError(path, l3, f"unknown channel {bad[0]!r} of joint {name!r}")
                joints[index].channels = chans
            elif tok == "JOINT" and not end_site:
                words = []
                while pos < len(toks) and toks[pos][1] == l2 and toks[pos][0] != "{":
                    words.append(take("joint name")[0])
                if not words:
                    raise BvhFormatError(path, l2, "JOINT without a name")
                joint(index, l2, " ".join(words), False)
            elif tok == "End" and not end_site:
                site, l3 = take("Site")
                if site != "Site":
                    raise BvhFormatError(path, l3, f"expected 'End Site', got 'End {site}'")
                ends = sum(1 for j in joints if j.end_site and j.parent == index)
                joint(index, l2, f"{name}_end" + (str(ends + 1) if ends else ""), True)
            else:
                raise BvhFormatError(path, l2, f"unexpected {tok!r} in joint {name!r}")

    tok, line = take("ROOT")
    if tok != "ROOT":
        raise BvhFormatError(path, line, f"expected ROOT, got {tok!r}")
    words = []
    while pos < len(toks) and toks[pos][1] == line and toks[pos][0] != "{":
        words.append(take("root name")[0])
    joint(-1, line, " ".join(words) or "root", False)
    if pos < len(toks):
        raise BvhFormatError(path, toks[pos][1], f"unexpected {toks[pos][0]!r} after the ROOT")
    names = [j.name for j in joints]
    for j in joints:
        if names.count(j.name) > 1:
            raise BvhFormatError(path, j.line, f"joint name {j.name!r} is used twice")
    return joints


def parse_motion(
    lines: Iterable[str],
    first_line: int,
    n_channels: int,
    path: str,
    max_bytes: int | None = None,
    chunk: int = 4096,
) -> tuple[np.ndarray, str, np.ndarray]:
    """Frames ``(T, C)`` float64, the frame time as written and the frames' line numbers
    ``(T,)``, streaming the lines after ``MOTION`` (``first_line`` is the 1-based number of the
    first of them).

    Every frame line must hold exactly ``n_channels`` numbers; the ``Frames:`` count must match
    the frame lines. ``max_bytes`` (what is left of the file) bounds the frame count a file can
    hold (two bytes per value at least), so the array is allocated once, at its size, and a
    corrupted count is refused before any allocation. Lines are converted ``chunk`` at a time:
    the text of the whole motion is never in memory.
    """
    numbered = ((n, t) for n, t in enumerate(lines, first_line) if t.strip())
    header = {}
    last = first_line - 1
    for key in ("Frames", "Frame Time"):
        n, text = next(numbered, (None, None))
        if n is None:
            raise BvhFormatError(path, last, f"missing '{key}:' in MOTION")
        label, _, value = text.partition(":")
        if label.strip() != key or not value.strip():
            raise BvhFormatError(path, n, f"expected '{key}: <value>', got {text.strip()!r}")
        header[key] = (value.strip(), n)
        last = n
    frames_text, frames_line = header["Frames"]
    if not frames_text.isdigit():
        raise BvhFormatError(path, frames_line, f"Frames must be an integer, got {frames_text!r}")
    n_frames = int(frames_text)
    try:
        frame_time = float(header["Frame Time"][0])
        if not (0 < frame_time < math.inf and math.isfinite(1.0 / frame_time)):
            raise ValueError
    except (ValueError, OverflowError):
        raise BvhFormatError(
            path, header["Frame Time"][1], "Frame Time must be positive (a finite frame rate)"
        ) from None
    if max_bytes is not None and n_frames > max_bytes // max(2 * n_channels, 1) + 1:
        raise BvhFormatError(
            path,
            frames_line,
            f"Frames: {n_frames} but the file can hold at "
            f"most {max_bytes // max(2 * n_channels, 1) + 1} frame lines",
        )
    data = np.empty((n_frames, n_channels), dtype=np.float64)
    line_of = np.empty(n_frames, dtype=np.int64)
    count, block, extra, first_extra = 0, [], 0, 0
    for n, text in numbered:
        last = n
        if count + len(block) >= n_frames:  # lines beyond the count: only counted
            extra += 1
            first_extra = first_extra or n
            continue
        block.append((n, text))
        if len(block) == chunk:
            count, block = _fill(data, line_of, count, block, n_channels, path), []
    if block:
        count = _fill(data, line_of, count, block, n_channels, path)
    if extra:
        raise BvhFormatError(
            path, first_extra, f"Frames: {n_frames} but {n_frames + extra} frame lines"
        )
    if count != n_frames:
        raise BvhFormatError(path, last, f"Frames: {n_frames} but {count} frame lines")
    return data, header["Frame Time"][0], line_of


def _fill(
    data: np.ndarray,
    line_of: np.ndarray,
    start: int,
    block: list[tuple[int, str]],
    n_channels: int,
    path: str,
) -> int:
    """Convert ``block`` (line number, text) into ``data[start:]`` (their line numbers into
    ``line_of``); returns the new count."""
    rows = [t.split() for _, t in block]
    for (n, _), toks in zip(block, rows, strict=True):
        if len(toks) != n_channels:
            raise BvhFormatError(path, n, f"{len(toks)} values, expected {n_channels}")
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        for (n, _), toks in zip(block, rows, strict=True):  # slow path, only to name the line
            for tok in toks:
                try:
                    float(tok)
                except ValueError:
                    raise BvhFormatError(path, n, f"not a number: {tok!r}") from None
        raise BvhFormatError(path, block[0][0], "cannot read the frame values") from None
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise BvhFormatError(path, block[bad[0]][0], "non-finite value (nan or inf)")
    data[start : start + len(block)] = values.reshape(len(block), n_channels)
    line_of[start : start + len(block)] = [n for n, _ in block]
    return start + len(block)
