"""Fixtures of the data tests: a writer of small synthetic BVH files and an Xsens-MVN-named rig."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

# (name, parent index, offset, channels); name None is an End Site.
RigSpec = list[tuple[str | None, int, tuple[float, float, float], tuple[str, ...]]]

ZXY = ("Zrotation", "Xrotation", "Yrotation")
ROOT6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")


def bvh_text(
    rig: RigSpec, frames: np.ndarray, frame_time: str = "0.0333333", eol: str = "\n"
) -> str:
    """BVH text of ``rig`` with motion ``frames`` ``(T, C)``, one line per frame."""
    children: dict[int, list[int]] = {}
    for i, (_, parent, _, _) in enumerate(rig):
        children.setdefault(parent, []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, parent, offset, channels = rig[i]
        pad = "\t" * depth
        head = "End Site" if name is None else f"{'ROOT' if parent < 0 else 'JOINT'} {name}"
        out.append(pad + head)
        out.append(pad + "{")
        out.append(pad + "\tOFFSET " + " ".join(f"{v:.6f}" for v in offset))
        if name is not None:
            out.append(pad + f"\tCHANNELS {len(channels)} " + " ".join(channels))
        for c in children.get(i, []):
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {frame_time}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return eol.join(out) + eol


def mvn_rig(unit: float = 0.1) -> RigSpec:
    """An Xsens MVN-named rig, y up, facing +z, the subject's left at +x; ``unit`` file units
    per mm (0.1: centimetres). About 1.71 m tall."""
    s = unit
    rig: RigSpec = [("Pelvis", -1, (0.0, 0.0, 0.0), ROOT6)]

    def add(name: str | None, parent: str, offset: Sequence[float], channels=ZXY) -> None:
        index = [r[0] for r in rig].index(parent)
        off = tuple(float(v) * s for v in offset)
        rig.append((name, index, off, () if name is None else channels))

    for name, parent in (("L5", "Pelvis"), ("L3", "L5"), ("T12", "L3"), ("T8", "T12")):
        add(name, parent, (0, 100, 0))
    add("Neck", "T8", (0, 150, 0))
    add("Head", "Neck", (0, 100, 0))
    add(None, "Head", (0, 150, 0))
    for side, sign in (("Right", -1.0), ("Left", 1.0)):
        arm = ("Yrotation", "Zrotation", "Xrotation") if side == "Right" else ZXY
        add(f"{side}Shoulder", "T8", (sign * 30, 120, 0))
        add(f"{side}UpperArm", f"{side}Shoulder", (sign * 150, 0, 0), arm)
        add(f"{side}ForeArm", f"{side}UpperArm", (sign * 280, 0, 0), arm)
        add(f"{side}Hand", f"{side}ForeArm", (sign * 250, 0, 0), arm)
        add(None, f"{side}Hand", (sign * 100, 0, 0))
        add(f"{side}UpperLeg", "Pelvis", (sign * 90, 0, 0))
        add(f"{side}LowerLeg", f"{side}UpperLeg", (0, -430, 0))
        add(f"{side}Foot", f"{side}LowerLeg", (0, -420, 0))
        add(f"{side}Toe", f"{side}Foot", (0, -60, 120))
        add(None, f"{side}Toe", (0, 0, 60))
    return rig


def random_frames(rig: RigSpec, n: int, seed: int = 0, degrees: float = 40.0) -> np.ndarray:
    """``(n, C)`` motion: rotations uniform in +-degrees, positions near 100 up (6 decimals)."""
    rng = np.random.default_rng(seed)
    cols = []
    for name, _, _, channels in rig:
        if name is None:
            continue
        for c in channels:
            if c.endswith("rotation"):
                cols.append(rng.uniform(-degrees, degrees, n))
            else:
                cols.append(rng.uniform(-50.0, 50.0, n) + (100.0 if c[0] == "Y" else 0.0))
    return np.round(np.stack(cols, axis=1), 6)  # exactly what the file holds


@pytest.fixture
def bvh_kit(tmp_path: Path) -> SimpleNamespace:
    """The synthetic-BVH helpers, and ``write(name, rig, frames, frame_time=, eol=) -> path``
    writing under ``tmp_path``."""

    def write(name: str, rig: RigSpec, frames: np.ndarray, **kwargs) -> Path:
        path = tmp_path / name
        path.write_bytes(bvh_text(rig, frames, **kwargs).encode())
        return path

    return SimpleNamespace(
        text=bvh_text,
        mvn_rig=mvn_rig,
        random_frames=random_frames,
        write=write,
        ZXY=ZXY,
        ROOT6=ROOT6,
        dir=tmp_path,
    )
