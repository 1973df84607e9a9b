"""The test-time fusions of the paper: NaiveFuse (Eq. 7) and KineFuse (Alg. 1)."""

from fusepose.fusion.kinematic import KineFuse, compiled_kine_fuse, kine_fuse
from fusepose.fusion.naive import NaiveFuse, naive_fuse
from fusepose.fusion.result import FusionResult

__all__ = [
    "FusionResult",
    "KineFuse",
    "NaiveFuse",
    "compiled_kine_fuse",
    "kine_fuse",
    "naive_fuse",
]
