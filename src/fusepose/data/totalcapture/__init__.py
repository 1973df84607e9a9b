"""Total Capture (Trumble et al. 2017): readers, the paper's protocol, datasets for the engine.

- :mod:`~fusepose.data.totalcapture.files`: every file's reader (``.sensors``, IMU offsets,
  ground truth, ``calibration.cal``), units and axes converted once (fusepose world: z up, mm).
- :mod:`~fusepose.data.totalcapture.layout`: finding the files under a root, case-insensitively.
- :mod:`~fusepose.data.totalcapture.sequences`: one sequence on ``totalcapture16`` (ground truth,
  IMU rotations relative to rest, the BVH's rest bones).
- :mod:`~fusepose.data.totalcapture.training`: :func:`training_splits` for ``fusepose train``.
"""

from fusepose.data.totalcapture.files import (
    SENSOR_NAMES,
    VICON_JOINTS,
    SensorStream,
    read_cameras,
    read_gt_orientations,
    read_gt_positions,
    read_imu_offsets,
    read_sensors,
    vicon_to_world,
    world_to_vicon,
)
from fusepose.data.totalcapture.layout import MissingFileError, TotalCaptureTree
from fusepose.data.totalcapture.sequences import JOINT_MAP, load_cameras, load_sequence
from fusepose.data.totalcapture.training import eval_sequences, training_splits

__all__ = [
    "JOINT_MAP",
    "SENSOR_NAMES",
    "VICON_JOINTS",
    "MissingFileError",
    "SensorStream",
    "TotalCaptureTree",
    "load_cameras",
    "load_sequence",
    "read_cameras",
    "read_gt_orientations",
    "read_gt_positions",
    "read_imu_offsets",
    "read_sensors",
    "eval_sequences",
    "training_splits",
    "vicon_to_world",
    "world_to_vicon",
]
