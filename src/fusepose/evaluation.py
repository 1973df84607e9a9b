"""Experiment results in the shape of the paper's protocol, and their metrics.

An :class:`ExperimentResult` holds, for every test sequence, the ground truth and each method's
poses; :func:`compute_metrics` turns it into the figures of the paper's Table I (per sequence,
seen/unseen subjects, average), Table III (per joint) and Table V (IMU-related vs other joints),
as a JSON-ready dict (the report's ``metrics.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from fusepose.metrics import bone_length_std, per_joint_error
from fusepose.skeleton import Skeleton

#: Method keys in report order; ``baseline`` is the vision-only AlgTri.
METHODS = ("baseline", "naivefuse", "kinefuse", "adadeepfuse")


@dataclass
class SequenceResult:
    """One evaluated sequence.

    Attributes:
        name: sequence name in the paper's style (``W2``, ``A3``, ``FS3``).
        subject: subject name (``S1``...).
        seen: whether the subject is in the training split.
        fps: frame rate of the evaluated frames.
        gt: ``(T, J, 3)`` ground truth, mm.
        poses: method key -> ``(T, J, 3)`` estimate, mm (NaN where a method gave none).
        imu_rotations: ``(T, K, 4)`` the IMU bones' rotations relative to rest used by fusion.
        rest_pose: ``(J, 3)`` the rest pose given to the kinematic fusions.
        detections: optional ``(T, V, J, 2)`` 2D joints seen by the cameras (pixels).
        cameras: optional list of the V :class:`~fusepose.cameras.Camera` objects.
        part: which part of its performance this is, when filmed in several (e.g.
            ``"heading 17 deg"``); parts share ``subject`` and ``name`` and are merged in the
            metrics.
    """

    name: str
    subject: str
    seen: bool
    fps: float
    gt: torch.Tensor
    poses: dict[str, torch.Tensor]
    imu_rotations: torch.Tensor
    rest_pose: torch.Tensor
    detections: torch.Tensor | None = None
    cameras: list | None = None
    part: str = ""


@dataclass
class ExperimentResult:
    """All evaluated sequences of one experiment."""

    skeleton: Skeleton
    imu_joints: tuple[int, ...]
    sequences: list[SequenceResult]
    methods: tuple[str, ...] = ()
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.methods:
            present = {m for s in self.sequences for m in s.poses}
            self.methods = tuple(m for m in METHODS if m in present) + tuple(
                sorted(present - set(METHODS))
            )

    def describe(self) -> str:
        """``"5 test sequences, 182 frames"``; sequences sharing a subject and name (parts of one
        performance, e.g. a clip filmed at several headings) count once, their parts apart."""
        frames = sum(int(s.gt.shape[0]) for s in self.sequences)
        performances = len({(s.subject, s.name) for s in self.sequences})
        parts = "" if performances == len(self.sequences) else f" in {len(self.sequences)} parts"
        return f"{performances} test sequence{'s' * (performances != 1)}{parts}, {frames} frames"

    @property
    def imu_related(self) -> tuple[int, ...]:
        """Joints whose error IMUs can change directly: the IMU bones' end joints (Table V)."""
        return tuple(sorted(self.imu_joints))

    @property
    def others(self) -> tuple[int, ...]:
        """Non-root joints not related to an IMU."""
        related = set(self.imu_joints)
        return tuple(
            j for j in range(self.skeleton.num_joints) if j not in related and j != self.skeleton.root
        )


def _mean(x: torch.Tensor) -> float:
    return float(torch.nanmean(x.double()))


def compute_metrics(result: ExperimentResult) -> dict:
    """The figures of the paper's tables, JSON-ready.

    Returns a dict with, per method key: ``mpjpe_mm`` (all test frames and joints), ``per_joint``
    (name -> mm), ``per_sequence`` (``"S1/W2"`` -> mm; sequences of the same subject and name,
    e.g. a clip filmed at several headings, are one performance), ``seen`` / ``unseen`` per
    sequence name and averaged, ``imu_related_mm`` / ``others_mm``, ``bone_length_std_mm`` (mean
    over bones), and ``improvement_pct`` over the baseline. ``info`` of the experiment is copied under ``"info"``.
    """
    names = result.skeleton.names
    out: dict = {"info": dict(result.info), "methods": list(result.methods)}
    for method in result.methods:
        errs, per_seq, groups, stds = [], {}, {"seen": {}, "unseen": {}}, []
        for seq in result.sequences:
            if method not in seq.poses:
                continue
            e = per_joint_error(seq.poses[method].double(), seq.gt.double())  # (T, J)
            errs.append(e)
            per_seq.setdefault(f"{seq.subject}/{seq.name}", []).append(e)  # parts of one performance
            groups["seen" if seq.seen else "unseen"].setdefault(seq.name, []).append(e)
            stds.append(bone_length_std(seq.poses[method].double(), result.skeleton))
        if not errs:
            continue
        e = torch.cat(errs)
        entry = {
            "mpjpe_mm": _mean(e),
            "per_joint": {names[j]: _mean(e[:, j]) for j in range(len(names))},
            "per_sequence": {k: _mean(torch.cat(v)) for k, v in per_seq.items()},
            "imu_related_mm": _mean(e[:, list(result.imu_related)]),
            "others_mm": _mean(e[:, list(result.others)]),
            "bone_length_std_mm": _mean(torch.stack(stds)[:, [j for j in range(len(names)) if j != result.skeleton.root]]),
        }
        for group, by_name in groups.items():
            cells = {n: _mean(torch.cat(v)) for n, v in by_name.items()}
            if cells:
                cells["mean"] = _mean(torch.cat([torch.cat(v) for v in by_name.values()]))
            entry[group] = cells
        out[method] = entry
    if "baseline" in out:
        base = out["baseline"]["mpjpe_mm"]
        for method in result.methods:
            if method in out:
                out[method]["improvement_pct"] = 100.0 * (base - out[method]["mpjpe_mm"]) / base
    return out
