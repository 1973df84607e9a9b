"""Simulated 2D joint detections per view, with a stated error model (see ``docs/studio.md``).

The studio replaces a heatmap network (ResNet + deconvolution head, soft-argmax, as in the paper
and in Iskakov et al.) by a model of how such a network errs. For joint ``j`` in view ``v`` at frame
``t``, with ``u`` the projection of the joint (lens distortion included, image pixels):

1. **Input crop.** The network sees a person-centred square crop (the joints' bounding box, its
   longer side grown by ``crop_margin``) resized to ``crop_size`` px (320). Every error below is in
   *crop pixels*: a network errs in its own input resolution, so errors scale with the person's
   apparent size (a far camera gives larger image-space errors).
2. **Visible joints.** The network's belief is ``u + e`` with ``e`` Gaussian, standard deviation
   per joint type (``joint_sigma``: ~0.5 crop px for the pelvis and hips, 3-3.8 for shoulders,
   knees, ankles, neck and head, 4.8-5.6 for elbows and wrists, whose image landmarks are vague;
   distal joints err more than proximal ones, as in the paper's Table III), stretched along the
   joint's own projected bone (``along_limb`` times the across-bone error, RMS kept: a keypoint's
   place along a limb is ambiguous, the limb's edges pin it across; this is the bone stretch of
   heatmap estimates the paper's Fig. 7 shows), correlated over ``correlation_s`` seconds (a network's error follows the slowly changing
   appearance), plus motion blur along the joint's image velocity over the shutter time
   ``exposure_s`` (fast wrists and ankles smear; a time in seconds, so a motion filmed only every
   n-th frame, as the studio's splits, blurs as much as at its full rate), plus a rare gross outlier
   (``visible_outlier_prob``, Gaussian of ``visible_outlier_sigma``). Unusual poses are harder
   for a network trained mostly on upright people: the noise (and the occluded scale below) is
   multiplied by ``1 + pose_gain * novelty_t``, :func:`pose_novelty` (0 upright, arms and legs
   hanging; ~0.1 walking, ~0.15 acting, ~0.35 freestyle), which reproduces the paper's ordering of
   the baseline by sequence (walking < acting < freestyle).
3. **Occluded joints** (:func:`~fusepose.data.synthetic.body.self_occlusion`: another body part's
   capsule crosses the sight line) are guessed from context: a bivariate Student-t error
   (``occluded_dof`` degrees of freedom, scale ``occluded_scale``) - mostly moderate, sometimes far
   off - and with probability ``lr_swap_prob`` a left/right confusion: the estimate lands on the
   mirror joint's projection (with that error on top).
4. **Heatmap quantisation.** The estimate is read on the heatmap grid (stride ``heatmap_stride`` in
   the crop): the position rounds to the nearest cell centre and soft-argmax recovers a fraction
   ``subcell_recovery`` of the offset to the true sub-cell position, with a sub-cell jitter
   ``subcell_jitter`` (cells). Without the other terms the error is at most
   ``(1 - subcell_recovery) * stride / 2`` crop px per axis.
5. **Image noise**: ``pixel_sigma`` image px (sub-pixel) of isotropic noise on every estimate.
6. **Confidence** ``sigmoid(conf_bias - conf_occluded * occluded - conf_error * |e| / s0 + n)``,
   ``|e|`` the crop-pixel error of steps 2-3 (not the swap: confusions are confident, as real ones
   are), ``s0`` = 1 crop px, ``n ~ N(0, conf_noise)``; joints projecting outside the image have
   their confidence scaled by ``outside_conf``. Informative (lower where occluded or badly off) but
   imperfect (noise; confident swaps; quantisation unseen).

Everything is vectorised over frames, views and joints and seeded (a ``torch.Generator``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch

from fusepose._checks import check_last_dims
from fusepose.cameras import Camera
from fusepose.data.synthetic.body import CapsuleBody, capsule_body, check_motion, self_occlusion
from fusepose.skeleton import Skeleton

# Joint types by name keyword (first match wins), for any skeleton's joint names.
JOINT_TYPES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("pelvis", ("root", "pelvis")), ("hip", ("hip",)), ("spine", ("belly", "spine")),
    ("neck", ("neck", "thorax")), ("head", ("nose", "head")), ("shoulder", ("sho",)),
    ("elbow", ("elb",)), ("wrist", ("wri",)), ("knee", ("kne",)), ("ankle", ("ank",)),
)

# Per joint type, crop px (320 px crop): calibrated so that confidence-weighted triangulation of
# the default rig lands on the paper's Total Capture baseline (benchmarks/studio_baseline_mpjpe.py).
_JOINT_SIGMA = {
    "pelvis": 0.5, "hip": 0.6, "spine": 0.8, "neck": 3.0, "head": 3.8, "shoulder": 3.1,
    "elbow": 4.8, "wrist": 5.6, "knee": 3.3, "ankle": 3.7,
}


@dataclass(frozen=True)
class DetectionConfig:
    """Parameters of the error model (module docstring); crop px unless named otherwise."""

    crop_size: int = 320
    heatmap_stride: int = 4
    crop_margin: float = 0.25
    subcell_recovery: float = 0.5
    subcell_jitter: float = 0.1
    pixel_sigma: float = 0.5
    joint_sigma: Mapping[str, float] = field(default_factory=lambda: dict(_JOINT_SIGMA))
    default_joint_sigma: float = 2.0
    pose_gain: float = 3.0
    along_limb: float = 2.0
    correlation_s: float = 0.1
    exposure_s: float = 0.5 / 60.0
    visible_outlier_prob: float = 0.005
    visible_outlier_sigma: float = 12.0
    occluded_scale: float = 6.0
    occluded_dof: int = 3
    lr_swap_prob: float = 0.1
    conf_bias: float = 3.0
    conf_occluded: float = 1.5
    conf_error: float = 0.25
    conf_noise: float = 0.5
    outside_conf: float = 0.2
    occlusion_margin_mm: float = 10.0

    def __post_init__(self) -> None:
        if self.crop_size <= 0 or self.heatmap_stride <= 0 or self.occluded_dof < 1:
            raise ValueError(
                f"crop_size, heatmap_stride and occluded_dof must be positive, got "
                f"{self.crop_size}, {self.heatmap_stride}, {self.occluded_dof}"
            )
        if self.exposure_s < 0:
            raise ValueError(f"exposure_s must be >= 0 seconds, got {self.exposure_s}")
        for name in ("visible_outlier_prob", "lr_swap_prob", "subcell_recovery"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass
class Detections:
    """Simulated detections of ``T`` frames in ``V`` views of ``J`` joints.

    Attributes:
        points: ``(T, V, J, 2)`` estimated joints, image pixels (distorted, as a network sees them).
        confidences: ``(T, V, J)`` in ``(0, 1)``.
        occluded: ``(T, V, J)`` bool, hidden by another body part.
        swapped: ``(T, V, J)`` bool, a left/right confusion.
        projections: ``(T, V, J, 2)`` true projections of the joints (pixels).
        boxes: ``(T, V, 4)`` the person crops ``(x0, y0, x1, y1)`` (outer edges, image pixels).
    """

    points: torch.Tensor
    confidences: torch.Tensor
    occluded: torch.Tensor
    swapped: torch.Tensor
    projections: torch.Tensor
    boxes: torch.Tensor


def joint_values(skeleton: Skeleton, table: Mapping[str, float], default: float) -> torch.Tensor:
    """``(J,)`` float64 per-joint values of a table keyed by joint type (:data:`JOINT_TYPES`)."""
    out = []
    for name in skeleton.names:
        low = name.lower()
        kind = next((k for k, keys in JOINT_TYPES if any(s in low for s in keys)), None)
        out.append(float(table.get(kind, default)) if kind is not None else default)
    return torch.tensor(out, dtype=torch.float64)


_UP_TYPES, _DOWN_TYPES = ("spine", "neck", "head"), ("knee", "ankle", "elbow", "wrist")


def pose_novelty(positions: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """How far each pose is from upright, ``(...)`` in ``[0, 2]`` from ``positions (..., J, 3)``.

    The mean over the trunk bones (spine, neck, head: neutral up) and the limb bones (thighs,
    calves, upper arms, forearms: neutral down) of ``1 - cos`` of the angle to the neutral
    direction, in the z-up world. Joints are typed by name (:data:`JOINT_TYPES`).
    """
    check_last_dims(positions, "positions", [skeleton.num_joints, 3])
    up = joint_values(skeleton, dict.fromkeys(_UP_TYPES, 1.0), 0.0).to(positions)
    down = joint_values(skeleton, dict.fromkeys(_DOWN_TYPES, 1.0), 0.0).to(positions)
    sign = up - down  # +1 neutral up, -1 neutral down, 0 not counted
    if not bool((sign != 0).any()):
        return positions.new_zeros(positions.shape[:-2])
    bones = skeleton.bone_vectors(positions)
    cos = bones[..., 2] / bones.norm(dim=-1).clamp_min(1e-9) * sign
    return ((1 - cos) * (sign != 0)).sum(-1) / (sign != 0).sum()


def person_boxes(uv: torch.Tensor, margin: float = 0.25, min_side: float = 32.0) -> torch.Tensor:
    """Square boxes ``(..., 4)`` ``(x0, y0, x1, y1)`` around the points ``uv (..., J, 2)``.

    Centred on the points' bounding box, side ``(1 + margin)`` times its longer side (at least
    ``min_side`` pixels).
    """
    check_last_dims(uv, "uv", [None, 2])
    lo, hi = uv.amin(dim=-2), uv.amax(dim=-2)
    centre = (lo + hi) / 2
    side = ((hi - lo).amax(dim=-1) * (1 + margin)).clamp_min(min_side)
    half = side[..., None] / 2
    return torch.cat([centre - half, centre + half], dim=-1)


def box_scale(boxes: torch.Tensor, crop_size: int) -> torch.Tensor:
    """Crop pixels per image pixel ``(...)`` of square ``boxes (..., 4)`` resized to ``crop_size``."""
    return crop_size / (boxes[..., 2] - boxes[..., 0])


def quantize_to_heatmap(
    uv: torch.Tensor,
    boxes: torch.Tensor,
    crop_size: int = 320,
    stride: int = 4,
    recovery: float = 0.5,
    jitter: torch.Tensor | None = None,
) -> torch.Tensor:
    """Read image points on the heatmap grid of their crop and map them back to image pixels.

    Args:
        uv: ``(..., J, 2)`` image pixels.
        boxes: ``(..., 4)`` square crops (:func:`person_boxes`).
        crop_size, stride: crop side in pixels, heatmap stride in crop pixels.
        recovery: fraction of the sub-cell offset kept (0: pure rounding to cell centres,
            1: no quantisation).
        jitter: optional ``(..., J, 2)`` sub-cell noise in heatmap cells.

    Returns:
        ``(..., J, 2)`` image pixels; without jitter within ``(1 - recovery) * stride / 2`` crop
        pixels of ``uv`` per axis.
    """
    s = box_scale(boxes, crop_size)[..., None, None]
    origin = boxes[..., None, :2]
    h = (uv - origin) * s / stride - 0.5  # heatmap cell coordinates (cell centres at integers)
    cell = torch.round(h)
    h_est = cell + recovery * (h - cell)
    if jitter is not None:
        h_est = h_est + jitter
    return (h_est + 0.5) * stride / s + origin


def _smooth_normal(shape: Sequence[int], sigma_frames: float, g: torch.Generator) -> torch.Tensor:
    """Unit-variance Gaussian noise ``(T, ...)`` correlated along the first axis (Gaussian kernel)."""
    T, rest = shape[0], tuple(shape[1:])
    if sigma_frames < 0.5:
        return torch.randn(*shape, generator=g, dtype=torch.float64)
    half = int(math.ceil(3 * sigma_frames))
    k = torch.exp(-0.5 * (torch.arange(-half, half + 1, dtype=torch.float64) / sigma_frames) ** 2)
    k = k / k.norm()
    n = math.prod(rest)
    white = torch.randn(n, 1, T + 2 * half, generator=g, dtype=torch.float64)
    out = torch.nn.functional.conv1d(white, k.view(1, 1, -1))  # (n, 1, T)
    return out.reshape(*rest, T).movedim(-1, 0)


def _along_limb(e: torch.Tensor, uv: torch.Tensor, skeleton: Skeleton, ratio: float) -> torch.Tensor:
    """Stretch ``e (T, V, J, 2)`` along each joint's own projected bone by ``ratio`` (RMS kept).

    A keypoint's place along a limb is ambiguous (the limb looks alike along its length) while the
    limb's edges pin it across: the along-bone error is ``ratio`` times the across-bone one.
    """
    if ratio == 1.0:
        return e
    bone = uv - uv[:, :, skeleton.parents_tensor()]
    length = torch.linalg.vector_norm(bone, dim=-1, keepdim=True)
    u = torch.where(length > 1e-9, bone / length.clamp_min(1e-9), torch.zeros_like(bone))
    along = (e * u).sum(-1, keepdim=True) * u
    across = e - along
    c = math.sqrt(2.0 / (1.0 + ratio * ratio))
    has_bone = length > 1e-9
    return torch.where(has_bone, c * (ratio * along + across), e)


def _mirror_index(skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """``(J,)`` index of each joint's mirror (itself if none) and ``(J,)`` bool has-a-mirror."""
    mirror = list(range(skeleton.num_joints))
    for a, b in skeleton.left_right or ():
        mirror[a], mirror[b] = b, a
    m = torch.tensor(mirror)
    return m, m != torch.arange(skeleton.num_joints)


def simulate_detections(
    positions: torch.Tensor,
    skeleton: Skeleton,
    cameras: Sequence[Camera],
    config: DetectionConfig | None = None,
    seed: int = 0,
    fps: float = 60.0,
    body: CapsuleBody | None = None,
) -> Detections:
    """Simulated 2D detections of a motion in every camera (error model: module docstring).

    Args:
        positions: ``(T, J, 3)`` joint positions, world mm.
        skeleton: the joint tree of ``positions`` (joint types by name, left/right pairs).
        cameras: ``V`` cameras (e.g. :func:`~fusepose.data.synthetic.rig.studio_rig`).
        config: error model parameters (:class:`DetectionConfig` defaults: calibrated so that
            confidence-weighted triangulation lands near the paper's AlgTri baseline).
        seed: seed of every random draw.
        fps: frame rate of ``positions`` (temporal correlation; image velocity for the motion
            blur, from consecutive frames ``1 / fps`` seconds apart).
        body: capsules for the occlusion test (default :func:`capsule_body` of ``skeleton``).

    Returns:
        :class:`Detections`, tensors in the dtype/device of ``positions``.
    """
    check_motion(positions, skeleton, cameras)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    cfg = config or DetectionConfig()
    body = body or capsule_body(skeleton)
    T, J, V = positions.shape[0], skeleton.num_joints, len(cameras)
    g = torch.Generator().manual_seed(int(seed))
    x = positions.detach().to(torch.float64).cpu()
    uv = torch.stack([c.to("cpu", torch.float64).project(x) for c in cameras], dim=1)  # (T,V,J,2)
    centres = torch.stack([c.to("cpu", torch.float64).center for c in cameras])
    occluded = self_occlusion(x, centres, body, cfg.occlusion_margin_mm)
    boxes = person_boxes(uv, cfg.crop_margin)
    scale = box_scale(boxes, cfg.crop_size)[..., None, None]  # crop px per image px

    # Visible-joint belief error, crop px: smooth per-joint noise, motion blur, rare outliers.
    sigma = joint_values(skeleton, cfg.joint_sigma, cfg.default_joint_sigma)[:, None]
    hard = (1 + cfg.pose_gain * pose_novelty(x, skeleton))[:, None, None, None]  # (T, 1, 1, 1)
    e = hard * sigma * _smooth_normal((T, V, J, 2), cfg.correlation_s * fps, g)
    e = _along_limb(e, uv, skeleton, cfg.along_limb)
    # Image velocity in px/s (frames 1/fps s apart) over the shutter time: the blur is the
    # camera's, the same whichever frames of the motion are filmed (not a fraction of the gap).
    velocity = torch.zeros_like(uv)
    velocity[1:] = (uv[1:] - uv[:-1]) * fps
    velocity[0] = velocity[1] if T > 1 else 0.0
    blur = cfg.exposure_s * (torch.rand(T, V, J, 1, generator=g, dtype=torch.float64) - 0.5)
    e = e + blur * velocity * scale
    outlier = torch.rand(T, V, J, 1, generator=g, dtype=torch.float64) < cfg.visible_outlier_prob
    e = e + outlier * cfg.visible_outlier_sigma * torch.randn(T, V, J, 2, generator=g,
                                                              dtype=torch.float64)
    # Occluded joints: bivariate Student-t (integer dof: chi-square from squared normals).
    chi2 = (torch.randn(T, V, J, cfg.occluded_dof, generator=g, dtype=torch.float64) ** 2).sum(-1)
    t_err = hard * cfg.occluded_scale * torch.randn(T, V, J, 2, generator=g, dtype=torch.float64)
    t_err = t_err / (chi2 / cfg.occluded_dof).sqrt()[..., None]
    e = torch.where(occluded[..., None], t_err, e)
    mirror, has_mirror = _mirror_index(skeleton)
    swap_draw = torch.rand(T, V, J, generator=g, dtype=torch.float64) < cfg.lr_swap_prob
    swapped = swap_draw & occluded & has_mirror
    target = torch.where(swapped[..., None], uv[:, :, mirror], uv)

    jitter = cfg.subcell_jitter * torch.randn(T, V, J, 2, generator=g, dtype=torch.float64)
    est = quantize_to_heatmap(target + e / scale, boxes, cfg.crop_size, cfg.heatmap_stride,
                              cfg.subcell_recovery, jitter)
    est = est + cfg.pixel_sigma * torch.randn(T, V, J, 2, generator=g, dtype=torch.float64)

    logit = (cfg.conf_bias - cfg.conf_occluded * occluded - cfg.conf_error * e.norm(dim=-1)
             + cfg.conf_noise * torch.randn(T, V, J, generator=g, dtype=torch.float64))
    conf = torch.sigmoid(logit)
    inside = torch.ones_like(conf, dtype=torch.bool)
    for v, cam in enumerate(cameras):  # V cameras, each with its own image size
        if cam.image_size is not None:
            w, h = cam.image_size
            u = uv[:, v]
            inside[:, v] = (u[..., 0] > -0.5) & (u[..., 0] < w - 0.5) & (u[..., 1] > -0.5) & (
                u[..., 1] < h - 0.5)
    conf = torch.where(inside, conf, conf * cfg.outside_conf)
    like = positions
    return Detections(
        points=est.to(like), confidences=conf.to(like), occluded=occluded.to(like.device),
        swapped=swapped.to(like.device), projections=uv.to(like), boxes=boxes.to(like),
    )
