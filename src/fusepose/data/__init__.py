"""Motion data: BVH motion capture, retargeting to the fusepose skeletons, motion sequences."""

from fusepose.data.bvh import BvhFormatError, BvhMotion, read_bvh
from fusepose.data.motion import MotionSequence
from fusepose.data.retarget import load_bvh, retarget

__all__ = ["BvhFormatError", "BvhMotion", "MotionSequence", "load_bvh", "read_bvh", "retarget"]
