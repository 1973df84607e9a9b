"""A user's own capture: their 2D detections, camera rig and IMU files -> fused 3D poses + exports.

- :mod:`~fusepose.capture.keypoints`: detector layouts (OpenPose BODY_25/BODY_25B, COCO-17) mapped
  onto fusepose skeletons; OpenPose JSON folders read into arrays.
- :mod:`~fusepose.capture.imu_files`: the IMU orientation CSV, the calibration offsets file,
  resampling onto camera frames.
- :mod:`~fusepose.capture.ahrs`: orientation from raw gyro/accelerometer/magnetometer samples.
- :mod:`~fusepose.capture.pipeline`: :func:`fuse_capture` and :class:`CaptureResult` exports.
"""

from fusepose.capture.ahrs import mahony_filter, read_xio_csv
from fusepose.capture.imu_files import (
    ImuCalibration,
    ImuStream,
    read_imu_calibration,
    read_imu_csv,
    resample_orientations,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.capture.keypoints import (
    Detections,
    KeypointMap,
    keypoint_map,
    map_keypoints,
    read_openpose_folders,
)
from fusepose.capture.pipeline import CaptureResult, fuse_capture

__all__ = [
    "CaptureResult", "Detections", "ImuCalibration", "ImuStream", "KeypointMap", "fuse_capture",
    "keypoint_map", "mahony_filter", "map_keypoints", "read_imu_calibration", "read_imu_csv",
    "read_openpose_folders", "read_xio_csv", "resample_orientations", "write_imu_calibration",
    "write_imu_csv",
]
