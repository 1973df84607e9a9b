"""The IMU clock against the cameras': :func:`estimate_time_offset` and a clock-rate check.

The angular speed of a sensor, ``|omega(t)|``, does not depend on its offsets (``q_ref`` turns the
reference, ``q_bone`` the sensor: neither changes how fast it turns), and it rises and falls with
the angular speed of the bone it is strapped to, which the triangulated poses give. The offset is
the shift that maximises the normalised cross-correlation of the two, summed over sensors:

1. sensor speed: the angle between the readings ``baseline_s`` before and after each sample over
   that interval (a baseline, so that reading noise does not dominate), smoothed by a Gaussian of
   ``baseline_s``;
2. bone speed: the same of the triangulated bone directions, with a 5-frame running median
   before the Gaussian (a left/right swap or an outlier frame is a short spike); both speeds are
   clipped at their 99th percentile;
3. the sensor speed is interpolated at the bone-speed times plus each candidate offset: a grid of
   half a frame over ``[-max_offset_s, max_offset_s]``, then a finer grid (1/40 frame) around
   the best, then a parabola through the peak. The sensor turns about its bone too (twist, the
   body turning about a vertical thigh), which the bone's direction does not show: this coarse
   offset is good to a few frames;
4. refinement, twice: the sensors are calibrated against the poses at the current offset
   (:func:`~fusepose.imu.vision_calibration.calibrate_from_vision`, the offsets are found, not
   given), and the offset becomes the one within +-4 frames (half-frame, then 1/20-frame grids, a
   parabola) that minimises the robust (Cauchy, 5 degree) angle between the calibrated IMU bones
   (smoothed over half a frame: :func:`_imu_bones`) and the triangulated ones.

Clock rates: the refinement on the first and the last third of the capture gives the offset's
change per second; a change over the capture of more than one frame (its ends more than half a
frame off the one offset returned) warns (:class:`ClockDriftWarning`). Half a frame was too
tight: each third's offset is good to about half a frame only (studio captures of 30 s with the
clocks at one rate: up to 0.75 frame apart once extrapolated to the whole capture).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from fusepose._checks import check_last_dims
from fusepose.imu.alignment import normalize_readings
from fusepose.rotations import quat_geodesic, safe_normalize, vector_angle
from fusepose.skeleton import Skeleton


class ClockDriftWarning(UserWarning):
    """The IMU and camera clocks run at measurably different rates."""


@dataclass
class TimeOffset:
    """What :func:`estimate_time_offset` found.

    Attributes:
        offset_s: IMU clock minus camera clock (readings of frame ``n`` at ``n / fps + offset_s``).
        correlation: the peak normalised cross-correlation (mean over sensors), in ``[-1, 1]``.
        rate_ppm: the IMU clock's rate relative to the cameras', parts per million (the offset's
            change per second, from the first and last thirds), NaN for a short capture.
        offsets_s: the offsets of the first and last thirds (s), NaN where not measured.
    """

    offset_s: float
    correlation: float
    rate_ppm: float
    offsets_s: tuple[float, float]


def _gauss(x: torch.Tensor, t: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian smoothing of ``x`` ``(N, K)`` on times ``t`` ``(N,)`` (near-uniform), NaN-aware."""
    dt = float(t.diff().median()) if t.numel() > 1 else 1.0
    half = max(1, int(math.ceil(3 * sigma / dt)))
    k = torch.exp(-0.5 * (torch.arange(-half, half + 1, dtype=x.dtype) * dt / sigma) ** 2)
    ok = torch.isfinite(x)
    num = torch.nn.functional.conv1d(
        torch.where(ok, x, 0.0).T[:, None], k[None, None], padding=half
    )
    den = torch.nn.functional.conv1d(ok.to(x.dtype).T[:, None], k[None, None], padding=half)
    out = (num / den)[:, 0].T
    return torch.where(den[:, 0].T > 0.5 * k.sum(), out, torch.nan)


def _running_median(x: torch.Tensor, width: int = 5) -> torch.Tensor:
    pad = width // 2
    xp = torch.nn.functional.pad(x.T[None], (pad, pad), value=float("nan"))[0]
    return xp.unfold(-1, width, 1).nanmedian(-1).values.T


def _clip(x: torch.Tensor) -> torch.Tensor:
    ok = torch.isfinite(x)
    hi = torch.stack(
        [
            x[ok[:, k], k].quantile(0.99) if bool(ok[:, k].any()) else x.new_tensor(0.0)
            for k in range(x.shape[1])
        ]
    )
    return torch.minimum(x, hi)


def _interp_columns(t: torch.Tensor, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """``x`` ``(N, K)`` sampled at ``t`` ``(N,)`` interpolated at ``s`` ``(..., M)`` ->
    ``(..., M, K)``."""
    i = torch.searchsorted(t, s).clamp(1, t.numel() - 1)
    t0, t1 = t[i - 1], t[i]
    w = ((s - t0) / (t1 - t0))[..., None]
    out = x[i - 1] * (1 - w) + x[i] * w
    inside = ((s >= t[0]) & (s <= t[-1]))[..., None]
    return torch.where(inside, out, torch.nan)


def _ncc(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Normalised cross-correlation of ``a`` ``(..., M, K)`` and ``b`` ``(M, K)`` over the frames
    both have, mean over sensors -> ``(...)``."""
    b = b.expand_as(a)
    ok = torch.isfinite(a) & torch.isfinite(b)
    n = ok.sum(-2).clamp_min(1)
    a0, b0 = torch.where(ok, a, 0.0), torch.where(ok, b, 0.0)
    ma, mb = a0.sum(-2, keepdim=True) / n[..., None, :], b0.sum(-2, keepdim=True) / n[..., None, :]
    da, db = torch.where(ok, a - ma, 0.0), torch.where(ok, b - mb, 0.0)
    r = (da * db).sum(-2) / ((da * da).sum(-2) * (db * db).sum(-2)).sqrt().clamp_min(1e-12)
    r = torch.where(n > 10, r, torch.nan)
    return r.nanmean(-1)


def _span(times: torch.Tensor, baseline_s: float) -> int:
    dt = float(times.diff().median())
    return max(1, int(round(baseline_s / dt)))


def sensor_angular_speed(
    times: torch.Tensor, q: torch.Tensor, baseline_s: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angular speed (rad/s) of readings ``q`` ``(N, K, 4)`` over ``+-baseline_s``: the angle
    between the readings ``m`` samples before and after (``m`` samples ~ ``baseline_s``) over
    their interval, at ``times[m:-m]``; ``(N - 2m,)`` times and ``(N - 2m, K)`` speeds, NaN where
    a reading is missing. The baseline keeps reading noise from dominating."""
    m = _span(times, baseline_s)
    span = (times[2 * m :] - times[: -2 * m])[:, None]
    return times[m:-m], quat_geodesic(q[2 * m :], q[: -2 * m]) / span


def bone_angular_speed(
    frame_times: torch.Tensor,
    pose: torch.Tensor,
    joints: Sequence[int],
    skeleton: Skeleton,
    baseline_s: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Angular speed (rad/s) of the bones of ``joints`` in ``pose`` ``(T, J, 3)``, as
    :func:`sensor_angular_speed` (the bone's direction: its twist is not seen)."""
    d = safe_normalize(skeleton.bone_vectors(pose)[:, list(joints)])
    m = _span(frame_times, baseline_s)
    span = (frame_times[2 * m :] - frame_times[: -2 * m])[:, None]
    return frame_times[m:-m], vector_angle(d[2 * m :], d[: -2 * m]) / span


def _search(ti, wi, tv, wv, lo: float, hi: float, frame: float) -> tuple[float, float]:
    """Best shift in ``[lo, hi]``: half-frame grid, 1/40-frame grid, parabola."""
    grid = torch.arange(lo, hi + frame / 2, frame / 2, dtype=tv.dtype)
    r = _ncc(_interp_columns(ti, wi, tv[None] + grid[:, None]), wv).nan_to_num(-2.0)
    best = float(grid[int(r.argmax())])
    fine = best + torch.arange(-10, 11, dtype=tv.dtype) * (frame / 40)
    rf = _ncc(_interp_columns(ti, wi, tv[None] + fine[:, None]), wv).nan_to_num(-2.0)
    i = int(rf.argmax())
    off, peak = float(fine[i]), float(rf[i])
    if 0 < i < len(fine) - 1:
        y0, y1, y2 = float(rf[i - 1]), float(rf[i]), float(rf[i + 1])
        den = y0 - 2 * y1 + y2
        if den < 0:
            off += 0.5 * (y0 - y2) / den * (frame / 40)
    return off, peak


def _imu_bones(imu_times: torch.Tensor, q: torch.Tensor, cal, sigma: float) -> torch.Tensor:
    """Unit IMU bone directions ``(N, K, 3)`` on the IMU samples, through ``cal``, smoothed by a
    Gaussian of ``sigma`` s.

    The smoothing is what keeps the refinement unbiased: interpolated linearly between two noisy
    samples, a direction is less noisy half-way between them than on a sample, so the residual
    is lowest, and the offset drawn, towards the half-sample phases (the first and last thirds
    of a capture then differ by one IMU sample, a false clock-rate warning). Smoothed over half a
    camera frame, the noise no longer depends on the phase."""
    from fusepose.rotations import quat_apply, quat_mul

    G = cal.apply(q, drift=False)
    x = torch.zeros(*G.shape[:-1], 3, dtype=G.dtype)
    x[..., 0] = 1.0
    bones = quat_apply(quat_mul(G, cal.q_rest.to(G)), x)  # G r = G q_rest x
    N, K = bones.shape[:2]
    return safe_normalize(_gauss(bones.reshape(N, K * 3), imu_times, sigma).reshape(N, K, 3))


def _bone_residual(imu_times, bones, frame_times, d, ok, offsets: torch.Tensor) -> torch.Tensor:
    """Robust cost ``(C,)`` of the IMU bones ``(N, K, 3)`` against ``d`` ``(T, K, 3)`` per
    offset."""
    N, K = bones.shape[:2]
    pred = _interp_columns(imu_times, bones.reshape(N, K * 3), frame_times[None] + offsets[:, None])
    pred = safe_normalize(pred.reshape(offsets.numel(), -1, K, 3))
    err = vector_angle(pred, d.expand_as(pred))
    good = ok & torch.isfinite(err)
    c = math.radians(5.0)
    return torch.where(good, torch.log1p((err / c) ** 2), 0.0).sum((-1, -2)) / good.sum((-1, -2))


def _refine(imu_times, bones, frame_times, d, ok, centre: float, frame: float, reach: int = 4):
    """The offset within ``+-reach`` frames of ``centre`` minimising :func:`_bone_residual`:
    a half-frame grid, a 1/20-frame grid around its best, a parabola."""
    off = centre
    for step, n in ((frame / 2, 2 * reach), (frame / 20, 10)):
        grid = off + torch.arange(-n, n + 1, dtype=torch.float64) * step
        cost = _bone_residual(imu_times, bones, frame_times, d, ok, grid).nan_to_num(1e9)
        i = int(cost.argmin())
        off = float(grid[i])
    if 0 < i < len(grid) - 1:
        y0, y1, y2 = float(cost[i - 1]), float(cost[i]), float(cost[i + 1])
        den = y0 - 2 * y1 + y2
        if den > 0:
            off -= 0.5 * (y2 - y0) / den * step
    return off


def estimate_time_offset(
    imu_times: torch.Tensor,
    q_sensor: torch.Tensor,
    frame_times: torch.Tensor,
    pose_vis: torch.Tensor,
    imu_joints: Sequence[int | str],
    skeleton: Skeleton,
    max_offset_s: float = 2.0,
    *,
    rest_pose: torch.Tensor | None = None,
    baseline_s: float | None = None,
    refine: bool = True,
    return_details: bool = False,
) -> float | TimeOffset:
    """The IMU clock minus the camera clock, from the motion itself (module docstring).

    Args:
        imu_times: ``(N,)`` IMU sample times on the IMU clock, s, increasing.
        q_sensor: ``(N, K, 4)`` raw orientations xyzw (any offsets; NaN: missing).
        frame_times: ``(T,)`` camera frame times on the camera clock (``frame / fps``), s.
        pose_vis: ``(T, J, 3)`` mm triangulated poses (NaN allowed).
        imu_joints: the ``K`` joints owning the IMU bones.
        skeleton: the kinematic tree.
        max_offset_s: the search range, ``[-max_offset_s, max_offset_s]``.
        rest_pose: ``(J, 3)`` for the refinement's calibration (default: the skeleton's rest pose
            with the median bone lengths of ``pose_vis``; only its directions matter).
        baseline_s: the angular speeds are taken over ``+-baseline_s`` and smoothed by a Gaussian
            of that width (s); default 0.12 s (at least two frames).
        refine: step 4 (module docstring); False returns the coarse correlation peak.
        return_details: return a :class:`TimeOffset` instead of the offset alone.

    Returns:
        ``offset`` (s) such that frame ``n`` is read at ``frame_times[n] + offset`` on the IMU
        clock (``fuse_capture``'s ``imu_time_offset``), or a :class:`TimeOffset`.

    Warns:
        ClockDriftWarning: the offsets of the first and last thirds, extrapolated to the whole
        capture, differ by more than one frame.
    """
    from fusepose.imu.resample import resample_orientations
    from fusepose.imu.vision_calibration import calibrate_from_vision

    joints = skeleton.indices(imu_joints)
    check_last_dims(q_sensor, "q_sensor", (len(joints), 4))
    check_last_dims(pose_vis, "pose_vis", (skeleton.num_joints, 3))
    if imu_times.ndim != 1 or q_sensor.shape[0] != imu_times.shape[0] or q_sensor.ndim != 3:
        raise ValueError(
            f"imu_times must be (N,) and q_sensor (N, K, 4), got "
            f"{tuple(imu_times.shape)} and {tuple(q_sensor.shape)}"
        )
    if frame_times.shape != pose_vis.shape[:1] or frame_times.numel() < 20:
        raise ValueError(
            f"frame_times must be (T,) with T = {pose_vis.shape[0]} frames of "
            f"pose_vis, at least 20, got {tuple(frame_times.shape)}"
        )
    f64 = torch.float64
    ti, tv = imu_times.to(f64), frame_times.to(f64)
    if not bool((ti.diff() > 0).all()) or not bool((tv.diff() > 0).all()):
        raise ValueError("imu_times and frame_times must increase")
    frame = float(tv.diff().median())
    q = normalize_readings(q_sensor.to(f64), "q_sensor")
    pose = pose_vis.to(f64)
    base = baseline_s if baseline_s is not None else max(0.12, 2.0 * frame)
    mi, wi = sensor_angular_speed(ti, q, base)
    wi = _clip(_gauss(wi, mi, base))
    mv, wv = bone_angular_speed(tv, pose, joints, skeleton, base)
    wv = _clip(_gauss(_running_median(wv), mv, base))
    offset, peak = _search(mi, wi, mv, wv, -max_offset_s, max_offset_s, frame)
    thirds, rate = (float("nan"), float("nan")), float("nan")
    if not refine:
        result = TimeOffset(offset, peak, rate, thirds)
        return result if return_details else offset
    if rest_pose is None:
        lengths = skeleton.estimate_bone_lengths(pose).nan_to_num(1.0).clamp_min(1.0)
        rest_pose = skeleton.rest_pose(lengths)
    bvec = skeleton.bone_vectors(pose)[:, list(joints)]
    d = safe_normalize(bvec)
    ok = torch.isfinite(bvec).all(-1)
    for _ in range(2):
        q_frames = resample_orientations(ti, q, tv + offset)
        cal = calibrate_from_vision(q_frames, pose, joints, rest_pose, skeleton)
        bones = _imu_bones(ti, q, cal, 0.5 * frame)
        offset = _refine(ti, bones, tv, d, ok, offset, frame)
    T = tv.numel()
    if T >= 300:
        parts = []
        for sl in (slice(0, T // 3), slice(T - T // 3, T)):
            o = _refine(ti, bones, tv[sl], d[sl], ok[sl], offset, frame, reach=2)
            parts.append((o, float(tv[sl].mean())))
        thirds = (parts[0][0], parts[1][0])
        rate = (parts[1][0] - parts[0][0]) / (parts[1][1] - parts[0][1]) * 1e6
        change = abs(rate) * 1e-6 * float(tv[-1] - tv[0])
        if change > frame:
            warnings.warn(
                f"IMU and camera clocks run at different rates: the offset moves from "
                f"{thirds[0]:.4f} s to {thirds[1]:.4f} s over the capture ({rate:+.0f} ppm, "
                f"{change * 1e3:.1f} ms in all, over one frame); divide the IMU times by "
                f"{1 + rate * 1e-6:.6f} or split the capture",
                ClockDriftWarning,
                stacklevel=2,
            )
    result = TimeOffset(offset, peak, rate, thirds)
    return result if return_details else offset


__all__ = [
    "ClockDriftWarning",
    "TimeOffset",
    "bone_angular_speed",
    "estimate_time_offset",
    "sensor_angular_speed",
]
