"""fusepose: IMU-vision sensor fusion in kinematic space for 3D human pose estimation."""

from fusepose.cameras import Camera
from fusepose.fusion import FusionResult, KineFuse, NaiveFuse, kine_fuse, naive_fuse
from fusepose.heatmaps import soft_argmax
from fusepose.kinematics import FKLayer, IKLayer, forward_kinematics, inverse_kinematics
from fusepose.skeleton import Skeleton
from fusepose.triangulation import triangulate

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "FKLayer",
    "FusionResult",
    "IKLayer",
    "KineFuse",
    "NaiveFuse",
    "Skeleton",
    "__version__",
    "forward_kinematics",
    "inverse_kinematics",
    "kine_fuse",
    "naive_fuse",
    "soft_argmax",
    "triangulate",
]
