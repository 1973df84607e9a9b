"""Motion data: BVH motion capture, retargeting to the fusepose skeletons, motion sequences."""

from fusepose.data.bvh import BvhFormatError, BvhMotion, read_bvh

__all__ = ["BvhFormatError", "BvhMotion", "read_bvh"]
