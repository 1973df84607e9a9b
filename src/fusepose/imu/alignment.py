"""IMU calibration and alignment (paper III-B "IMUs", Eq. 5-6; docs/conventions.md "IMUs").

- Calibration, Total Capture form: the bone's world orientation
  ``q_bw = q_ref (x) q_sensor (x) q_bone^-1`` with ``q_ref`` the sensor-reference-to-world offset
  and ``q_bone`` the sensor-to-bone offset.
- Rotation relative to rest: ``G_j^imu = q_bw (x) q_rest_w^-1`` with ``q_rest_w`` the bone frame's
  world orientation in the rest pose.
- Alignment: bone vectors ``b_j^imu = G_j^imu r_j`` (NaiveFuse), local rotations
  ``L_j^imu = G_pa(j)^-1 G_j^imu`` (Eq. 6, KineFuse / AdaDeepFuse).

IMUs are attached to bones, and bone ``pa(j) -> j`` belongs to joint ``j``: an IMU set is a tuple
of joint indices. Missing readings are NaN quaternions (or a boolean mask turned into NaN).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import torch

from fusepose._checks import check_last_dims
from fusepose.rotations import quat_apply, quat_canonical, quat_conj, quat_conj_mul, quat_mul
from fusepose.skeleton import Skeleton

# Anatomical bone name -> owning joint, per preset (by its joint names).
_BONES = {
    "totalcapture16": {
        "right_thigh": "rkne",
        "right_calf": "rank",
        "left_thigh": "lkne",
        "left_calf": "lank",
        "left_upper_arm": "lelb",
        "left_forearm": "lwri",
        "right_upper_arm": "relb",
        "right_forearm": "rwri",
    },
    "human36m17": {
        "right_thigh": "RKnee",
        "right_calf": "RAnk",
        "left_thigh": "LKnee",
        "left_calf": "LAnk",
        "left_upper_arm": "LElb",
        "left_forearm": "LWri",
        "right_upper_arm": "RElb",
        "right_forearm": "RWri",
    },
}

#: The IMU sets of the paper (Table IV), by anatomical bone name.
IMU_SETS: dict[str, tuple[str, ...]] = {
    "limbs8": (
        "right_thigh",
        "right_calf",
        "left_thigh",
        "left_calf",
        "left_upper_arm",
        "left_forearm",
        "right_upper_arm",
        "right_forearm",
    ),
    "upper4": ("right_thigh", "left_thigh", "left_upper_arm", "right_upper_arm"),
    "lower4": ("right_calf", "left_calf", "left_forearm", "right_forearm"),
}


def _bone_table(skeleton: Skeleton) -> dict[str, str]:
    for preset, table in _BONES.items():
        if skeleton.names == Skeleton.preset(preset).names:
            return table
    return {}


def resolve_imu_joints(
    skeleton: Skeleton, spec: str | Sequence[str | int] = "limbs8"
) -> tuple[int, ...]:
    """Joint indices owning the IMU bones of ``spec``.

    Args:
        skeleton: the kinematic tree.
        spec: a set name (``"limbs8"``, ``"upper4"``, ``"lower4"``), or a list of anatomical bone
            names (``"left_forearm"``, for the presets), joint names or joint indices.

    Raises:
        ValueError: naming the bone the skeleton lacks, a root joint (which owns no bone) or a
        repeated bone.
    """
    table = _bone_table(skeleton)
    if isinstance(spec, str):
        if spec not in IMU_SETS:
            raise ValueError(
                f"unknown IMU set {spec!r}; choose one of {sorted(IMU_SETS)} or a list"
            )
        if not table:
            raise ValueError(
                f"IMU set {spec!r} is defined for the presets {sorted(_BONES)}; for a custom "
                "skeleton give the joints owning the IMU bones"
            )
        spec = IMU_SETS[spec]
    out = []
    for item in spec:
        if isinstance(item, str) and item in table:
            item = table[item]
        try:
            j = skeleton.index(item)
        except ValueError as err:
            raise ValueError(f"IMU bone {item!r}: {err}") from None
        if skeleton.parents[j] == -1:
            raise ValueError(f"IMU bone {item!r}: the root joint owns no bone")
        out.append(j)
    if len(set(out)) != len(out):
        raise ValueError(f"IMU bones repeat in {list(spec)}")
    return tuple(out)


def normalize_readings(
    q: torch.Tensor, name: str = "quaternions", tol: float = 1e-2
) -> torch.Tensor:
    """Unit-normalise quaternion readings ``(..., 4)``, warning when any is far from unit.

    NaN readings (missing) stay NaN. A zero quaternion is an error: it is no rotation at all.
    """
    norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    if norm.numel() == 0:
        return q / norm
    # One pass and one host sync for both checks; missing (NaN) readings count as unit.
    low, high = torch.stack(torch.aminmax(torch.nan_to_num(norm, nan=1.0, posinf=1.0))).tolist()
    if low == 0:
        raise ValueError(f"{name} contains a zero quaternion (no rotation); mark it missing (NaN)")
    worst = max(high - 1.0, 1.0 - low)
    if worst > tol:
        warnings.warn(
            f"{name} are not unit quaternions (|q| off by up to {worst:.3g}); normalising",
            stacklevel=2,
        )
    return q / norm


def calibrate(q_sensor: torch.Tensor, q_ref: torch.Tensor, q_bone: torch.Tensor) -> torch.Tensor:
    """Bone orientation in the world from raw sensor orientations (Eq. 5, Total Capture form).

    ``q_bw = q_ref (x) q_sensor (x) q_bone^-1``.

    Args:
        q_sensor: ``(..., K, 4)`` sensor orientations in the sensor's reference frame (xyzw).
        q_ref: ``(..., K, 4)`` sensor-reference-to-world offsets (broadcast, e.g. ``(K, 4)``).
        q_bone: ``(..., K, 4)`` sensor-to-bone offsets (broadcast).

    Returns:
        ``(..., K, 4)`` bone-to-world orientations, ``w >= 0``; NaN where the reading is NaN.
    """
    for x, n in ((q_sensor, "q_sensor"), (q_ref, "q_ref"), (q_bone, "q_bone")):
        check_last_dims(x, n, (4,))
    q_sensor = normalize_readings(q_sensor, "q_sensor")
    q_ref = normalize_readings(q_ref.to(q_sensor), "q_ref")
    q_bone = normalize_readings(q_bone.to(q_sensor), "q_bone")
    return quat_canonical(quat_mul(quat_mul(q_ref, q_sensor), quat_conj(q_bone)))


def relative_to_rest(q_bone_world: torch.Tensor, q_rest_world: torch.Tensor) -> torch.Tensor:
    """``G^imu = q_bw (x) q_rest_w^-1``: the bone's rotation relative to the rest pose.

    Args:
        q_bone_world: ``(..., K, 4)`` bone-to-world orientations from :func:`calibrate`.
        q_rest_world: ``(..., K, 4)`` the bone frames' world orientations in the rest pose.
    """
    check_last_dims(q_bone_world, "q_bone_world", (4,))
    check_last_dims(q_rest_world, "q_rest_world", (4,))
    return quat_canonical(quat_mul(q_bone_world, quat_conj(q_rest_world.to(q_bone_world))))


def average_quaternions(q: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Chordal mean of unit quaternions along ``dim`` (sign-invariant, ignoring NaN rows).

    The principal eigenvector of ``sum q q^T``; ``(..., N, ..., 4) -> (..., 4)``.
    """
    q = q.movedim(dim, -2)
    ok = torch.isfinite(q).all(-1, keepdim=True)
    q = torch.where(ok, q, torch.zeros_like(q))
    m = (q[..., :, None] * q[..., None, :]).sum(-3)
    _, vecs = torch.linalg.eigh(m)
    return quat_canonical(vecs[..., -1])


def sensor_to_bone_offsets(
    q_sensor_static: torch.Tensor,
    G_static: torch.Tensor,
    q_rest_world: torch.Tensor,
    q_ref: torch.Tensor | None = None,
) -> torch.Tensor:
    """Sensor-to-bone offsets ``q_bone`` from a short static calibration pose.

    The subject holds a known pose (a T-pose: ``G_static`` identity; an N-pose: arms down) for a
    few seconds. Eq. 5 with ``q_bw = G_static (x) q_rest_w`` solved for the offset:
    ``q_bone = (G_static q_rest_w)^-1 q_ref q_sensor``, averaged over the static frames.

    Args:
        q_sensor_static: ``(N, K, 4)`` raw readings during the static pose (NaN rows skipped).
        G_static: ``(K, 4)`` the bones' rotations relative to rest in that pose.
        q_rest_world: ``(K, 4)`` the bone frames' world orientations in the rest pose.
        q_ref: ``(K, 4)`` reference-to-world offsets; identity (sensor reference = world) if None.

    Returns:
        ``(K, 4)`` sensor-to-bone offsets, to pass to :func:`calibrate`.
    """
    check_last_dims(q_sensor_static, "q_sensor_static", (None, 4))
    K = q_sensor_static.shape[-2]
    check_last_dims(G_static, "G_static", (K, 4))
    check_last_dims(q_rest_world, "q_rest_world", (K, 4))
    q_s = normalize_readings(q_sensor_static, "q_sensor_static")
    if q_ref is None:
        q_ref = torch.zeros_like(q_s[0])
        q_ref[..., 3] = 1.0
    q_bw = quat_mul(G_static.to(q_s), q_rest_world.to(q_s))
    per_frame = quat_mul(quat_conj(q_bw), quat_mul(q_ref.to(q_s), q_s))
    return average_quaternions(per_frame, dim=0)


def imu_bone_vectors(
    imu_rotations: torch.Tensor, rest_pose: torch.Tensor, skeleton: Skeleton, imu_joints
) -> torch.Tensor:
    """IMU bone vectors ``b_j^imu = G_j^imu r_j`` (rest length): ``(..., K, 4) -> (..., K, 3)``."""
    joints = torch.tensor(skeleton.indices(imu_joints), device=imu_rotations.device)
    rest_bones = skeleton.bone_vectors(rest_pose.to(imu_rotations))[..., joints, :]
    return quat_apply(imu_rotations, rest_bones.expand(*imu_rotations.shape[:-1], 3))


def imu_local_rotations(
    imu_rotations: torch.Tensor, parent_rotations: torch.Tensor
) -> torch.Tensor:
    """Eq. 6: ``L_j^imu = G_pa(j)^-1 G_j^imu`` given the parents' global rotations
    ``(..., K, 4)``."""
    return quat_canonical(quat_conj_mul(parent_rotations, imu_rotations))


def readings_mask_to_nan(imu_rotations: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """NaN out readings where ``valid`` ``(..., K)`` is False (a dropped packet)."""
    if valid is None:
        return imu_rotations
    if valid.shape != imu_rotations.shape[:-1]:
        raise ValueError(
            f"imu_valid must have shape {tuple(imu_rotations.shape[:-1])}, got {tuple(valid.shape)}"
        )
    return torch.where(valid[..., None], imu_rotations, torch.nan)
