"""BVH motion capture files: parsing, units, a z-up world, and forward kinematics.

:func:`read_bvh` parses ``HIERARCHY`` and ``MOTION`` (any channel order per joint, rotation and
position channels, ``End Site`` leaves, LF / CRLF / mixed line endings) and runs the file's own
forward kinematics, vectorised over frames: each joint's rotation is the product of its rotation
channels *in the order listed*, as intrinsic rotations, so ``Zrotation Xrotation Yrotation`` is
``R = Rz Rx Ry`` acting on column vectors. A joint with position channels takes them as its
translation in the parent frame, replacing the matching ``OFFSET`` components (as Blender and
MotionBuilder read them).

Conventions of the result (docs/conventions.md):

- **Units.** Everything is converted to millimetres once, at load time, by ``scale_to_mm``: a
  number, a preset name of :data:`UNITS` (``"cmu"`` is the CMU unit, 1 unit = 2.54 / 0.45 cm,
  about 5.64 cm), or ``"auto"``: the unit of a recognised rig (:data:`RIG_UNITS`: the cgspeed
  CMU conversions by their ``LHipJoint``/``RHipJoint``), a typical adult's standing height for a
  recognised rig of no known unit (the Meta FAIR rig, by ``Spine3`` + ``LeftHandEnd``: read as
  inches its two clips' subjects would be 0.97 and 1.15 m tall, with an adult's proportions
  (hip to ankle 48-53 % of the height), and the two rigs differ by 18 %, so no one unit fits; they
  are scaled to 1.7 m, ``unit == "height"``), else the preset that makes the rig's rest-pose height
  (End Sites included, along the up axis) closest to 1.7 m on a log scale; the presets are at
  least a factor 2.2 apart, so an adult of 1.2-2.5 m is never ambiguous. ``height_mm`` instead
  rescales the rig to a given standing height (files of unknown unit, a subject of known
  height).
- **World frame.** z up, and the rig's rest pose facing ``+y`` with ``+x`` the subject's right,
  the body frame of :meth:`fusepose.Skeleton.rest_pose`. The file's up and forward axes are
  ``up`` / ``forward`` (signed axes such as ``"+y"``) or found with ``"auto"``: up is the axis
  from the root to the joint whose name contains ``head`` in the rest pose (``+y`` without one,
  the BVH custom), the subject's right is the mean of the ``right``-named joints minus the mean of
  the ``left``-named ones (also ``R``/``L`` followed by a capital, as in ``RHipJoint``), and
  forward is ``up x right`` (``+z`` for a y-up rig without side names). A fixed rotation
  ``world_from_file`` is then folded into the root, so CMU (y up, facing +z) becomes
  ``(x, y, z) -> (-x, z, y)``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from fusepose.data._bvh_parse import BvhFormatError, Joint, parse_hierarchy, parse_motion
from fusepose.rotations import quat_apply, quat_canonical, quat_mul, rotmat_to_quat
from fusepose.skeleton import Skeleton

#: Length units, in millimetres per file unit.
UNITS: dict[str, float] = {
    "mm": 1.0,
    "cm": 10.0,
    "inch": 25.4,
    "cmu": 25.4 / 0.45,
    "m": 1000.0,
}

#: Units of recognised rigs: (joint names that must all be present, unit name); ``"height"``:
#: no known unit, the rig is scaled to :data:`TYPICAL_HEIGHT_MM` (its rest-pose height).
RIG_UNITS: tuple[tuple[frozenset[str], str], ...] = (
    (frozenset({"lhipjoint", "rhipjoint"}), "cmu"),
    (frozenset({"spine3", "lefthandend", "righthandend"}), "height"),
)

#: Standing height (mm) of a rig of unknown unit under ``scale_to_mm="auto"``.
TYPICAL_HEIGHT_MM = 1700.0
# Standard capture rates, NTSC variants included; a frame time printed to d decimals that rounds
# to one of these is read as that rate (``.0083333`` -> 120, ``0.008342`` -> 120000 / 1001).
_RATES = tuple(
    r
    for base in (24, 25, 30, 48, 50, 60, 100, 120, 200, 240, 250, 480, 500, 1000)
    for r in (float(base), base * 1000.0 / 1001.0)
)
_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class BvhMotion:
    """One BVH file after units, world frame and forward kinematics.

    ``J`` counts the file's joints *and* its End Sites (named ``<parent>_end``, no channels,
    orientation of their parent), in the file's order (parents first). ``T`` is the frame count.

    Attributes:
        path: the file read.
        names, parents: the rig's tree (root's parent -1).
        end_site: which entries are End Sites.
        channels: each joint's channel names as written (``()`` for End Sites).
        offsets: ``(J, 3)`` mm, each joint's OFFSET in its parent segment's frame (file axes).
        positions: ``(T, J, 3)`` mm, joint positions in the z-up world.
        rotations: ``(T, J, 4)`` xyzw, world-from-segment orientation of each joint's segment
            (twist included, ``w >= 0``); an End Site has its parent's.
        fps: frames per second (see :func:`read_bvh` for rounding).
        scale_to_mm: the unit factor applied; ``unit`` its preset name, ``"custom"`` for a
            number, ``"height"`` when rescaled by ``height_mm``.
        world_from_file: ``(4,)`` xyzw, the fixed rotation from file axes to the world.
    """

    path: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    end_site: tuple[bool, ...]
    channels: tuple[tuple[str, ...], ...]
    offsets: torch.Tensor
    positions: torch.Tensor
    rotations: torch.Tensor
    fps: float
    scale_to_mm: float
    unit: str
    world_from_file: torch.Tensor

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]

    def index(self, name: str) -> int:
        """Index of a joint by name, exact or else case-insensitive."""
        if name in self.names:
            return self.names.index(name)
        low = [n.lower() for n in self.names]
        if name.lower() in low:
            return low.index(name.lower())
        raise ValueError(f"{self.path}: no joint {name!r}; the rig has {list(self.names)}")

    @cached_property
    def skeleton(self) -> Skeleton:
        """The full rig as a :class:`fusepose.Skeleton` (no rest directions)."""
        return Skeleton(names=self.names, parents=self.parents)

    def rest_positions(self) -> torch.Tensor:
        """Joint positions ``(J, 3)`` mm of the rig's rest pose (all channels zero), root at 0,
        in the world frame."""
        off = quat_apply(self.world_from_file.to(self.offsets), self.offsets)
        off[self.parents.index(-1)] = 0.0
        return self.skeleton.chain_sum(off)

    @property
    def standing_height(self) -> float:
        """Height in mm of the rest pose, lowest to highest point (End Sites included).

        The rig's own rest pose: the cgspeed CMU rigs splay the legs by about 20 degrees there,
        so this reads 3-5 % under the subject's upright height.
        """
        z = self.rest_positions()[:, 2]
        return float(z.max() - z.min())


def _rate(frame_time: str) -> float:
    """Frames per second from the frame time as written, snapped to the nearest standard rate
    when the frame time has at least 4 decimals and that rate rounds to it."""
    dt = float(frame_time)
    decimals = len(frame_time.partition(".")[2].strip())
    nearest = min(_RATES, key=lambda r: abs(1.0 / r - dt))
    if decimals >= 4 and abs(1.0 / nearest - dt) <= 0.5 * 10.0 ** (-decimals) + 1e-12:
        return nearest
    return 1.0 / dt


def _axis(spec: str, what: str) -> np.ndarray:
    s = spec.strip().lower()
    sign = -1.0 if s.startswith("-") else 1.0
    s = s.lstrip("+-")
    if s not in _AXES:
        raise ValueError(f"{what} must be a signed axis ('+y', '-z', ...) or 'auto'; got {spec!r}")
    v = np.zeros(3)
    v[_AXES[s]] = sign
    return v


def _snap(v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    k = int(np.argmax(np.abs(v)))
    out[k] = math.copysign(1.0, v[k])
    return out


def _side(name: str) -> int:
    """+1 for a right-side name, -1 for a left-side one, 0 otherwise."""
    low = name.lower()
    if "right" in low or (len(name) > 1 and name[0] == "R" and name[1].isupper()):
        return 1
    if "left" in low or (len(name) > 1 and name[0] == "L" and name[1].isupper()):
        return -1
    return 0


def _world_from_file(joints: list[Joint], rest: np.ndarray, up: str, forward: str) -> np.ndarray:
    """Rotation matrix (3, 3) taking file axes to the z-up, rest-facing-+y world."""
    names = [j.name.lower() for j in joints]
    if up == "auto":
        heads = [i for i, n in enumerate(names) if "head" in n and not joints[i].end_site]
        u = _snap(rest[heads[0]] - rest[0]) if heads else np.array([0.0, 1.0, 0.0])
    else:
        u = _axis(up, "up")
    if forward == "auto":
        side = np.array([_side(j.name) for j in joints], dtype=np.float64)
        right = np.zeros(3)
        if (side > 0).any() and (side < 0).any():
            right = rest[side > 0].mean(0) - rest[side < 0].mean(0)
        right = right - right.dot(u) * u
        if np.linalg.norm(right) > 1e-9:
            f = _snap(np.cross(u, _snap(right)))
        else:
            f = np.array([0.0, 0.0, 1.0]) if u[1] != 0 else np.array([0.0, 1.0, 0.0])
    else:
        f = _axis(forward, "forward")
    if abs(f.dot(u)) > 0.5:
        raise ValueError(f"forward axis {f.tolist()} is not perpendicular to up {u.tolist()}")
    return np.stack([np.cross(f, u), f, u])  # rows: world x (right), y (forward), z (up)


def _scale(
    spec: float | str, height: float, names: list[str], height_mm: float | None, path: str
) -> tuple[float, str]:
    if height_mm is not None:
        if not (height_mm > 0 and height > 0):
            raise ValueError(f"{path}: height_mm must be positive and the rig of non-zero height")
        return float(height_mm) / height, "height"
    if isinstance(spec, str):
        if spec == "auto":
            low = {n.lower() for n in names}
            for signature, unit in RIG_UNITS:
                if signature <= low:
                    if unit == "height":
                        return _scale(spec, height, names, TYPICAL_HEIGHT_MM, path)
                    return UNITS[unit], unit
            if not height > 0:
                raise ValueError(f"{path}: cannot guess the units of a flat rig; pass scale_to_mm")
            unit = min(UNITS, key=lambda u: abs(math.log(height * UNITS[u] / TYPICAL_HEIGHT_MM)))
            return UNITS[unit], unit
        if spec not in UNITS:
            raise ValueError(
                f"scale_to_mm must be a number, 'auto' or one of {sorted(UNITS)}; got {spec!r}"
            )
        return UNITS[spec], spec
    if not float(spec) > 0:
        raise ValueError(f"scale_to_mm must be positive, got {spec}")
    return float(spec), "custom"


def _local_rotations(joints: list[Joint], frames: torch.Tensor) -> list[torch.Tensor | None]:
    """Per joint ``(T, 4)`` from its rotation channels (intrinsic, in the listed order).

    The same as ``roma.euler_to_unitquat(order, angles, degrees=True)`` per joint (an intrinsic
    ``"ZXY"`` is ``q_z q_x q_y``), batched: every channel's elementary quaternion at once, then
    one product per channel position over all joints with that many rotation channels.
    """
    cols, axes, per_joint, col = [], [], [], 0
    for j in joints:
        mine = []
        for k, c in enumerate(j.channels):
            if c.endswith("rotation"):
                mine.append(len(cols))
                cols.append(col + k)
                axes.append(_AXES[c[0].lower()])
        per_joint.append(mine)
        col += len(j.channels)
    out: list[torch.Tensor | None] = [None] * len(joints)
    if not cols:
        return out
    half = torch.deg2rad(frames[:, cols]) * 0.5  # (T, R)
    onehot = torch.nn.functional.one_hot(torch.tensor(axes), 3).to(frames)  # (R, 3)
    elem = torch.cat([onehot * torch.sin(half)[..., None], torch.cos(half)[..., None]], dim=-1)
    for n in sorted({len(m) for m in per_joint if m}):
        group = [k for k, m in enumerate(per_joint) if len(m) == n]
        idx = torch.tensor([per_joint[k] for k in group])  # (G, n)
        q = elem[:, idx[:, 0]]
        for i in range(1, n):
            q = quat_mul(q, elem[:, idx[:, i]])
        for g, k in enumerate(group):
            out[k] = q[:, g]
    return out


def _translations(joints: list[Joint], frames: torch.Tensor, scale: float) -> list[torch.Tensor]:
    """Per joint ``(T, 3)`` translation in the parent frame, mm."""
    out, col = [], 0
    for j in joints:
        t = frames.new_tensor(j.offset).mul(scale)[None].expand(frames.shape[0], 3).clone()
        for k, c in enumerate(j.channels):
            if c.endswith("position"):
                t[:, _AXES[c[0].lower()]] = frames[:, col + k] * scale
        out.append(t)
        col += len(j.channels)
    return out


#: Frames whose forward kinematics run at once (float64 intermediates of a few MB each).
FRAME_CHUNK = 8192


def _read_file(path: str) -> tuple[list[Joint], np.ndarray, str, np.ndarray]:
    """The joints, the frames ``(T, C)`` and the frame time of a BVH file, streamed: only the
    HIERARCHY lines are kept as text, the frame lines are converted as they are read."""
    try:
        size = os.path.getsize(path)
        fh = open(path, encoding="utf-8", errors="replace")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise BvhFormatError(path, 0, "no such file") from None
    except IsADirectoryError:
        raise BvhFormatError(path, 0, "is a directory, not a BVH file") from None
    with fh:
        head: list[str] = []
        read = 0
        for line in fh:
            read += len(line)
            head.append(line.rstrip("\n"))
            if line.strip() == "MOTION":
                break
        else:
            raise BvhFormatError(path, len(head), "no MOTION section")
        joints = parse_hierarchy(head, len(head) - 1, path)
        n_channels = sum(len(j.channels) for j in joints)
        lines = (t.rstrip("\n") for t in fh)
        data, frame_time, line_of = parse_motion(
            lines, len(head) + 1, n_channels, path, max_bytes=max(size - read, 0)
        )
    return joints, data, frame_time, line_of


def _forward(
    joints: list[Joint], frames: torch.Tensor, w: torch.Tensor, scale: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The file's forward kinematics of ``frames (T, C)``: positions ``(T, J, 3)`` mm and global
    rotations ``(T, J, 4)``, in the world frame ``w``."""
    local = _local_rotations(joints, frames)
    trans = _translations(joints, frames, scale)
    glob: list[torch.Tensor] = []
    pos: list[torch.Tensor] = []
    for k, (q, t) in enumerate(zip(local, trans, strict=True)):
        parent = joints[k].parent
        if parent < 0:
            qw = w.expand(frames.shape[0], 4)
            glob.append(qw if q is None else quat_mul(qw, q))
            pos.append(quat_apply(qw, t))
        else:
            qp = glob[parent]
            glob.append(qp if q is None else quat_mul(qp, q))
            pos.append(pos[parent] + quat_apply(qp, t))
    return torch.stack(pos, dim=1), torch.stack(glob, dim=1)


def read_bvh(
    path: str | Path,
    scale_to_mm: float | str = "auto",
    up: str = "auto",
    forward: str = "auto",
    fps: float | None = None,
    height_mm: float | None = None,
    dtype: torch.dtype = torch.float32,
) -> BvhMotion:
    """Read a BVH file and run its forward kinematics.

    Args:
        path: the ``.bvh`` file.
        scale_to_mm: millimetres per file unit, a name of :data:`UNITS`, or ``"auto"`` (see the
            module docstring).
        up, forward: the file's up axis and the rest pose's facing direction as signed axes
            (``"+y"``, ``"-z"``, ...), or ``"auto"``.
        fps: frame rate override; else ``1 / Frame Time``, snapped to a standard rate when the
            printed frame time rounds to it (``0.008342`` s -> 119.88 Hz).
        height_mm: if given, ignore ``scale_to_mm`` and scale the rig so that its rest-pose
            standing height (:attr:`BvhMotion.standing_height`) is this many mm.
        dtype: floating dtype of the tensors (the kinematics run in float64).

    Returns:
        :class:`BvhMotion` with positions ``(T, J, 3)`` mm and rotations ``(T, J, 4)``.

    Raises:
        BvhFormatError: malformed file, naming file and line.
    """
    path = str(path)
    if fps is not None and not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    joints, data, frame_time, line_of = _read_file(path)
    parents = [j.parent for j in joints]
    offsets = np.array([j.offset for j in joints], dtype=np.float64)
    rest = offsets.copy()
    rest[0] = 0.0
    with np.errstate(over="ignore", invalid="ignore"):  # absurd offsets: refused below
        for k in range(1, len(joints)):
            rest[k] += rest[parents[k]]
        world = _world_from_file(joints, rest, up, forward)
        height = float(np.ptp(rest @ world[2]))
    scale, unit = _scale(scale_to_mm, height, [j.name for j in joints], height_mm, path)

    with np.errstate(over="ignore"):
        offsets_mm = torch.from_numpy(offsets * scale).to(dtype)
    huge = (~torch.isfinite(offsets_mm).all(-1)).nonzero()
    if len(huge):
        raise BvhFormatError(
            path, joints[int(huge[0, 0])].line, "OFFSET too large: it overflows once in millimetres"
        )
    w = rotmat_to_quat(torch.from_numpy(world))
    T, J = data.shape[0], len(joints)
    positions = torch.empty(T, J, 3, dtype=dtype)
    rotations = torch.empty(T, J, 4, dtype=dtype)
    for start in range(0, T, FRAME_CHUNK):  # float64 kinematics a chunk at a time
        frames = torch.from_numpy(data[start : start + FRAME_CHUNK])
        pos, glob = _forward(joints, frames, w, scale)
        bad = (~torch.isfinite(pos.to(dtype)).all(-1).all(-1)).nonzero()
        if len(bad):  # finite values whose kinematics overflow (1e308 in a position channel)
            raise BvhFormatError(
                path,
                int(line_of[start + int(bad[0, 0])]),
                "values too large: the joint positions overflow",
            )
        positions[start : start + FRAME_CHUNK] = pos.to(dtype)
        rotations[start : start + FRAME_CHUNK] = quat_canonical(glob).to(dtype)
    del data
    return BvhMotion(
        path=path,
        names=tuple(j.name for j in joints),
        parents=tuple(parents),
        end_site=tuple(j.end_site for j in joints),
        channels=tuple(j.channels for j in joints),
        offsets=offsets_mm,
        positions=positions,
        rotations=rotations,
        fps=float(fps) if fps is not None else _rate(frame_time),
        scale_to_mm=scale,
        unit=unit,
        world_from_file=w.to(dtype),
    )
