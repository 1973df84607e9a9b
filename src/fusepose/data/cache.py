"""The engine's datasets and the evaluation's sequences from a ``fusepose prepare`` cache
(``--set data.root=CACHE``, ``fusepose eval --dataset ... --root CACHE``).

Fusion mode: the cache's ground truth, IMUs and rest poses, with a vision pose made by the
synthetic source's error model (:func:`fusepose.data.benchmark.stack_samples`). End-to-end mode:
the cache's JPEG crops and their cameras (a cache prepared with ``--crops``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from fusepose.data.benchmark import BenchmarkSequence, stack_samples
from fusepose.data.crops import CropSamples
from fusepose.data.prepare import load_cache
from fusepose.data.samples import TensorSamples
from fusepose.imu import resolve_imu_joints
from fusepose.skeleton import Skeleton

__all__ = ["training_splits", "split_dataset", "cache_sequences", "SKELETONS"]

#: The evaluation skeleton of each dataset.
SKELETONS = {"totalcapture": "totalcapture16", "human36m": "human36m17"}


def _check(cache: dict, root, source: str, skeleton_name: str) -> str:
    dataset = cache["options"]["dataset"]
    if source != dataset:
        raise ValueError(f"{root} is a {dataset} cache, not {source!r}")
    if skeleton_name != SKELETONS[dataset]:
        raise ValueError(f"{root}: a {dataset} cache needs data.skeleton={SKELETONS[dataset]}")
    return dataset


def split_dataset(cache: dict, root, split: str, cfg, skeleton: Skeleton, mode: str, seed: int):
    """The :class:`TensorSamples` (fusion) or :class:`CropSamples` (end-to-end) of one split,
    and the ``(subject, sequence, frame)`` arrays of its samples."""
    a = cache[split]
    if "pose_gt" not in a:
        raise ValueError(
            f"{root}: the cache has no {split} frames (prepared with --split "
            f"{cache['options']['splits']}); prepare that split too"
        )
    keep = np.isfinite(a["pose_gt"]).all(axis=(1, 2))
    a = {k: v[keep] for k, v in a.items()}
    samples = stack_samples(
        torch.from_numpy(a["pose_gt"]),
        torch.from_numpy(a["imu_rotations"]),
        torch.from_numpy(a["rest_pose"]),
        resolve_imu_joints(skeleton, "limbs8"),
        skeleton,
        cfg.imu_set,
        cfg.vision_noise_mm,
        cfg.occlusion,
        seed,
    )
    keys = (a["subject"], a["sequence"], a["frame"])
    if mode == "fusion":
        return TensorSamples(samples), keys
    if "crops" not in a:
        raise ValueError(
            f"{root}: end-to-end needs crops: fusepose prepare {cache['options']['dataset']} "
            "--crops"
        )
    samples.pop("pose_vis")
    samples["projections"] = torch.from_numpy(a["projections"])
    root = Path(root)
    return CropSamples(samples, [[root / p for p in row] for row in a["crops"]]), keys


def training_splits(cfg, mode: str, skeleton: Skeleton):
    """``(train, test)`` datasets of the cache at ``cfg.root``."""
    cache = load_cache(cfg.root)
    _check(cache, cfg.root, cfg.source, cfg.skeleton)
    return tuple(
        split_dataset(cache, cfg.root, split, cfg, skeleton, mode, cfg.seed + k)[0]
        for k, split in enumerate(("train", "test"))
    )


def cache_sequences(root, dataset: str, protocol) -> list[BenchmarkSequence]:
    """The cache's test split as evaluated sequences (ground truth, IMUs, known rest poses).

    Raises:
        ValueError: the cache is of another dataset, or its alignment is not ``protocol``'s.
    """
    from fusepose.data.protocols import tc_short_name

    cache = load_cache(root)
    _check(cache, root, dataset, SKELETONS[dataset])
    options = cache["options"]
    if dataset == "totalcapture" and options["align"] != protocol.align:
        raise ValueError(
            f"{root}: the cache was prepared with --align {options['align']}; evaluate with the "
            "same --align or prepare another cache"
        )
    if protocol.stride % 8:
        raise ValueError(
            f"{root}: the cache holds every 8th test frame; --stride must be a multiple of 8, "
            f"got {protocol.stride}"
        )
    a = cache["test"]
    if "pose_gt" not in a:
        raise ValueError(f"{root}: the cache has no test split; fusepose prepare --split test")
    skeleton = Skeleton.preset(SKELETONS[dataset])
    joints = resolve_imu_joints(skeleton, "limbs8")
    out = []
    keys = np.char.add(np.char.add(a["subject"].astype(str), "/"), a["sequence"].astype(str))
    _, first = np.unique(keys, return_index=True)
    for key in keys[np.sort(first)]:
        rows = np.nonzero(keys == key)[0]
        rows = rows[np.argsort(a["frame"][rows], kind="stable")][:: protocol.stride // 8]
        subject, sequence = key.split("/", 1)
        name = tc_short_name(sequence) if dataset == "totalcapture" else sequence.split("-")[0]
        out.append(
            BenchmarkSequence(
                dataset=dataset,
                subject=subject,
                sequence=sequence,
                name=name,
                seen=protocol.is_seen(subject),
                fps=60.0 if dataset == "totalcapture" else 50.0,
                frames=torch.from_numpy(a["frame"][rows]),
                gt=torch.from_numpy(a["pose_gt"][rows]).double(),
                imu_rotations=torch.from_numpy(a["imu_rotations"][rows]).double(),
                imu_joints=joints,
                rest_pose=torch.from_numpy(a["rest_pose"][rows[0]]).double(),
                info={"source": str(root), "align": options["align"]},
            )
        )
    return out
