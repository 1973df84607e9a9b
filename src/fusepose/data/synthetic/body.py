"""The capsule body of the synthetic studio: occlusion geometry and the renderer's shapes.

A body is a set of capsules (all points within a radius of a segment between two joints), each
with a body-part name and a colour. For ``totalcapture16`` and ``human36m17`` the capsules are
the bones with radii of a ~1.75 m adult plus two torso flanks (hip to shoulder on each side) that
give the trunk its width; any other skeleton gets one capsule per bone with a default radius.

Self-occlusion (:func:`self_occlusion`): joint ``j`` is hidden in the view of a camera centred at
``c`` when the segment ``c -> p_j`` passes through a capsule that does not contain ``p_j`` itself
(within ``margin_mm``). A capsule containing the joint is the joint's own flesh (the thigh for the
knee, the pelvis for the hip) and cannot hide it; every other capsule the sight line crosses lies
between the camera and the joint, since the line ends at the joint. Midline joints (those without a
left/right mirror: pelvis, spine, neck, head) lie inside the trunk, and a network places them from
the trunk's outline, so no capsule of a part they touch (trunk, pelvis, shoulders, head) hides
them (nor do the tops of the thighs hide the pelvis centre); limbs still do. The test is the exact
segment-segment distance, vectorised over frames x views x joints x capsules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose._checks import check_floating, check_last_dims
from fusepose.skeleton import Skeleton

# (joint a, joint b, radius mm, part); a == b would be a sphere.
_TC16 = (
    ("root", "belly", 125.0, "torso"), ("belly", "neck", 130.0, "torso"),
    ("lhip", "lsho", 75.0, "torso"), ("rhip", "rsho", 75.0, "torso"),
    ("root", "lhip", 95.0, "pelvis"), ("root", "rhip", 95.0, "pelvis"),
    ("neck", "nose", 95.0, "head"),
    ("neck", "lsho", 55.0, "left_shoulder"), ("neck", "rsho", 55.0, "right_shoulder"),
    ("lsho", "lelb", 45.0, "left_upper_arm"), ("rsho", "relb", 45.0, "right_upper_arm"),
    ("lelb", "lwri", 37.0, "left_forearm"), ("relb", "rwri", 37.0, "right_forearm"),
    ("lhip", "lkne", 72.0, "left_thigh"), ("rhip", "rkne", 72.0, "right_thigh"),
    ("lkne", "lank", 52.0, "left_calf"), ("rkne", "rank", 52.0, "right_calf"),
)
_H36M17 = (
    ("Pelvis", "Spine", 125.0, "torso"), ("Spine", "Thorax", 130.0, "torso"),
    ("LHip", "LSho", 75.0, "torso"), ("RHip", "RSho", 75.0, "torso"),
    ("Pelvis", "LHip", 95.0, "pelvis"), ("Pelvis", "RHip", 95.0, "pelvis"),
    ("Thorax", "Neck/Nose", 60.0, "neck"), ("Neck/Nose", "Head", 95.0, "head"),
    ("Thorax", "LSho", 55.0, "left_shoulder"), ("Thorax", "RSho", 55.0, "right_shoulder"),
    ("LSho", "LElb", 45.0, "left_upper_arm"), ("RSho", "RElb", 45.0, "right_upper_arm"),
    ("LElb", "LWri", 37.0, "left_forearm"), ("RElb", "RWri", 37.0, "right_forearm"),
    ("LHip", "LKnee", 72.0, "left_thigh"), ("RHip", "RKnee", 72.0, "right_thigh"),
    ("LKnee", "LAnk", 52.0, "left_calf"), ("RKnee", "RAnk", 52.0, "right_calf"),
)
_TABLES = {"totalcapture16": _TC16, "human36m17": _H36M17}
# Parts that never hide a joint beyond the rule above: the tops of the thighs are pelvis flesh.
_NEVER_HIDES = {"root": ("left_thigh", "right_thigh"), "Pelvis": ("left_thigh", "right_thigh")}

#: RGB in [0, 1] per part name (left parts cool, right parts warm, trunk grey-blue, head skin).
PART_COLOURS: dict[str, tuple[float, float, float]] = {
    "torso": (0.45, 0.50, 0.62), "pelvis": (0.35, 0.38, 0.48), "head": (0.93, 0.76, 0.62),
    "neck": (0.85, 0.68, 0.55),
    "left_shoulder": (0.20, 0.55, 0.85), "right_shoulder": (0.90, 0.45, 0.15),
    "left_upper_arm": (0.15, 0.45, 0.95), "right_upper_arm": (0.95, 0.35, 0.10),
    "left_forearm": (0.30, 0.80, 0.95), "right_forearm": (0.98, 0.75, 0.20),
    "left_thigh": (0.10, 0.65, 0.35), "right_thigh": (0.80, 0.15, 0.30),
    "left_calf": (0.45, 0.90, 0.45), "right_calf": (0.95, 0.45, 0.60),
}
_DEFAULT_COLOUR = (0.6, 0.6, 0.6)


@dataclass(frozen=True)
class CapsuleBody:
    """``C`` capsules on a skeleton's joints.

    Attributes:
        ends: ``(C, 2)`` long, the joint indices ``(a, b)`` of each capsule's axis.
        radii: ``(C,)`` float64 radii in mm.
        parts: ``C`` body-part names.
        colours: ``(C, 3)`` float32 RGB in ``[0, 1]``.
        exempt: ``(J, C)`` bool, capsules that never hide a joint (midline joints' own parts).
    """

    ends: torch.Tensor
    radii: torch.Tensor
    parts: tuple[str, ...]
    colours: torch.Tensor
    exempt: torch.Tensor

    @property
    def num_capsules(self) -> int:
        return int(self.ends.shape[0])

    def axes(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Capsule axis end points ``(..., C, 3)`` twice, from joint positions ``(..., J, 3)``."""
        return positions[..., self.ends[:, 0], :], positions[..., self.ends[:, 1], :]


def capsule_body(
    skeleton: Skeleton, radius_scale: float = 1.0, default_radius: float = 50.0
) -> CapsuleBody:
    """The capsule body of ``skeleton`` (built-in table for the presets, bones otherwise).

    Args:
        skeleton: the joint tree; the presets are recognised by their joint names.
        radius_scale: multiplies every radius (a slimmer or stouter subject).
        default_radius: mm, for the bones of a skeleton without a table.
    """
    rows: Sequence[tuple[str, str, float, str]] | None = None
    for table in _TABLES.values():
        if {n for a, b, _, _ in table for n in (a, b)} <= set(skeleton.names):
            rows = table
            break
    if rows is None:
        rows = [
            (skeleton.names[p], skeleton.names[j], default_radius, skeleton.names[j])
            for j, p in enumerate(skeleton.parents) if p != -1
        ]
    ends = torch.tensor([[skeleton.index(a), skeleton.index(b)] for a, b, _, _ in rows])
    radii = torch.tensor([r * radius_scale for _, _, r, _ in rows], dtype=torch.float64)
    parts = tuple(p for *_, p in rows)
    colours = torch.tensor([PART_COLOURS.get(p, _DEFAULT_COLOUR) for p in parts])
    paired = {j for pair in skeleton.left_right or () for j in pair}
    exempt = torch.zeros(skeleton.num_joints, len(parts), dtype=torch.bool)
    for j in range(skeleton.num_joints):
        if j in paired:
            continue
        touched = {parts[c] for c in range(len(parts)) if j in ends[c].tolist()}
        touched |= set(_NEVER_HIDES.get(skeleton.names[j], ()))
        exempt[j] = torch.tensor([p in touched for p in parts])
    return CapsuleBody(ends=ends, radii=radii, parts=parts, colours=colours, exempt=exempt)


def point_segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance ``(...)`` from points ``p (..., 3)`` to segments ``a -> b (..., 3)`` (broadcast)."""
    ab = b - a
    t = ((p - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)
    q = a + t.clamp(0, 1)[..., None] * ab
    return (p - q).norm(dim=-1)


def _distance_from_dots(a, b, c, e, f, rr) -> torch.Tensor:
    """Segment-segment distance from the dot products of ``d1 = q1 - p1``, ``d2 = q2 - p2`` and
    ``r = p1 - p2``: ``a = d1.d1, b = d1.d2, c = d1.r, e = d2.d2, f = d2.r, rr = r.r`` (broadcast)."""
    eps = 1e-12
    a_safe, e_safe = a.clamp_min(eps), e.clamp_min(eps)
    denom = a * e - b * b
    s = torch.where(denom > eps * a * e, ((b * f - c * e) / denom.clamp_min(eps)).clamp(0, 1), 0.0)
    t = (b * s + f) / e_safe
    s = torch.where(t < 0, (-c / a_safe).clamp(0, 1), torch.where(t > 1, ((b - c) / a_safe).clamp(0, 1), s))
    t = t.clamp(0, 1)
    s = torch.where(e <= eps, (-c / a_safe).clamp(0, 1), s)  # second segment a point
    t = torch.where(e <= eps, 0.0, t)
    s = torch.where(a <= eps, 0.0, s)  # first segment a point
    t = torch.where(a <= eps, (f / e_safe).clamp(0, 1), t)
    d2 = rr + s * s * a + t * t * e + 2 * s * c - 2 * t * f - 2 * s * t * b
    return d2.clamp_min(0).sqrt()


def segment_segment_distance(
    p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor
) -> torch.Tensor:
    """Smallest distance ``(...)`` between segments ``p1 -> q1`` and ``p2 -> q2`` (all ``(..., 3)``).

    Closest points by the clamped parametric solution (Ericson, *Real-Time Collision Detection*,
    5.1.9), degenerate (zero-length) segments included; every case is a ``torch.where``.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2

    def dot(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return (x * y).sum(-1)

    return _distance_from_dots(dot(d1, d1), dot(d1, d2), dot(d1, r), dot(d2, d2), dot(d2, r),
                               dot(r, r))


def self_occlusion(
    positions: torch.Tensor,
    camera_centres: torch.Tensor,
    body: CapsuleBody,
    margin_mm: float = 10.0,
    chunk_frames: int = 256,
) -> torch.Tensor:
    """Which joints a body part hides from each camera (see the module docstring).

    Args:
        positions: ``(T, J, 3)`` joint positions in world mm.
        camera_centres: ``(V, 3)`` camera centres in world mm (``Camera.center``).
        body: the capsules (:func:`capsule_body`).
        margin_mm: a capsule within this distance of the joint counts as containing it (so sight
            lines that graze the joint's own flesh do not count).
        chunk_frames: frames per block (memory bound, not a loop over frames on small inputs).

    Returns:
        ``(T, V, J)`` bool, True where the joint is occluded.
    """
    check_last_dims(positions, "positions", [None, 3])
    check_floating(positions, "positions")
    check_last_dims(camera_centres, "camera_centres", [3])
    if positions.ndim != 3 or camera_centres.ndim != 2:
        raise ValueError(
            f"positions must be (T, J, 3) and camera_centres (V, 3), got "
            f"{tuple(positions.shape)} and {tuple(camera_centres.shape)}"
        )
    cams = camera_centres.to(positions)[:, None, None, :]  # (V, 1, 1, 3)
    radii = body.radii.to(positions)
    out = []
    for start in range(0, positions.shape[0], chunk_frames):
        x = positions[start:start + chunk_frames]  # (t, J, 3)
        a, b = body.axes(x)  # (t, C, 3)
        own = point_segment_distance(x[:, :, None], a[:, None], b[:, None]) < radii + margin_mm
        own = own | body.exempt.to(own.device)
        # Sight lines cam -> joint against capsule axes a -> b, from factored dot products.
        d1 = x[:, None] - cams[None, :, 0]  # (t, V, J, 3)
        d2 = b - a  # (t, C, 3)
        r = cams[None, :, 0] - a[:, None]  # (t, V, C, 3)
        d = _distance_from_dots(  # (t, V, J, C)
            (d1 * d1).sum(-1)[..., None], torch.einsum("tvjk,tck->tvjc", d1, d2),
            torch.einsum("tvjk,tvck->tvjc", d1, r), (d2 * d2).sum(-1)[:, None, None],
            (d2[:, None] * r).sum(-1)[:, :, None], (r * r).sum(-1)[:, :, None],
        )
        out.append(((d < radii) & ~own[:, None]).any(-1))
    if not out:
        return torch.zeros(0, camera_centres.shape[0], positions.shape[1], dtype=torch.bool)
    return torch.cat(out)


def check_motion(positions: torch.Tensor, skeleton: Skeleton, cameras) -> None:
    """The argument checks shared by the detector and the renderer: ``positions (T, J, 3)``
    floating point and at least one camera; ``ValueError`` naming the argument otherwise."""
    check_floating(positions, "positions")
    if positions.ndim != 3 or positions.shape[1:] != (skeleton.num_joints, 3):
        raise ValueError(
            f"positions must be (T, J={skeleton.num_joints}, 3), got {tuple(positions.shape)}"
        )
    if len(cameras) == 0:
        raise ValueError("cameras must not be empty")
