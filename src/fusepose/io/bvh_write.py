"""BVH files of a fused skeleton, in the conventions of Blender's BVH importer.

The hierarchy is the skeleton's tree with its rest T-pose as the ``OFFSET`` s: each joint's node
sits at the joint and turns its child bones. A joint with several children (a root with hips and
spine, a neck with head and shoulders) turns one of them itself (the child with the largest
subtree) and each other through a zero-offset helper node ``<joint>_to_<child>``, so every bone
keeps its own rotation and the file reproduces the joint positions exactly (bone lengths are the
rest pose's). A leaf ends in an ``End Site`` a fifth of its bone further on.

Axes and units: by default the file is Y up with BVH ``(X, Y, Z) = world (x, z, -y)`` of a z-up
world, so that Blender's importer (defaults: forward ``-Z``, up ``Y``) puts the capture back in
its world frame; ``unit`` is ``"cm"`` (import with scale 0.01), ``"m"`` (scale 1) or ``"mm"``.
``fusepose.read_bvh(path, scale_to_mm=unit, up="+y", forward="-z")`` reads the world back.
Channels are ``Xposition Yposition Zposition`` on the root and ``Zrotation Xrotation Yrotation``
on every joint (intrinsic, degrees).
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import roma
import torch

from fusepose.io.atomic import atomic_write_text
from fusepose.kinematics import inverse_kinematics
from fusepose.rotations import quat_apply, quat_conj, quat_mul
from fusepose.skeleton import Skeleton

#: Millimetres per file unit.
BVH_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_DECIMALS = {"mm": 6, "cm": 7, "m": 9}
_EULER = "ZXY"
_CHANNELS = "Zrotation Xrotation Yrotation"
_FILE_FROM_Z_UP = (0.5**0.5, 0.0, 0.0, -(0.5**0.5))  # -90 deg about x: (x, y, z) -> (x, z, -y)


@dataclass(frozen=True)
class _Node:
    name: str
    parent: int  # node index, -1 for the root
    offset: tuple[float, float, float]  # world mm, rest pose
    bone: int  # the skeleton joint whose G this node takes
    end: tuple[float, float, float] | None = None  # End Site offset, world mm


def _nodes(skeleton: Skeleton, rest_bones: torch.Tensor) -> tuple[list[_Node], list[int]]:
    """The BVH nodes (parents first) and, per skeleton joint, its node."""
    children = skeleton.children
    size = [len(skeleton.descendants(j)) for j in range(skeleton.num_joints)]
    nodes: list[_Node] = []
    where = [-1] * skeleton.num_joints
    zero = (0.0, 0.0, 0.0)

    def add(j: int, parent: int, offset: tuple[float, float, float]) -> None:
        kids = children[j]
        if not kids:
            where[j] = len(nodes)
            end = tuple(0.2 * float(v) for v in rest_bones[j])
            nodes.append(_Node(skeleton.names[j], parent, offset, j, end))
            return
        main = max(kids, key=lambda c: size[c])
        where[j] = me = len(nodes)
        nodes.append(_Node(skeleton.names[j], parent, offset, main))
        for c in kids:
            off = tuple(float(v) for v in rest_bones[c])
            if c == main:
                add(c, me, off)
            else:
                helper = len(nodes)
                nodes.append(_Node(f"{skeleton.names[j]}_to_{skeleton.names[c]}", me, zero, c))
                add(c, helper, off)

    add(skeleton.root, -1, zero)
    return nodes, where


def _filled(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(T, N, C)`` with NaN rows -> each row held from the last finite one (the first finite
    one before it); never-finite entries stay NaN. Also returns ``(T, N)`` filled."""
    ok = torch.isfinite(x).all(-1)
    T = x.shape[0]
    idx = torch.arange(T)[:, None].expand(ok.shape)
    last = torch.where(ok, idx, -1).cummax(0).values
    first = torch.where(ok, idx, T).flip(0).cummin(0).values.flip(0)
    src = torch.where(last >= 0, last, first).clamp(max=T - 1)
    out = torch.gather(x, 0, src[..., None].expand(x.shape))
    return out, ~ok


def write_bvh(
    path: str | PathLike[str],
    positions: torch.Tensor,
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    fps: float,
    global_rotations: torch.Tensor | None = None,
    unit: str = "cm",
    y_up: bool = True,
) -> Path:
    """Write a capture as BVH (module docstring for the layout).

    Args:
        positions: ``(T, J, 3)`` world mm; only the root is written as a position, the other
            joints follow from the rotations on the rest pose.
        rest_pose: ``(J, 3)`` mm, the subject's T-pose (facing ``+y`` of the world).
        skeleton: the ``J``-joint tree.
        fps: frames per second (``Frame Time`` = 1 / fps).
        global_rotations: ``(T, J, 4)`` xyzw ``G_j`` of each bone; canonical IK of ``positions``
            when None (twist-free).
        unit: ``"cm"``, ``"m"`` or ``"mm"``.
        y_up: the Blender-importer axes above; False keeps the world's own (z-up) axes.

    A rotation or root position missing in a frame (NaN) is held from the last frame that had
    it (the first such frame before it); one never seen is the identity (root at the origin).
    """
    if unit not in BVH_UNITS:
        raise ValueError(f"unit must be one of {sorted(BVH_UNITS)}, got {unit!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    J = skeleton.num_joints
    if positions.ndim != 3 or positions.shape[1:] != (J, 3) or rest_pose.shape != (J, 3):
        raise ValueError(
            f"positions must be (T, {J}, 3) and rest_pose ({J}, 3), got "
            f"{tuple(positions.shape)} and {tuple(rest_pose.shape)}"
        )
    p = positions.detach().to(torch.float64).cpu()
    rest = rest_pose.detach().to(torch.float64).cpu()
    if global_rotations is None:
        _, G = inverse_kinematics(p, rest, skeleton, return_global=True)
    else:
        G = global_rotations.detach().to(torch.float64).cpu()
    parents = torch.tensor([max(q, 0) for q in skeleton.parents])
    rest_bones = rest - rest[parents]
    nodes, _ = _nodes(skeleton, rest_bones)
    ident = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    Q, _ = _filled(G[:, [n.bone for n in nodes]])
    Q = torch.where(torch.isfinite(Q), Q, ident)
    Qp = torch.cat([ident.expand(len(p), 1, 4), Q], dim=1)[:, [n.parent + 1 for n in nodes]]
    local = quat_mul(quat_conj(Qp), Q)
    root, _ = _filled(p[:, skeleton.root][:, None])
    root = root[:, 0].nan_to_num(0.0)
    c = torch.tensor(_FILE_FROM_Z_UP if y_up else (0.0, 0.0, 0.0, 1.0), dtype=torch.float64)
    local = quat_mul(quat_mul(c, local), quat_conj(c))
    euler = roma.unitquat_to_euler(
        _EULER, (local / local.norm(dim=-1, keepdim=True)).reshape(-1, 4), degrees=True
    ).reshape(len(p), -1)
    scale = BVH_UNITS[unit]
    root = quat_apply(c, root) / scale
    d = _DECIMALS[unit]

    def vec(v: tuple[float, float, float]) -> str:
        w = quat_apply(c, torch.tensor(v, dtype=torch.float64)) / scale
        return " ".join(f"{float(x):.{d}f}" for x in w)

    kids: list[list[int]] = [[] for _ in nodes]
    for i, n in enumerate(nodes[1:], start=1):
        kids[n.parent].append(i)
    lines = ["HIERARCHY"]

    def emit(i: int, pad: str) -> None:
        n = nodes[i]
        chans = f"6 Xposition Yposition Zposition {_CHANNELS}" if n.parent < 0 else f"3 {_CHANNELS}"
        lines.extend(
            [
                pad + ("ROOT " if n.parent < 0 else "JOINT ") + n.name,
                pad + "{",
                pad + f"  OFFSET {vec(n.offset)}",
                pad + f"  CHANNELS {chans}",
            ]
        )
        for k in kids[i]:
            emit(k, pad + "  ")
        if n.end is not None:
            lines.extend(
                [pad + "  End Site", pad + "  {", pad + f"    OFFSET {vec(n.end)}", pad + "  }"]
            )
        lines.append(pad + "}")

    emit(0, "")
    lines += ["MOTION", f"Frames: {len(p)}", f"Frame Time: {1.0 / fps:.10f}"]
    motion = torch.cat([root, euler], dim=-1).tolist()
    lines += [
        " ".join(f"{v:.{d}f}" for v in row[:3]) + " " + " ".join(f"{v:.8f}" for v in row[3:])
        for row in motion
    ]
    return atomic_write_text(path, "\n".join(lines) + "\n")
