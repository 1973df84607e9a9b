"""The test-time fusions of the paper: NaiveFuse (Eq. 7) and KineFuse (Alg. 1)."""

from fusepose.fusion.kinematic import KineFuse, kine_fuse
from fusepose.fusion.naive import NaiveFuse, naive_fuse
from fusepose.fusion.result import FusionResult

__all__ = ["FusionResult", "KineFuse", "NaiveFuse", "kine_fuse", "naive_fuse"]
