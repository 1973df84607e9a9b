"""A simulated IMU suit: raw sensor quaternions from ground-truth motion, read back through the
real calibration path (Eq. 5 in the Total Capture form, :mod:`fusepose.imu`).

Model, for IMU ``k`` on the bone owned by joint ``j`` (``T`` frames, ``K`` sensors):

- the bone's world orientation is ``q_bw = G_j (x) q_rest_w``, with ``G_j`` the ground-truth
  rotation relative to rest (twist included) and ``q_rest_w`` the bone frame's world orientation
  in the rest pose (:func:`rest_frames`: the frame whose x axis is the rest bone);
- each sensor sits on its segment with a fixed, random sensor-to-bone offset ``q_bone``
  (uniform over rotations) and reports its orientation in its own reference frame, related to the
  world by ``q_ref`` (a random heading and a small tilt, ``ref_tilt_deg``);
- the ideal reading inverts Eq. 5, ``q_sensor = q_ref^-1 (x) q_bw (x) q_bone``; the simulated one
  is ``Rz(d_k(t)) (x) q_sensor (x) exp(n_k(t))``: a heading drift ``d_k`` about the reference
  frame's vertical (a per-sensor linear trend plus a random walk, each contributing half the
  variance, RMS ``drift_deg_per_min`` after one minute and growing with time) and white noise
  ``n_k`` in the sensor frame (isotropic, RMS angle ``noise_deg``);
- reading back uses *estimated* offsets, the true ones turned by small random rotations (isotropic,
  RMS angle ``calibration_error_deg`` each): ``G^imu = relative_to_rest(calibrate(q_sensor,
  q_ref_est, q_bone_est), q_rest_w)``, exactly as for real data;
- dropouts: bursts of missing readings (mean ``dropout_burst_s`` long, starting at random so that
  a fraction ``dropout_rate`` of the readings is missing), NaN quaternions and ``valid = False``.

Defaults (:class:`ImuSuitConfig`): 1 degree of noise, 1 degree per minute of drift, 2 degrees of
calibration error, no dropouts. With them the IMU bone directions of the procedural motion are
typically about 2 degrees from the truth (measured on two-minute sequences of every kind, 8 limb
IMUs: median 1.9, mean 2.1, 95th percentile 4.6, maximum ~9 degrees), small as the
IMU-vs-ground-truth angles of the paper's Fig. 4 on Total Capture are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose.data.motion import MotionSequence
from fusepose.imu import calibrate, relative_to_rest, resolve_imu_joints
from fusepose.rotations import (
    quat_apply,
    quat_between,
    quat_canonical,
    quat_conj,
    quat_mul,
    rotvec_to_quat,
    vector_angle,
)
from fusepose.skeleton import Skeleton


@dataclass(frozen=True)
class ImuSuitConfig:
    """Error model of the simulated suit (angles in degrees, times in seconds).

    Attributes:
        noise_deg: RMS angle of the white noise rotation of each reading.
        drift_deg_per_min: RMS heading drift one minute after the start (0 at the start).
        calibration_error_deg: RMS angle by which each estimated offset (``q_ref``, ``q_bone``)
            differs from the true one.
        dropout_rate: expected fraction of missing readings per sensor (0 disables dropouts).
        dropout_burst_s: mean duration of a dropout burst.
        ref_tilt_deg: tilt of each sensor's reference frame from the world vertical (true offset,
            known to the calibration up to ``calibration_error_deg``).
    """

    noise_deg: float = 1.0
    drift_deg_per_min: float = 1.0
    calibration_error_deg: float = 2.0
    dropout_rate: float = 0.0
    dropout_burst_s: float = 0.2
    ref_tilt_deg: float = 1.0

    def __post_init__(self) -> None:
        for name in ("noise_deg", "drift_deg_per_min", "calibration_error_deg", "ref_tilt_deg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.dropout_rate < 1.0:
            raise ValueError(f"dropout_rate must be in [0, 1), got {self.dropout_rate}")
        if not self.dropout_burst_s > 0:
            raise ValueError(f"dropout_burst_s must be positive, got {self.dropout_burst_s}")


#: A suit without any error: the round trip through calibration returns the ground truth.
IDEAL_SUIT = ImuSuitConfig(0.0, 0.0, 0.0, 0.0, ref_tilt_deg=0.0)


@dataclass(frozen=True)
class ImuRecording:
    """Simulated raw IMU data of one sequence, with what a user needs to read it back.

    Attributes:
        joints: the ``K`` joints owning the IMU bones.
        names: their joint names.
        q_sensor: ``(T, K, 4)`` raw sensor orientations (xyzw) in each sensor's reference frame,
            NaN where dropped.
        valid: ``(T, K)`` bool, False where dropped.
        q_ref: ``(K, 4)`` *estimated* reference-to-world offsets (for :func:`fusepose.imu.calibrate`).
        q_bone: ``(K, 4)`` *estimated* sensor-to-bone offsets.
        q_rest_world: ``(K, 4)`` the bone frames' world orientations in the rest pose.
        fps: frames per second.
        true_q_ref, true_q_bone: ``(K, 4)`` the offsets the readings were made with.
        drift: ``(T, K)`` the heading drift in radians.
    """

    joints: tuple[int, ...]
    names: tuple[str, ...]
    q_sensor: torch.Tensor
    valid: torch.Tensor
    q_ref: torch.Tensor
    q_bone: torch.Tensor
    q_rest_world: torch.Tensor
    fps: float
    true_q_ref: torch.Tensor
    true_q_bone: torch.Tensor
    drift: torch.Tensor

    def read(self) -> torch.Tensor:
        """``G^imu`` ``(T, K, 4)``: the bones' rotations relative to rest, through Eq. 5 with the
        estimated offsets (:func:`fusepose.imu.calibrate`, :func:`fusepose.imu.relative_to_rest`);
        NaN where a reading is missing."""
        q_bw = calibrate(self.q_sensor, self.q_ref, self.q_bone)
        return relative_to_rest(q_bw, self.q_rest_world)


def rest_frames(skeleton: Skeleton, bone_lengths: torch.Tensor, joints: Sequence[int]) -> torch.Tensor:
    """World orientations ``(K, 4)`` of the bone frames in the rest pose: the minimal rotation
    taking ``+x`` onto each rest bone ``r_j`` (``bone_lengths`` ``(J,)`` mm)."""
    rest_bones = skeleton.bone_vectors(skeleton.rest_pose(bone_lengths))[list(joints)]
    x = torch.zeros_like(rest_bones)
    x[:, 0] = 1.0
    return quat_between(x, rest_bones)


def _random_rotvec(g: torch.Generator, shape: tuple[int, ...], rms_deg: float) -> torch.Tensor:
    """Isotropic Gaussian rotation vectors ``shape + (3,)`` whose angle has RMS ``rms_deg``."""
    scale = math.radians(rms_deg) / math.sqrt(3.0)
    return torch.randn(*shape, 3, generator=g, dtype=torch.float64) * scale


def _about_z(angle: torch.Tensor) -> torch.Tensor:
    return rotvec_to_quat(torch.stack([torch.zeros_like(angle)] * 2 + [angle], -1))


def _dropouts(g: torch.Generator, T: int, K: int, fps: float, cfg: ImuSuitConfig) -> torch.Tensor:
    """``(T, K)`` validity mask with bursts of dropouts covering about ``dropout_rate``."""
    if cfg.dropout_rate == 0.0:
        return torch.ones(T, K, dtype=torch.bool)
    mean_len = max(cfg.dropout_burst_s * fps, 1.0)
    p_start = -math.log1p(-cfg.dropout_rate) / mean_len  # Poisson coverage 1 - exp(-p L) = rate
    starts = torch.rand(T, K, generator=g, dtype=torch.float64) < p_start
    length = 1 + (torch.empty(T, K, dtype=torch.float64).exponential_(generator=g) * (mean_len - 1.0))
    ends = (torch.arange(T)[:, None] + length.long()).clamp(max=T)
    diff = torch.zeros(T + 1, K, dtype=torch.long)
    cols = torch.arange(K).expand(T, K)
    diff.index_put_((torch.arange(T)[:, None].expand(T, K)[starts], cols[starts]),
                    torch.ones(int(starts.sum()), dtype=torch.long), accumulate=True)
    diff.index_put_((ends[starts], cols[starts]),
                    -torch.ones(int(starts.sum()), dtype=torch.long), accumulate=True)
    return torch.cumsum(diff, 0)[:T] == 0


def simulate_imus(
    motion: MotionSequence,
    imus: str | Sequence[str | int] = "limbs8",
    config: ImuSuitConfig = ImuSuitConfig(),
    seed: int | torch.Generator = 0,
) -> ImuRecording:
    """Raw readings of a simulated IMU suit worn during ``motion``.

    Args:
        motion: ground truth; its ``global_rotations`` ``(T, J, 4)`` carry the twist.
        imus: an IMU set (``"limbs8"``, ``"upper4"``, ``"lower4"``) or bones, as for
            :func:`fusepose.imu.resolve_imu_joints`.
        config: the error model.
        seed: integer seed or ``torch.Generator`` (CPU) of every random draw.

    Returns:
        an :class:`ImuRecording` in the motion's dtype and device; ``.read()`` gives ``G^imu``.
    """
    g = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(int(seed))
    joints = resolve_imu_joints(motion.skeleton, imus)
    T, K = motion.num_frames, len(joints)
    G = motion.global_rotations[:, list(joints)].to(torch.float64)
    dev = G.device
    f64 = {"dtype": torch.float64, "device": dev}
    q_rest = rest_frames(motion.skeleton, motion.bone_lengths.to(torch.float64), joints).to(dev)
    # True offsets: a random heading and tilt of each reference frame, a uniform sensor placement.
    heading = torch.rand(K, generator=g, dtype=torch.float64) * (2.0 * math.pi)
    tilt = torch.randn(K, 3, generator=g, dtype=torch.float64) * math.radians(config.ref_tilt_deg)
    tilt = tilt * torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64) / math.sqrt(2.0)  # horizontal
    q_ref = quat_mul(_about_z(heading), rotvec_to_quat(tilt)).to(**f64)
    q_bone = torch.randn(K, 4, generator=g, dtype=torch.float64)
    q_bone = quat_canonical(q_bone / torch.linalg.vector_norm(q_bone, dim=-1, keepdim=True)).to(**f64)
    # Ideal readings (Eq. 5 inverted), then drift in the reference frame and noise in the sensor's.
    q_bw = quat_mul(G, q_rest)
    q_sensor = quat_mul(quat_mul(quat_conj(q_ref), q_bw), q_bone)
    minutes = torch.arange(T, dtype=torch.float64) / (motion.fps * 60.0)
    half = math.radians(config.drift_deg_per_min) / math.sqrt(2.0)
    trend = torch.randn(K, generator=g, dtype=torch.float64) * half * minutes[:, None]
    steps = torch.randn(T, K, generator=g, dtype=torch.float64) * (half / math.sqrt(motion.fps * 60.0))
    steps[0] = 0.0
    drift = trend + torch.cumsum(steps, 0)
    noise = _random_rotvec(g, (T, K), config.noise_deg)
    q_sensor = quat_mul(quat_mul(_about_z(drift).to(**f64), q_sensor), rotvec_to_quat(noise).to(**f64))
    valid = _dropouts(g, T, K, motion.fps, config).to(dev)
    q_sensor = torch.where(valid[..., None], quat_canonical(q_sensor), torch.nan)
    # What the calibration would have estimated.
    err_ref = rotvec_to_quat(_random_rotvec(g, (K,), config.calibration_error_deg)).to(**f64)
    err_bone = rotvec_to_quat(_random_rotvec(g, (K,), config.calibration_error_deg)).to(**f64)
    dtype = motion.global_rotations.dtype
    return ImuRecording(
        joints=joints,
        names=tuple(motion.skeleton.names[j] for j in joints),
        q_sensor=q_sensor.to(dtype),
        valid=valid,
        q_ref=quat_canonical(quat_mul(err_ref, q_ref)).to(dtype),
        q_bone=quat_canonical(quat_mul(q_bone, err_bone)).to(dtype),
        q_rest_world=q_rest.to(dtype),
        fps=motion.fps,
        true_q_ref=q_ref.to(dtype),
        true_q_bone=q_bone.to(dtype),
        drift=drift.to(device=dev, dtype=dtype),
    )


def bone_direction_error(
    motion: MotionSequence, G_imu: torch.Tensor, joints: Sequence[int]
) -> torch.Tensor:
    """Angle in radians ``(T, K)`` between the IMU bone ``G^imu_j r_j`` and the true bone
    ``p_j - p_pa(j)`` of ``motion`` (NaN where a reading is missing); ``G_imu`` ``(T, K, 4)``."""
    idx = list(joints)
    rest = motion.rest_bones().to(G_imu)[idx]
    true = motion.skeleton.bone_vectors(motion.positions)[:, idx].to(G_imu)
    return vector_angle(quat_apply(G_imu, rest.expand_as(true)), true)
