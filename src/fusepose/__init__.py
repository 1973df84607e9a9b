"""fusepose: IMU-vision sensor fusion in kinematic space for 3D human pose estimation."""

from fusepose.skeleton import Skeleton

__version__ = "0.1.0"

__all__ = ["Skeleton", "__version__"]
