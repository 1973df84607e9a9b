"""IMUs: calibration (Eq. 5), alignment (Eq. 6), IMU sets, and finding the offsets and the clock
offset from the capture itself.

- :mod:`~fusepose.imu.alignment`: Eq. 5-6, IMU sets, static-pose offsets.
- :mod:`~fusepose.imu.calibration`: :class:`ImuCalibration` (offsets, ``apply``, TOML/JSON files).
- :mod:`~fusepose.imu.vision_calibration`: :func:`calibrate_from_vision`, heading drift.
- :mod:`~fusepose.imu.time_sync`: :func:`estimate_time_offset`, clock-rate check.
- :mod:`~fusepose.imu.drift`: the heading-drift track.
- :mod:`~fusepose.imu.orientation_calibration`: offsets from full orientations (markers).
- :mod:`~fusepose.imu.resample`: orientation streams onto camera frames.
"""

from fusepose.imu.alignment import (
    IMU_SETS,
    average_quaternions,
    calibrate,
    imu_bone_vectors,
    imu_local_rotations,
    normalize_readings,
    readings_mask_to_nan,
    relative_to_rest,
    resolve_imu_joints,
    sensor_to_bone_offsets,
)
from fusepose.imu.calibration import TWIST_SOURCES, ImuCalibration, default_rest_frames
from fusepose.imu.orientation_calibration import calibrate_from_orientations
from fusepose.imu.resample import resample_orientations
from fusepose.imu.time_sync import ClockDriftWarning, TimeOffset, estimate_time_offset
from fusepose.imu.vision_calibration import calibrate_from_vision, fit_bone_axes

__all__ = [
    "IMU_SETS",
    "TWIST_SOURCES",
    "ClockDriftWarning",
    "ImuCalibration",
    "TimeOffset",
    "average_quaternions",
    "calibrate",
    "calibrate_from_orientations",
    "calibrate_from_vision",
    "default_rest_frames",
    "estimate_time_offset",
    "fit_bone_axes",
    "imu_bone_vectors",
    "imu_local_rotations",
    "normalize_readings",
    "readings_mask_to_nan",
    "relative_to_rest",
    "resample_orientations",
    "resolve_imu_joints",
    "sensor_to_bone_offsets",
]
