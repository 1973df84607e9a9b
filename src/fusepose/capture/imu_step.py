"""The IMU step of :func:`fusepose.capture.fuse_capture`: read the IMU files, put them on the camera
clock (a given ``imu_time_offset`` or ``"auto"``), calibrate them (an offsets file or ``"auto"``)
and turn them into the rotations relative to rest that the fusion takes.

- ``imu_time_offset="auto"``: :func:`fusepose.imu.estimate_time_offset` against the triangulated
  poses;
- ``calibration="auto"``: :func:`fusepose.imu.calibrate_from_vision` on the readings slerped onto
  the camera frames (heading-only reference offsets). Each heading drifts (a magnetometer-free
  sensor by about a degree a minute): by default it gets a linear trend over the capture
  (``drift_knots_s`` of a whole capture), which changes 30 s captures by under 0.15 deg and
  takes the worst arm of 3-minute captures from 1.10 to 0.83 deg (docs/imu.md).
  ``auto_drift_knots_s`` sets knots closer, ``auto_drift_knots_s=0`` keeps one fixed heading,
  ``auto_window_s`` re-estimates the heading over sliding windows instead (:func:`auto_drift`).
  The IMUs' vertical in the cameras' world is fitted too (``ImuStep.vertical``): the heading-only
  offsets assume it is the world's z (:mod:`fusepose.capture.world_up`).

Both are reported in :meth:`ImuStep.diagnostics` (``capture.json`` and the console).
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.capture.bids_motion import is_bids_motion
from fusepose.capture.imu_files import ImuStream, read_imu_calibration, read_imu_csv
from fusepose.imu import (
    ImuCalibration,
    TimeOffset,
    calibrate_from_vision,
    estimate_time_offset,
    resample_orientations,
    resolve_imu_joints,
)
from fusepose.imu.vertical import vertical_from_vision
from fusepose.rotations import vector_angle
from fusepose.skeleton import Skeleton

AUTO = "auto"


def auto_drift(
    window_s: float | None, knots_s: float | None
) -> tuple[float | None, float | None, str]:
    """The heading-drift model of ``calibration="auto"`` (module docstring):
    ``(window_s, drift_knots_s, description)`` for :func:`~fusepose.imu.calibrate_from_vision`."""
    if window_s is not None:
        return window_s, None, f"heading re-estimated over {window_s:g} s windows"
    if knots_s is None or math.isinf(knots_s):
        return None, math.inf, "linear trend over the capture"
    if knots_s == 0:
        return None, None, "one fixed heading"
    return None, knots_s, f"piecewise linear, knots {knots_s:g} s apart"


@dataclass
class ImuStep:
    """What the IMU step produced.

    Attributes:
        rotations: ``(T, K, 4)`` ``G^imu`` on the camera frames (NaN: no reading).
        bones, joints: the sensors and the joints owning their bones.
        time_offset_s: IMU clock minus camera clock used; ``time_offset``: what
            :func:`~fusepose.imu.estimate_time_offset` found (``"auto"``), else None.
        calibration: the offsets used; ``calibration_source``: ``"file"`` or ``"auto"``.
        drift_model: with ``"auto"``, the heading-drift model (:func:`auto_drift`), else None.
        vertical: with ``"auto"``, ``(3,)`` the world's up according to the IMUs
            (:func:`fusepose.imu.vertical.vertical_from_vision`), else None.
    """

    rotations: torch.Tensor
    bones: tuple[str, ...]
    joints: tuple[int, ...]
    time_offset_s: float
    time_offset: TimeOffset | None
    calibration: ImuCalibration
    calibration_source: str
    drift_model: str | None = None
    vertical: torch.Tensor | None = None

    def diagnostics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "imu_time_offset_s": self.time_offset_s,
            "imu_time_offset_source": AUTO if self.time_offset is not None else "given",
            "imu_calibration_source": self.calibration_source,
        }
        if self.time_offset is not None:
            out["imu_time_offset_correlation"] = self.time_offset.correlation
            out["imu_clock_rate_ppm"] = self.time_offset.rate_ppm
        if self.drift_model is not None:
            out["imu_drift_model"] = self.drift_model
        out["imu_calibration"] = self.calibration.summary()
        if self.vertical is not None:
            out["imu_vertical"] = self.vertical.tolist()
            z = torch.tensor([0.0, 0.0, 1.0], dtype=self.vertical.dtype)
            out["imu_vertical_tilt_deg"] = math.degrees(float(vector_angle(self.vertical, z)))
        return out


#: Suffixes of the HDF5 files read as APDM recordings.
APDM_SUFFIXES = (".h5", ".hdf5")

#: The streams read inside :func:`streams_read_once` (None outside it).
_STREAMS_READ: ContextVar[dict | None] = ContextVar("imu_streams_read", default=None)


@contextmanager
def streams_read_once() -> Iterator[None]:
    """Inside it, :func:`read_imu_stream` reads each input once (same path and options): the
    steps of :func:`fusepose.capture.fuse_capture` (the offsets, a pelvis sensor, the clock
    report) each ask for the stream, and reading a long CSV, or raw samples through the AHRS,
    takes seconds. The streams are dropped on leaving it; nested uses share the outer one's."""
    if _STREAMS_READ.get() is not None:
        yield
        return
    token = _STREAMS_READ.set({})
    try:
        yield
    finally:
        _STREAMS_READ.reset(token)


def reading_imu_once(fn: Callable) -> Callable:
    """``fn`` run inside :func:`streams_read_once`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with streams_read_once():
            return fn(*args, **kwargs)

    return wrapper


def read_imu_stream(
    path: str | PathLike[str],
    quat_order: str = "xyzw",
    sensor_map: str | PathLike[str] | None = None,
    time_unit: str = "s",
    ahrs: bool = False,
) -> ImuStream:
    """Orientation readings from a plain CSV (:func:`~fusepose.capture.imu_files.read_imu_csv`,
    ``quat_order``, ``time_unit`` of its time column), an OpenSense orientation ``.sto``
    (:func:`~fusepose.capture.opensim_imu.read_opensim_orientations`), an Xsens MVN ``.mvnx``
    (:func:`~fusepose.capture.mvnx.read_mvnx`), an APDM Opal ``.h5`` recording
    (:func:`~fusepose.capture.apdm.read_apdm`, ``sensor_map`` optional), a BIDS motion
    recording (:func:`~fusepose.capture.bids_motion.read_bids_motion`, ``sensor_map``
    optional), or with ``sensor_map``
    a folder of x-io recordings (NGIMU session folders, ``sensor_data.csv`` files:
    :func:`~fusepose.capture.xio_folder.read_xio_folder`, told by their names and headers) or
    of Xsens MT Manager or DOT exports (:func:`~fusepose.capture.xsens_folder.read_xsens_folder`).
    ``ahrs``: orientations from the raw samples (x-io's Fusion) even where an APDM file, an NGIMU
    device or an Xsens export holds its own. Inside :func:`streams_read_once` a second call with
    the same arguments returns the stream read first."""
    read = _STREAMS_READ.get()
    if read is None:
        return _read_imu_stream(Path(path), quat_order, sensor_map, time_unit, ahrs)
    key = (str(path), quat_order, None if sensor_map is None else str(sensor_map), time_unit, ahrs)
    if key not in read:
        read[key] = _read_imu_stream(Path(path), quat_order, sensor_map, time_unit, ahrs)
    return read[key]


def _read_imu_stream(
    path: Path, quat_order: str, sensor_map: str | PathLike[str] | None, time_unit: str, ahrs: bool
) -> ImuStream:
    if path.suffix.lower() in APDM_SUFFIXES:
        from fusepose.capture.apdm import read_apdm

        return read_apdm(path, sensor_map, ahrs=ahrs).stream
    if path.suffix.lower() == ".sto":
        from fusepose.capture.opensim_imu import read_opensim_orientations

        return read_opensim_orientations(path)
    if path.suffix.lower() == ".mvnx":
        from fusepose.capture.mvnx import read_mvnx

        return read_mvnx(path)
    if is_bids_motion(path):
        from fusepose.capture.bids_motion import read_bids_motion

        return read_bids_motion(path, sensor_map, ahrs=ahrs)
    if path.is_dir():
        if sensor_map is None:
            raise ValueError(
                f"{path} is a folder of IMU recordings (Xsens exports or x-io recordings, one "
                "per sensor): give the sensor map (imu_map=..., --imu-map map.csv: "
                "'sensor_id,bone' rows)"
            )
        from fusepose.capture.xio_folder import find_xio_sensors, read_xio_folder
        from fusepose.capture.xsens_folder import read_xsens_folder

        if find_xio_sensors(path, sensor_map) is not None:
            return read_xio_folder(path, sensor_map, ahrs=ahrs).stream
        return read_xsens_folder(path, sensor_map, ahrs=ahrs).stream
    return read_imu_csv(path, quat_order=quat_order, time_unit=time_unit)


def raw_samples_read(path: str | PathLike[str]) -> bool:
    """Whether ``ahrs=True`` means anything for the IMU input ``path``: an APDM file, a BIDS
    motion recording or a folder of Xsens exports or x-io recordings (the other files hold
    orientations only)."""
    path = Path(path)
    return path.is_dir() or path.suffix.lower() in APDM_SUFFIXES or is_bids_motion(path)


def bone_sensors(
    skeleton: Skeleton, sensors: Sequence[str], allow_none: bool = False
) -> tuple[str, ...]:
    """The ``sensors`` on bones of ``skeleton`` (:func:`fusepose.imu.resolve_imu_joints`), the
    default IMU set of a file; the others (a suit's torso, hands, feet, a pelvis sensor) are
    named in a warning and left out. None on a bone: ValueError unless ``allow_none``."""
    bones, others = [], []
    for name in sensors:
        try:
            resolve_imu_joints(skeleton, [name])
        except ValueError:
            others.append(name)
        else:
            bones.append(name)
    if not bones and not allow_none:
        raise ValueError(
            f"no sensor of the IMU file is on a bone of the skeleton ({list(sensors)}); "
            "name them after the bones (left_forearm, right_thigh, ...) or give imus"
        )
    if others:
        warnings.warn(
            f"IMU sensors {others} are on no bone of the skeleton and are not used "
            "(a pelvis sensor: pelvis_imu / --pelvis-imu)",
            stacklevel=3,
        )
    return tuple(bones)


def imu_step(
    stream: ImuStream,
    calibration: str | PathLike[str] | ImuCalibration,
    skeleton: Skeleton,
    rest_pose: torch.Tensor,
    frame_times: torch.Tensor,
    triangulated: torch.Tensor,
    imus: Sequence[str] | None = None,
    time_offset: float | str = 0.0,
    max_gap: float | None = None,
    auto_window_s: float | None = None,
    max_offset_s: float = 2.0,
    auto_drift_knots_s: float | None = None,
) -> ImuStep:
    """The IMU step (module docstring).

    Args:
        stream: the readings (:func:`read_imu_stream`).
        calibration: an offsets file, an :class:`~fusepose.imu.ImuCalibration` or ``"auto"``.
        skeleton, rest_pose: the subject (``rest_pose`` ``(J, 3)``).
        frame_times: ``(T,)`` camera frame times, s (``frame / fps``).
        triangulated: ``(T, J, 3)`` mm, for ``"auto"``.
        imus: sensors of the stream to use (all by default).
        time_offset: IMU clock minus camera clock, s, or ``"auto"``.
        max_gap: see :func:`~fusepose.imu.resample_orientations`.
        auto_window_s: with ``calibration="auto"``, the heading-drift window (None: the knots).
        max_offset_s: search range of ``time_offset="auto"``.
        auto_drift_knots_s: with ``calibration="auto"``, one piecewise-linear heading drift per
            sensor over the whole capture, knots this many s apart (``drift_knots_s`` of
            :func:`~fusepose.imu.calibrate_from_vision`; not with ``auto_window_s``); None (the
            default): a linear trend; 0: one fixed heading (:func:`auto_drift`).
    """
    bones = tuple(imus) if imus is not None else bone_sensors(skeleton, stream.bones)
    missing = [b for b in bones if b not in stream.bones]
    if missing:
        raise ValueError(f"the IMU file has no sensors {missing}; it has {list(stream.bones)}")
    joints = resolve_imu_joints(skeleton, bones)
    cols = torch.tensor([stream.bones.index(b) for b in bones], dtype=torch.long)
    q = stream.quaternions[:, cols]
    found = None
    if isinstance(time_offset, str):
        if time_offset != AUTO:
            raise ValueError(f"imu_time_offset must be seconds or 'auto', got {time_offset!r}")
        found = estimate_time_offset(
            stream.times,
            q,
            frame_times,
            triangulated,
            joints,
            skeleton,
            max_offset_s,
            rest_pose=rest_pose,
            return_details=True,
        )
        offset = found.offset_s
    else:
        offset = float(time_offset)
    q_frames = resample_orientations(stream.times, q, frame_times + offset, max_gap=max_gap)
    drift_model = vertical = None
    if isinstance(calibration, str) and calibration == AUTO:
        vertical, _ = vertical_from_vision(q_frames, triangulated, joints, rest_pose, skeleton)
        fps = 1.0 / float(frame_times.diff().median())
        window_s, knots_s, drift_model = auto_drift(auto_window_s, auto_drift_knots_s)
        cal = calibrate_from_vision(
            q_frames,
            triangulated,
            joints,
            rest_pose,
            skeleton,
            bones=bones,
            window_s=window_s,
            drift_knots_s=knots_s,
            fps=fps,
            frame_times=frame_times,
        )
        source = AUTO
    else:
        cal = (
            calibration
            if isinstance(calibration, ImuCalibration)
            else read_imu_calibration(calibration)
        )
        try:
            cal = cal.select(bones)
        except ValueError as e:  # name the file the offsets are missing from
            raise ValueError(
                f"{calibration}: {e}" if isinstance(calibration, str | PathLike) else str(e)
            ) from None
        cal = cal.with_rest(skeleton, rest_pose, joints)
        source = "file"
    G = cal.apply(q_frames.to(cal.q_ref.dtype), times=frame_times.to(cal.q_ref.dtype)).to(q_frames)
    return ImuStep(G, bones, joints, offset, found, cal, source, drift_model, vertical)
