"""Orientation from raw IMU samples through x-io's Fusion AHRS (``imufusion``), and the x-io CSV.

:func:`fusion_ahrs` runs Fusion (a revised Madgwick filter: gyroscope bias while still,
acceleration and magnetic rejection with recovery) per sensor, with what a capture needs around
it: per-sample intervals, an accelerometer in any unit, an initial orientation from the first
sample instead of Fusion's 3 s initialisation (which assumes a still sensor), a magnetometer
magnitude gate (Fusion's rejection compares directions only) and an optional stillness gate for
the tilt correction. ``q`` is the sensor-to-world rotation (xyzw): ``v_world = q v_sensor q^-1``,
z up, and with a magnetometer x towards magnetic north's horizontal component (without one the
initial heading is 0 and the heading is the gyroscope's).

Fusion replaces the hand-written Mahony filter fusepose had: on the shared x-io recording the two
are within 0.1-0.5 degree of each other (docs/imu.md), on the gaitmap foot recording Fusion's
orientation is 2-3 degrees (median) from the foot markers where Mahony's is 8; the Mahony filter
lives on in ``benchmarks/_mahony.py`` as the reference of that comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import roma
import torch

from fusepose.io.errors import FormatError
from fusepose.io.text import numeric_rows, read_text


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def initial_orientation(acc: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
    """``(K, 4)`` xyzw from the first accelerometer (and magnetometer) sample, TRIAD."""
    z = _normalize(acc)
    ref = mag if mag is not None else np.broadcast_to([1.0, 0.0, 0.0], acc.shape)
    x = ref - (ref * z).sum(-1, keepdims=True) * z
    bad = np.linalg.norm(x, axis=-1) < 1e-6
    x[bad] = np.cross(z[bad], [0.0, 1.0, 0.0])
    x = _normalize(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-2)  # rows: world axes in the sensor frame -> R maps sensor->world
    return roma.rotmat_to_unitquat(torch.from_numpy(np.ascontiguousarray(R))).numpy()


# ------------------------------------------------------------------ x-io's Fusion (imufusion)
def start_orientation(q0, accel: np.ndarray, mag: np.ndarray | None):
    """The initial orientation an AHRS filter starts from: ``q0="first"`` gives
    :func:`initial_orientation` of the first ``accel (N, K, 3)`` (and ``mag``) sample, as a
    ``(K, 4)`` tensor; None or a ``(K, 4)`` tensor is returned as given."""
    if not isinstance(q0, str):
        return q0
    if q0 != "first":
        raise ValueError(f"q0 must be 'first', None or a (K, 4) tensor, got {q0!r}")
    first_mag = None if mag is None else _normalize(mag[0])
    return torch.from_numpy(initial_orientation(_normalize(accel[0]), first_mag))


def steady_field(mag: np.ndarray, gate: float | None) -> np.ndarray:
    """``(N, K)`` True where the magnetometer ``mag (N, K, 3)`` is within ``gate`` (a fraction) of
    its median size per sensor: elsewhere a disturbance, not the Earth's field (None: all True)."""
    size = np.linalg.norm(mag, axis=-1)
    if gate is None:
        return np.ones_like(size, dtype=bool)
    return np.abs(size / np.median(size, axis=0) - 1.0) <= gate


def check_raw_samples(
    gyro: torch.Tensor, accel: torch.Tensor, times: torch.Tensor, mag: torch.Tensor | None
) -> None:
    """ValueError unless ``gyro`` and ``accel`` are ``(N, K, 3)``, ``mag`` (if given) too and
    ``times`` ``(N,)``: the inputs of every AHRS filter."""
    if gyro.ndim != 3 or gyro.shape[-1] != 3 or accel.shape != gyro.shape:
        raise ValueError(
            f"gyro and accel must have the same shape (N, K, 3), got "
            f"{tuple(gyro.shape)} and {tuple(accel.shape)}"
        )
    if mag is not None and mag.shape != gyro.shape:
        raise ValueError(f"mag must have shape {tuple(gyro.shape)}, got {tuple(mag.shape)}")
    if times.shape != gyro.shape[:1]:
        raise ValueError(f"times must have shape ({gyro.shape[0]},), got {tuple(times.shape)}")


def fusion_ahrs(
    gyro: torch.Tensor,
    accel: torch.Tensor,
    times: torch.Tensor,
    mag: torch.Tensor | None = None,
    gain: float = 0.5,
    acceleration_rejection: float = 10.0,
    magnetic_rejection: float = 10.0,
    recovery_trigger_s: float = 5.0,
    gyroscope_range: float = 2000.0,
    gyro_bias: bool = True,
    mag_gate: float | None = 0.05,
    still_gate: float | None = None,
    q0: torch.Tensor | str | None = "first",
) -> torch.Tensor:
    """Orientation of ``K`` sensors from raw samples through x-io's Fusion AHRS (``imufusion``).

    Fusion is a revised Madgwick filter with gyroscope bias estimation while still
    (``imufusion.Bias``), acceleration and magnetic rejection with recovery, and an initialisation
    that ramps the gain down over its first 3 s (without a magnetometer the heading starts at 0).
    The world is north-west-up (z up; with a magnetometer x is magnetic north's horizontal
    component), the convention of :func:`initial_orientation`.

    Args:
        gyro: ``(N, K, 3)`` angular rate in rad/s, sensor frame.
        accel: ``(N, K, 3)`` specific force, any unit (scaled to g by its median size per sensor).
        times: ``(N,)`` seconds, increasing (each step uses its own interval).
        mag: optional ``(N, K, 3)`` magnetic field, any unit.
        gain: Fusion's gain (its default 0.5).
        acceleration_rejection, magnetic_rejection: degrees of disagreement beyond which the
            accelerometer / magnetometer is ignored (0 disables).
        recovery_trigger_s: seconds of rejection after which the filter recovers (re-trusts).
        gyroscope_range: deg/s; readings near it trigger the overrange recovery.
        gyro_bias: remove the gyroscope bias learnt while still (``imufusion.Bias``).
        mag_gate: a magnetometer sample whose size is off the median by more than this fraction
            is not given to the filter (a magnetic disturbance: Fusion's own rejection compares
            directions only, and after ``recovery_trigger_s`` trusts a disturbed field again;
            on the x-io recording its heading then jumps by 150 degrees). None gives every sample.
        still_gate: rad/s; where the gyroscope turns faster the accelerometer does not correct the
            tilt (the filter is given its own gravity estimate instead): on a foot or a swinging
            limb the centripetal acceleration biases the accelerometer in every stride, and only
            the quasi-static stance phases show gravity. None corrects with every sample.
        q0: the initial orientation: ``"first"`` (default) from the first accelerometer (and
            magnetometer) sample, (:func:`initial_orientation`); a ``(K, 4)`` tensor (xyzw); both
            skip Fusion's initialisation and give ``q0`` as the first output. None runs Fusion's
            own initialisation, 3 s of a high gain ramping down, which assumes the sensor still
            for those seconds (on the gaitmap foot recording, whose walk starts after 1.8 s, it
            leaves 5-12 degrees of tilt error for 10 s).

    Returns:
        ``(N, K, 4)`` sensor-to-world unit quaternions (xyzw, ``w >= 0``), in ``gyro``'s dtype.
    """
    import imufusion

    check_raw_samples(gyro, accel, times, mag)
    t = times.detach().to(torch.float64).cpu().numpy()
    dts = np.diff(t)
    if np.any(dts <= 0):
        raise ValueError("times must increase")
    N, K = gyro.shape[:2]
    rate = 1.0 / float(np.median(dts)) if N > 1 else 100.0
    w_all = np.degrees(gyro.detach().to(torch.float64).cpu().numpy())
    a_all = accel.detach().to(torch.float64).cpu().numpy()
    a_all = a_all / np.median(np.linalg.norm(a_all, axis=-1), axis=0)[None, :, None]
    m_all = m_ok = None
    if mag is not None:
        m_all = mag.detach().to(torch.float64).cpu().numpy()
    q0 = start_orientation(q0, a_all, m_all)
    if mag is not None:
        m_ok = steady_field(m_all, mag_gate)
    out = np.empty((N, K, 4))
    for k in range(K):
        ahrs = imufusion.Ahrs()
        ahrs.set_settings(
            imufusion.AhrsSettings(
                sample_rate=rate,
                convention=imufusion.CONVENTION_NWU,
                gain=gain,
                gyroscope_range=gyroscope_range,
                acceleration_rejection=acceleration_rejection,
                magnetic_rejection=magnetic_rejection if mag is not None else 0.0,
                # seconds (measured: 1.0 at 100 Hz = 100 samples)
                rejection_timeout=recovery_trigger_s,
            )
        )
        bias = None
        if gyro_bias:
            bias = imufusion.Bias()
            bias.set_settings(imufusion.BiasSettings(sample_rate=rate))
        start = 0
        if q0 is not None:
            x, y, z, w = q0[k].detach().to(torch.float64).cpu().tolist()
            ahrs.set_quaternion(np.array([w, x, y, z]))
            ahrs.skip_startup()
            out[0, k] = [x, y, z, w]
            start = 1
        for n in range(start, N):
            ahrs.set_sample_period(float(dts[n - 1]) if n > 0 else 1.0 / rate)
            g = w_all[n, k] if bias is None else bias.update(w_all[n, k])
            acc = a_all[n, k]
            if (
                still_gate is not None
                and not ahrs.get_flags().startup
                and (np.linalg.norm(w_all[n, k]) > math.degrees(still_gate))
            ):
                acc = ahrs.get_gravity()  # no tilt correction while turning fast
            if m_all is None or not m_ok[n, k]:
                ahrs.update_no_magnetometer(g, acc)
            else:
                ahrs.update(g, acc, m_all[n, k])
            q = ahrs.get_quaternion()
            out[n, k] = (q[1], q[2], q[3], q[0])
    out = np.where(out[..., 3:] < 0, -out, out)
    return torch.from_numpy(out).to(gyro.dtype).to(gyro.device)


# ------------------------------------------------------------------ x-io sensor_data.csv
XIO_COLUMNS = (
    "Time (s)",
    "Gyroscope X (deg/s)",
    "Gyroscope Y (deg/s)",
    "Gyroscope Z (deg/s)",
    "Accelerometer X (g)",
    "Accelerometer Y (g)",
    "Accelerometer Z (g)",
    "Magnetometer X (uT)",
    "Magnetometer Y (uT)",
    "Magnetometer Z (uT)",
)


def fusion_on_complete_rows(
    gyro: np.ndarray,
    accel: np.ndarray,
    times: torch.Tensor,
    mag: np.ndarray | None,
    where: str,
) -> torch.Tensor:
    """``(N, 4)`` xyzw of one sensor through :func:`fusion_ahrs` from its ``(N, 3)`` raw samples
    (gyroscope rad/s, accelerometer and magnetometer any unit) at ``times (N,)``, on the rows
    where every value is finite; the other rows are NaN (a missing reading).

    Raises:
        FormatError: naming ``where``, when fewer than two rows are complete.
    """
    parts = [gyro, accel] + ([mag] if mag is not None else [])
    ok = np.isfinite(np.concatenate(parts, axis=-1)).all(-1)
    if ok.sum() < 2:
        raise FormatError(
            f"{where}: fewer than two samples with a gyroscope and accelerometer reading to "
            "compute orientations from"
        )
    keep = torch.from_numpy(ok)

    def rows(x: np.ndarray | None) -> torch.Tensor | None:
        return None if x is None else torch.from_numpy(x[ok])[:, None]

    q = torch.full((len(ok), 4), math.nan, dtype=torch.float64)
    q[keep] = fusion_ahrs(rows(gyro), rows(accel), times[keep], rows(mag))[:, 0]
    return q


@dataclass
class RawImu:
    """Raw samples of one sensor: ``times (N,)`` s, ``gyro (N, 3)`` rad/s, ``accel (N, 3)`` g,
    ``mag (N, 3)`` uT or None."""

    times: torch.Tensor
    gyro: torch.Tensor
    accel: torch.Tensor
    mag: torch.Tensor | None


#: The last column of an NGIMU session's ``sensors.csv`` (after :data:`XIO_COLUMNS`), ignored.
NGIMU_BAROMETER = "Barometer (hPa)"


def read_xio_csv(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> RawImu:
    """Read an x-io Technologies ``sensor_data.csv`` (header :data:`XIO_COLUMNS`; the magnetometer
    columns are optional) or an NGIMU session's ``sensors.csv`` (the same columns, then
    :data:`NGIMU_BAROMETER`, ignored). Gyroscope degrees/s are converted to rad/s."""
    path = Path(path)
    lines = read_text(path, "x-io sensor CSV").splitlines()
    if not lines:
        raise FormatError(f"{path}:1:1: empty file")
    header = [h.strip() for h in lines[0].split(",")]
    if tuple(header) not in (XIO_COLUMNS, XIO_COLUMNS[:7], (*XIO_COLUMNS, NGIMU_BAROMETER)):
        for c, (got, want) in enumerate(zip(header, XIO_COLUMNS, strict=False), start=1):
            if got != want:
                raise FormatError(f"{path}:1:{c}: expected column {want!r}, got {got!r}")
        raise FormatError(f"{path}:1:{len(header) + 1}: expected the columns {list(XIO_COLUMNS)}")
    width = len(header)
    data = torch.from_numpy(numeric_rows(path, lines[1:], width))
    if data.shape[0] < 2 or not bool((data[1:, 0] > data[:-1, 0]).all()):
        bad = int((data[1:, 0] <= data[:-1, 0]).nonzero()[0, 0]) + 3 if data.shape[0] > 1 else 2
        raise FormatError(f"{path}:{bad}:1: times must increase (and there must be 2+ samples)")
    return RawImu(
        times=data[:, 0].to(dtype),
        gyro=torch.deg2rad(data[:, 1:4]).to(dtype),
        accel=data[:, 4:7].to(dtype),
        mag=data[:, 7:10].to(dtype) if width >= 10 else None,
    )


def gravity_angle(q: torch.Tensor, accel: torch.Tensor) -> torch.Tensor:
    """Angle (rad) between the filter's up and the measured specific force in the world frame.

    ``q (..., 4)`` sensor-to-world, ``accel (..., 3)`` sensor frame -> ``(...)``.
    """
    from fusepose.rotations import quat_apply, vector_angle

    up = torch.zeros_like(accel)
    up[..., 2] = 1.0
    return vector_angle(quat_apply(q, accel), up)


def heading(q: torch.Tensor) -> torch.Tensor:
    """Heading (rad, about world z) of the sensor's x axis: ``(..., 4) -> (...)``."""
    from fusepose.rotations import quat_apply

    ex = torch.zeros(*q.shape[:-1], 3, dtype=q.dtype, device=q.device)
    ex[..., 0] = 1.0
    v = quat_apply(q, ex)
    return torch.atan2(v[..., 1], v[..., 0])


def still_segments(
    gyro: torch.Tensor,
    accel_g: torch.Tensor,
    window: int,
    max_rate: float = math.radians(3.0),
    accel_tolerance: float = 0.03,
) -> list[tuple[int, int]]:
    """``[start, stop)`` stretches of samples where every ``window``-sample window is still.

    Still: the gyroscope turns slower than ``max_rate`` (rad/s) and the accelerometer's norm is
    within ``accel_tolerance`` of 1 g. ``gyro (T, 3)`` rad/s, ``accel_g (T, 3)`` in g.
    """
    still = (gyro.norm(dim=-1) < max_rate) & ((accel_g.norm(dim=-1) - 1.0).abs() < accel_tolerance)
    full = still.float().unfold(0, window, 1).amin(-1).bool()
    edges = torch.diff(full.int(), prepend=torch.tensor([0]), append=torch.tensor([0]))
    starts, stops = (edges == 1).nonzero()[:, 0], (edges == -1).nonzero()[:, 0]
    return [(int(a), int(b) + window - 1) for a, b in zip(starts, stops, strict=True)]
