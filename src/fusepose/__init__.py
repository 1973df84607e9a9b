"""fusepose: IMU-vision sensor fusion in kinematic space for 3D human pose estimation."""

from fusepose._version import __version__
from fusepose.data import MotionSequence, load_bvh, read_bvh
from fusepose.fusion import FusionResult, KineFuse, NaiveFuse, kine_fuse, naive_fuse
from fusepose.geometry.cameras import Camera
from fusepose.geometry.triangulation import triangulate
from fusepose.kinematics import (
    FKLayer,
    IKLayer,
    compiled_forward_kinematics,
    compiled_inverse_kinematics,
    forward_kinematics,
    inverse_kinematics,
)
from fusepose.models.adafuse import AdaDeepFuse
from fusepose.models.heatmaps import soft_argmax
from fusepose.skeleton import Skeleton

__all__ = [
    "AdaDeepFuse",
    "Camera",
    "FKLayer",
    "FusionResult",
    "IKLayer",
    "KineFuse",
    "MotionSequence",
    "NaiveFuse",
    "Skeleton",
    "__version__",
    "compiled_forward_kinematics",
    "compiled_inverse_kinematics",
    "forward_kinematics",
    "inverse_kinematics",
    "kine_fuse",
    "load_bvh",
    "naive_fuse",
    "read_bvh",
    "soft_argmax",
    "triangulate",
]
