"""fusepose: IMU-vision sensor fusion in kinematic space for 3D human pose estimation."""

from fusepose.cameras import Camera
from fusepose.data import MotionSequence, load_bvh, read_bvh
from fusepose.fusion import FusionResult, KineFuse, NaiveFuse, kine_fuse, naive_fuse
from fusepose.heatmaps import soft_argmax
from fusepose.kinematics import (
    FKLayer,
    IKLayer,
    compiled_forward_kinematics,
    compiled_inverse_kinematics,
    forward_kinematics,
    inverse_kinematics,
)
from fusepose.models.adafuse import AdaDeepFuse
from fusepose.skeleton import Skeleton
from fusepose.triangulation import triangulate

__version__ = "0.1.0"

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
