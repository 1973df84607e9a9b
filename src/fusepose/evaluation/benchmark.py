"""The paper's tables on a benchmark dataset from a user's 3D predictions (``fusepose eval
--dataset``).

The predictions (any 3D estimator's output, the paper's AlgTri baseline) are the ``baseline``;
NaiveFuse, KineFuse and (given a fusion-mode checkpoint) AdaDeepFuse fuse the dataset's IMUs on
top. :func:`run_benchmark` returns the metrics (``compute_metrics``' per-method figures for Tables
I, III and V, plus the threshold sweep of Table II and the IMU sets of Table IV) and the
:class:`~fusepose.evaluation.results.ExperimentResult` of the main setting.

Predictions file (``.npz``): ``subject`` ``(N,)`` int, ``sequence`` ``(N,)`` str (``walking2``,
``Directions-1``; Total Capture also the paper's ``W2``), ``frame`` ``(N,)`` int (0-based index
into the ground-truth file) and ``pose3d`` ``(N, J, 3)`` mm, in the dataset's own world axes
(Total Capture: Vicon, y up; Human3.6M: its world, z up), joints in the evaluation skeleton's
order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.data.benchmark import BenchmarkSequence, index_frames
from fusepose.evaluation.results import ExperimentResult, SequenceResult, compute_metrics
from fusepose.fusion import kine_fuse, naive_fuse
from fusepose.imu import IMU_SETS, resolve_imu_joints
from fusepose.io.errors import FormatError
from fusepose.io.safe_pickle import load_npz
from fusepose.skeleton import Skeleton

__all__ = ["Predictions", "load_predictions", "run_benchmark", "FUSIONS", "main_threshold"]

#: ``fn(pose_vis (T, J, 3), imu_rotations (T, K, 4), rest_pose (J, 3)) -> (T, J, 3)``
PoseFusion = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]

FUSIONS = ("naivefuse", "kinefuse", "adadeepfuse")


@dataclass
class Predictions:
    """Predicted poses by ``(subject, sequence)`` (``("S1", "walking2")``, sequence lower case):
    ``(frames (N,), poses (N, J, 3))`` in fusepose's world."""

    path: Path
    by_sequence: dict[tuple[str, str], tuple[torch.Tensor, torch.Tensor]]

    def of_subject(self, subject: str) -> torch.Tensor:
        """Every predicted pose of ``subject``, ``(M, J, 3)``."""
        parts = [p for (s, _), (_, p) in self.by_sequence.items() if s == subject]
        return torch.cat(parts) if parts else torch.empty(0)


def load_predictions(
    path: str | PathLike[str],
    skeleton: Skeleton,
    to_world: Callable[[torch.Tensor], torch.Tensor] = lambda x: x,
) -> Predictions:
    """Read a predictions ``.npz`` (module docstring); ``to_world`` maps its axes to fusepose's.

    Raises:
        FormatError: a missing array, wrong shapes, a repeated frame, non-finite poses.
    """
    path = Path(path)
    data = load_npz(path)
    for key in ("subject", "sequence", "frame", "pose3d"):
        if key not in data:
            raise FormatError(f"{path}: no array {key!r}; it has {sorted(data)} (see DATASETS.md)")
    pose = np.asarray(data["pose3d"], dtype=np.float64)
    n, J = pose.shape[0], skeleton.num_joints
    if pose.shape != (n, J, 3):
        raise FormatError(
            f"{path}[pose3d]: shape {pose.shape}, expected (N, {J}, 3) for "
            f"{J} joints of the evaluation skeleton"
        )
    for key in ("subject", "sequence", "frame"):
        if np.asarray(data[key]).shape != (n,):
            raise FormatError(
                f"{path}[{key}]: shape {np.asarray(data[key]).shape}, expected ({n},)"
            )
    try:
        subjects = np.asarray(data["subject"]).astype(np.int64)
        frames = np.asarray(data["frame"]).astype(np.int64)
    except (TypeError, ValueError) as err:
        raise FormatError(f"{path}: subject and frame must be integers ({err})") from None
    sequences = np.asarray(data["sequence"]).astype(str)
    poses = to_world(torch.from_numpy(pose))
    out: dict[tuple[str, str], tuple[torch.Tensor, torch.Tensor]] = {}
    keys = np.char.add(np.char.add(subjects.astype(str), "/"), np.char.lower(sequences))
    for key in np.unique(keys):
        rows = np.nonzero(keys == key)[0]
        f = torch.from_numpy(frames[rows])
        if len(torch.unique(f)) != len(f):
            raise FormatError(f"{path}: frames repeat for subject/sequence {key}")
        s, q = key.split("/", 1)
        out[(f"S{s}", q)] = (f, poses[torch.from_numpy(rows)])
    return Predictions(path, out)


def main_threshold(thresholds: Sequence[float]) -> float:
    """The threshold of Tables I, III, IV and V: the paper's 0.25 when swept, else the first."""
    return 0.25 if any(abs(t - 0.25) < 1e-12 for t in thresholds) else float(thresholds[0])


def _match(seq: BenchmarkSequence, preds: Predictions) -> torch.Tensor:
    key = (seq.subject, seq.sequence.lower())
    if key not in preds.by_sequence and seq.dataset == "totalcapture":
        key = (seq.subject, seq.name.lower())  # the paper's name, ``W2``
    if key not in preds.by_sequence:
        raise FormatError(
            f"{preds.path}: no predictions for {seq.subject} {seq.sequence} (the protocol "
            f"evaluates its frames {_frames_text(seq.frames)})"
        )
    frames, poses = preds.by_sequence[key]
    where = index_frames(frames, seq.frames)
    missing = seq.frames[where < 0]
    if len(missing):
        raise FormatError(
            f"{preds.path}: {seq.subject} {seq.sequence}: no prediction for {len(missing)} of the "
            f"{len(seq.frames)} evaluated frames, first frame {int(missing[0])} (the protocol "
            f"evaluates {_frames_text(seq.frames)}, align={seq.info.get('align', 'start')})"
        )
    pose = poses[where]
    if not bool(torch.isfinite(pose).all()):
        raise FormatError(f"{preds.path}: {seq.subject} {seq.sequence}: non-finite predictions")
    return pose


def _frames_text(frames: torch.Tensor) -> str:
    if len(frames) < 2:
        return f"frames {frames.tolist()}"
    return f"frames {int(frames[0])}, {int(frames[1])}, ... {int(frames[-1])}"


def _rest_poses(sequences, skeleton, lengths, predictions) -> dict[str, torch.Tensor]:
    out = {}
    for seq in sequences:
        if seq.subject in out:
            continue
        if lengths == "known":
            if seq.rest_pose is None:
                raise ValueError(
                    f"{seq.subject}: no known bone lengths (BVH); use --lengths estimated"
                )
            out[seq.subject] = seq.rest_pose.double()
        else:
            poses = predictions.of_subject(seq.subject).double()
            out[seq.subject] = skeleton.rest_pose(skeleton.estimate_bone_lengths(poses))
    return out


def _fuse(method: str, vis, imu, joints, rest, skeleton, threshold, adadeepfuse):
    if method == "naivefuse":
        return naive_fuse(vis, imu, joints, rest, skeleton, threshold).pose
    if method == "kinefuse":
        return kine_fuse(vis, imu, joints, rest, skeleton, threshold).pose
    with torch.no_grad():
        return adadeepfuse(vis, imu, rest)


def run_benchmark(
    sequences: list[BenchmarkSequence],
    predictions: Predictions,
    skeleton: Skeleton,
    methods: Sequence[str] = ("naivefuse", "kinefuse"),
    imu_set: str = "limbs8",
    thresholds: Sequence[float] = (0.25,),
    lengths: str = "known",
    adadeepfuse: PoseFusion | Predictions | None = None,
    adadeepfuse_imu_set: str | None = None,
    info: dict | None = None,
) -> tuple[dict, ExperimentResult]:
    """Fuse the dataset's IMUs on top of ``predictions`` and compute the paper's tables.

    Args:
        sequences: the protocol's test sequences (ground truth, IMUs, frames).
        predictions: the baseline's poses (:func:`load_predictions`).
        methods: fusions among :data:`FUSIONS`; ``adadeepfuse`` needs ``adadeepfuse``: a
            fusion-mode model ``fn(pose_vis, imu_rotations, rest_pose)``, or the poses an
            end-to-end model fused (:class:`Predictions`), for ``adadeepfuse_imu_set``.
        imu_set: the IMU set of Tables I, II, III and V; Table IV runs every set of
            :data:`fusepose.imu.IMU_SETS`.
        thresholds: the screening angles of Table II (radians); :func:`main_threshold` is used
            elsewhere.
        lengths: ``"known"`` (the dataset's rest bones, the paper) or ``"estimated"`` (the
            median bone lengths of the subject's predictions).

    Returns:
        ``(metrics, result)``: ``metrics`` is :func:`compute_metrics` of the main setting plus
        ``threshold_sweep`` (threshold -> method -> MPJPE) and ``imu_sets`` (set -> method ->
        ``mpjpe_mm``, ``seen``, ``unseen``).
    """
    for m in methods:
        if m not in FUSIONS:
            raise ValueError(f"unknown method {m!r}; choose among {', '.join(FUSIONS)}")
    if "adadeepfuse" in methods and adadeepfuse is None:
        raise ValueError("method adadeepfuse needs a fusion-mode checkpoint (--checkpoint)")
    if lengths not in ("known", "estimated"):
        raise ValueError(f"lengths must be 'known' or 'estimated', got {lengths!r}")
    if not thresholds:
        raise ValueError("give at least one threshold")
    if not sequences:
        raise ValueError("no test sequences")
    main = main_threshold(thresholds)
    vision = [_match(s, predictions) for s in sequences]
    rests = _rest_poses(sequences, skeleton, lengths, predictions)
    all_joints = sequences[0].imu_joints

    def columns(spec: str) -> tuple[tuple[int, ...], list[int]]:
        joints = resolve_imu_joints(skeleton, spec)
        return joints, [all_joints.index(j) for j in joints]

    def evaluate(spec: str, threshold: float, names: Sequence[str]) -> ExperimentResult:
        joints, cols = columns(spec)
        results = []
        for seq, vis in zip(sequences, vision, strict=True):
            imu = seq.imu_rotations[:, cols].double()
            rest = rests[seq.subject]
            poses = {"baseline": vis}
            for m in names:
                if m == "adadeepfuse" and spec != adadeepfuse_imu_set:
                    continue
                if m == "adadeepfuse" and isinstance(adadeepfuse, Predictions):
                    poses[m] = _match(seq, adadeepfuse)  # an end-to-end model's own output
                    continue
                poses[m] = _fuse(m, vis, imu, joints, rest, skeleton, threshold, adadeepfuse)
            results.append(
                SequenceResult(
                    name=seq.name,
                    subject=seq.subject,
                    seen=seq.seen,
                    fps=seq.fps,
                    gt=seq.gt.double(),
                    poses=poses,
                    imu_rotations=imu,
                    rest_pose=rest,
                    cameras=seq.cameras,
                )
            )
        return ExperimentResult(skeleton=skeleton, imu_joints=joints, sequences=results)

    result = evaluate(imu_set, main, methods)
    result.info.update(info or {})
    result.info.update(
        {
            "threshold_rad": main,
            "bone_lengths": lengths,
            "imu_set": imu_set,
            "test_frames": sum(int(s.gt.shape[0]) for s in sequences),
            "test_sequences": len(sequences),
        }
    )
    metrics = compute_metrics(result)
    sweep_methods = [m for m in methods if m in ("naivefuse", "kinefuse")]
    sweep: dict[str, dict[str, float]] = {}
    for t in thresholds:
        r = result if t == main else evaluate(imu_set, t, sweep_methods)
        m_t = compute_metrics(r)
        sweep[f"{t:g}"] = {m: m_t[m]["mpjpe_mm"] for m in ("baseline", *sweep_methods) if m in m_t}
    sets: dict[str, dict[str, dict]] = {}
    for spec in IMU_SETS:
        r = result if spec == imu_set else evaluate(spec, main, methods)
        m_s = compute_metrics(r)
        sets[spec] = {
            m: {k: m_s[m][k] for k in ("mpjpe_mm", "seen", "unseen") if k in m_s[m]}
            for m in m_s["methods"]
            if m in m_s
        }
    metrics["threshold_sweep"] = sweep
    metrics["imu_sets"] = sets
    metrics["info"] = dict(result.info)
    return metrics, result
