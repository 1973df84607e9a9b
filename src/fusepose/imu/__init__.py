"""IMUs: calibration (Eq. 5), alignment (Eq. 6), IMU sets, and finding the offsets and the clock
offset from the capture itself.

- :mod:`~fusepose.imu.alignment`: Eq. 5-6, IMU sets, static-pose offsets.
- :mod:`~fusepose.imu.calibration`: :class:`ImuCalibration` (offsets, ``apply``, TOML/JSON files).
- :mod:`~fusepose.imu.vision_calibration`: :func:`calibrate_from_vision`, heading drift.
- :mod:`~fusepose.imu.time_sync`: :func:`estimate_time_offset`, clock-rate check.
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

__all__ = [
    "IMU_SETS", "average_quaternions", "calibrate", "imu_bone_vectors", "imu_local_rotations",
    "normalize_readings", "readings_mask_to_nan", "relative_to_rest", "resolve_imu_joints",
    "sensor_to_bone_offsets",
]
