"""Evaluation: metrics named after the protocols, experiment results, and the studio protocol.

- :mod:`~fusepose.evaluation.metrics`: ``mpjpe``, ``pa_mpjpe``, per-joint error, bone-length
  consistency, the one MPJPE every caller uses.
- :mod:`~fusepose.evaluation.results`: per-sequence results of the methods and the metrics
  dictionary (Tables I-V) computed from them.
- :mod:`~fusepose.evaluation.studio`: the paper's protocol run on the synthetic studio.
"""

from fusepose.evaluation.metrics import (
    bone_length_std,
    mpjpe,
    mpjpe_root_relative,
    mpjpe_sum_count,
    pa_mpjpe,
    per_joint_error,
)
from fusepose.evaluation.results import METHODS, ExperimentResult, SequenceResult, compute_metrics

__all__ = [
    "METHODS",
    "ExperimentResult",
    "SequenceResult",
    "bone_length_std",
    "compute_metrics",
    "mpjpe",
    "mpjpe_root_relative",
    "mpjpe_sum_count",
    "pa_mpjpe",
    "per_joint_error",
]
