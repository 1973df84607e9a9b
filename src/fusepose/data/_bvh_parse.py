"""BVH text parsing: the HIERARCHY tree and the MOTION block, with errors naming file and line."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}


class BvhFormatError(ValueError):
    """Malformed BVH input; the message starts with ``file:line:``."""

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
            return float(tok)
        except ValueError:
            raise BvhFormatError(path, line, f"expected a number for {what}, got {tok!r}") from None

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
    lines: list[str], start: int, n_channels: int, path: str
) -> tuple[np.ndarray, str]:
    """Frames ``(T, C)`` and the frame time as written, from the line after ``MOTION``."""
    body = [(i, t) for i, t in enumerate(lines[start:], start) if t.strip()]
    header = {}
    for key in ("Frames", "Frame Time"):
        if not body:
            raise BvhFormatError(path, len(lines), f"missing '{key}:' in MOTION")
        i, text = body.pop(0)
        label, _, value = text.partition(":")
        if label.strip() != key or not value.strip():
            raise BvhFormatError(path, i + 1, f"expected '{key}: <value>', got {text.strip()!r}")
        header[key] = (value.strip(), i + 1)
    frames_text, frames_line = header["Frames"]
    if not frames_text.isdigit():
        raise BvhFormatError(path, frames_line, f"Frames must be an integer, got {frames_text!r}")
    n_frames = int(frames_text)
    try:
        if not float(header["Frame Time"][0]) > 0:
            raise ValueError
    except ValueError:
        raise BvhFormatError(path, header["Frame Time"][1], "Frame Time must be positive") from None
    if len(body) != n_frames:
        where = body[n_frames][0] + 1 if len(body) > n_frames else len(lines)
        raise BvhFormatError(path, where, f"Frames: {n_frames} but {len(body)} frame lines")
    try:
        data = np.array(" ".join(t for _, t in body).split(), dtype=np.float64)
    except ValueError:
        data = None
    if data is None or data.size != n_frames * n_channels:
        for i, text in body:  # slow path, only to name the bad line
            toks = text.split()
            if len(toks) != n_channels:
                raise BvhFormatError(path, i + 1, f"{len(toks)} values, expected {n_channels}")
            for tok in toks:
                try:
                    float(tok)
                except ValueError:
                    raise BvhFormatError(path, i + 1, f"not a number: {tok!r}") from None
        raise BvhFormatError(path, body[0][0] + 1, "cannot read the frame values")
    data = data.reshape(n_frames, n_channels)
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise BvhFormatError(path, body[bad[0]][0] + 1, "non-finite value (nan or inf)")
    return data, header["Frame Time"][0]


