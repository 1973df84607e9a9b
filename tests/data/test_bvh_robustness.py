"""BVH frames: every line's value count is checked (not only the total), the frame count is
checked against what the file can hold before anything is allocated, and frames read in
chunks give the same motion as one block."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fusepose.data import bvh as bvh_module
from fusepose.data.bvh import BvhFormatError, read_bvh


def _lines(bvh_kit, n=6, seed=0):
    rig = bvh_kit.mvn_rig()
    return rig, bvh_kit.text(rig, bvh_kit.random_frames(rig, n, seed=seed)).splitlines()


def test_one_value_too_few_then_one_too_many_is_refused_at_the_first(bvh_kit):
    rig, lines = _lines(bvh_kit)
    first = lines.index("MOTION") + 4  # the second frame line (1-based: the third after MOTION)
    a, b = lines[first - 1].split(), lines[first].split()
    lines[first - 1] = " ".join(a[:-1])
    lines[first] = " ".join(b + [a[-1]])  # the total is right
    path = bvh_kit.dir / "shifted.bvh"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        BvhFormatError,
        match=rf"shifted\.bvh:{first}: {len(a) - 1} values, "
        rf"expected {len(a)}",
    ):
        read_bvh(path)


def test_a_frame_count_the_file_cannot_hold_is_refused_before_allocating(bvh_kit):
    rig, lines = _lines(bvh_kit)
    at = next(i for i, t in enumerate(lines) if t.startswith("Frames:"))
    lines[at] = "Frames: 999999999999"
    path = bvh_kit.dir / "huge.bvh"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BvhFormatError, match=rf"huge\.bvh:{at + 1}: Frames: 999999999999"):
        read_bvh(path)


def test_chunked_reading_gives_the_same_motion(bvh_kit, monkeypatch):
    rig = bvh_kit.mvn_rig()
    path = bvh_kit.write("long.bvh", rig, bvh_kit.random_frames(rig, 50, seed=3))
    whole = read_bvh(path, dtype=torch.float64)
    monkeypatch.setattr(bvh_module, "FRAME_CHUNK", 7)  # 50 frames in 8 chunks, the last short
    chunked = read_bvh(path, dtype=torch.float64)
    # the same arithmetic; SIMD tails of other lengths may round the last bit differently
    assert float((whole.positions - chunked.positions).abs().max()) < 1e-9
    assert float((whole.rotations - chunked.rotations).abs().max()) < 1e-12


def test_blank_lines_between_frames_and_a_missing_last_newline(bvh_kit):
    rig = bvh_kit.mvn_rig()
    frames = bvh_kit.random_frames(rig, 4, seed=1)
    text = bvh_kit.text(rig, frames)
    motion = text.index("MOTION")
    body = text[motion:].replace("\n", "\n\n", 5).rstrip("\n")
    path = bvh_kit.dir / "blank.bvh"
    path.write_text(text[:motion] + body)
    ref = bvh_kit.write("ref.bvh", rig, frames)
    assert np.array_equal(read_bvh(path).positions.numpy(), read_bvh(ref).positions.numpy())
