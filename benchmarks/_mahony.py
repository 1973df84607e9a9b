"""The hand-written Mahony filter fusepose used before Fusion (``imufusion``): the reference of
``benchmarks/imu_gaitmap.py`` and ``benchmarks/imu_xio.py``.

The filter (Mahony, Hamel and Pflimlin 2008, "Nonlinear complementary filters on the special
orthogonal group") integrates the gyroscope and pulls the estimate towards the directions the
accelerometer (gravity) and, optionally, the magnetometer (north) observe:

- ``q`` is the sensor-to-world rotation (xyzw): ``v_world = q v_sensor q^-1``. The world is z-up
  and, with a magnetometer, x points to magnetic north's horizontal component (without one, the
  initial heading is 0 and the heading is the gyroscope's alone).
- error ``e = a x v + m x w`` with ``v = R^T e_z`` the estimated up direction in the sensor frame
  and ``w`` the estimated north field (``R^T [|h_xy|, 0, h_z]``, ``h = R m``), both from the
  estimate and the samples at the same time ``n-1``; corrected rate ``omega + kp e + ki int(e)``
  (``omega`` the mean of samples ``n-1`` and ``n``) integrated over ``[t_{n-1}, t_n]`` to first
  order, renormalised.
- the magnetometer corrects the heading only (its error is projected on the up axis), so a
  disturbed field cannot tilt the estimate;
- an accelerometer sample far from 1 g (``accel_gate``) does not correct the tilt (the body is
  accelerating), a field far from its median strength (``mag_gate``) does not correct the heading
  (a magnetic disturbance); the initial orientation comes from the first sample (TRIAD).

The recursion is sequential in time, so the samples are a Python loop (unavoidable); every step
is vectorised over the sensors. The loop runs on float64 numpy arrays of shape ``(K,)``: per step
they cost about a microsecond an operation where tiny torch tensors cost several, which makes
the 13,500-sample real recording take about a second instead of many.
"""

from __future__ import annotations

import numpy as np
import torch

from fusepose.capture.ahrs import (
    check_raw_samples,
    initial_orientation,
    start_orientation,
    steady_field,
)


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(K, 3) x (K, 3)``: np.cross without its per-call overhead (it sits in the sample loop)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def mahony_filter(
    gyro: torch.Tensor,
    accel: torch.Tensor,
    times: torch.Tensor,
    mag: torch.Tensor | None = None,
    kp: float = 1.0,
    ki: float = 0.0,
    accel_gate: float = 0.1,
    mag_gate: float = 0.05,
    q0: torch.Tensor | None = None,
) -> torch.Tensor:
    """Orientation of ``K`` sensors from raw samples.

    Args:
        gyro: ``(N, K, 3)`` angular rate in rad/s, sensor frame.
        accel: ``(N, K, 3)`` specific force (any unit: only its direction and its size relative to
            the median size, taken as 1 g, are used).
        times: ``(N,)`` seconds, increasing.
        mag: optional ``(N, K, 3)`` magnetic field (any unit).
        kp, ki: proportional and integral gains (rad/s per unit error); ``kp`` sets how fast tilt
            (and heading) errors decay, ``ki`` learns a gyroscope bias.
        accel_gate: skip the tilt correction where ``| |a| / g - 1 |`` exceeds this.
        mag_gate: skip the heading correction where ``|m|`` is off its median by more than this
            fraction (a magnetic disturbance: the real x-io recording drops from 44 to 38 uT).
        q0: optional ``(K, 4)`` initial orientation; from the first sample when None.

    Returns:
        ``(N, K, 4)`` sensor-to-world unit quaternions (xyzw, ``w >= 0``), in ``gyro``'s dtype.
    """
    check_raw_samples(gyro, accel, times, mag)
    w_all = gyro.detach().to(torch.float64).cpu().numpy()
    a_all = accel.detach().to(torch.float64).cpu().numpy()
    m_all = m_ok = None
    if mag is not None:
        m_all = mag.detach().to(torch.float64).cpu().numpy()
    q0 = start_orientation(q0, a_all, m_all)
    if mag is not None:
        m_ok = steady_field(m_all, mag_gate)  # (N, K)
        m_all = _normalize(m_all)
    t = times.detach().to(torch.float64).cpu().numpy()
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must increase")
    g = np.median(np.linalg.norm(a_all, axis=-1), axis=0)  # (K,) the unit of 1 g
    quiet_ok = np.abs(np.linalg.norm(a_all, axis=-1) / g - 1.0) <= accel_gate  # (N, K)
    a_all = _normalize(a_all)
    N, K = w_all.shape[:2]
    q = (
        initial_orientation(a_all[0], None if m_all is None else m_all[0])
        if q0 is None
        else q0.detach().to(torch.float64).cpu().numpy().copy()
    )
    x, y, z, w = (q[:, i].copy() for i in range(4))
    integral = np.zeros((K, 3))
    out = np.empty((N, K, 4))
    out[0] = np.stack([x, y, z, w], -1)
    for n in range(1, N):
        dt = t[n] - t[n - 1]
        # the error at sample n-1, where q is: estimated up (third row of R) in the sensor frame
        v = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
        e = _cross(a_all[n - 1], v) * quiet_ok[n - 1][:, None]
        if m_all is not None:
            mm = m_all[n - 1]
            r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
            r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
            r20, r21, r22 = v[:, 0], v[:, 1], v[:, 2]
            h = np.stack(
                [
                    r00 * mm[:, 0] + r01 * mm[:, 1] + r02 * mm[:, 2],
                    r10 * mm[:, 0] + r11 * mm[:, 1] + r12 * mm[:, 2],
                    r20 * mm[:, 0] + r21 * mm[:, 1] + r22 * mm[:, 2],
                ],
                -1,
            )
            bx, bz = np.hypot(h[:, 0], h[:, 1]), h[:, 2]
            north = np.stack([r00 * bx + r20 * bz, r01 * bx + r21 * bz, r02 * bx + r22 * bz], -1)
            e_mag = _cross(mm, north)
            e_mag = (e_mag * v).sum(-1, keepdims=True) * v  # heading only: tilt is gravity's
            e = e + e_mag * m_ok[n - 1][:, None]
        integral += ki * e * dt
        om = w_all[n - 1] * 0.5 + w_all[n] * 0.5 + kp * e + integral
        hx, hy, hz = om[:, 0] * (0.5 * dt), om[:, 1] * (0.5 * dt), om[:, 2] * (0.5 * dt)
        # q <- q (x) (h, 1), Hamilton product, xyzw
        x, y, z, w = (
            w * hx + x + y * hz - z * hy,
            w * hy - x * hz + y + z * hx,
            w * hz + x * hy - y * hx + z,
            w - x * hx - y * hy - z * hz,
        )
        s = 1.0 / np.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x * s, y * s, z * s, w * s
        out[n] = np.stack([x, y, z, w], -1)
    out = np.where(out[..., 3:] < 0, -out, out)
    return torch.from_numpy(out).to(gyro.dtype).to(gyro.device)
