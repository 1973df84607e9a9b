"""The engine's datasets from a ``fusepose prepare`` cache (``--set data.root=CACHE``).

Fusion mode: the cache's ground truth, IMUs and rest poses, with a vision pose made by the
synthetic source's error model (:func:`fusepose.data.benchmark.stack_samples`). End-to-end mode:
the cache's JPEG crops and their cameras (a cache prepared with ``--crops``).
"""

from __future__ import annotations

from pathlib import Path

import torch

from fusepose.data.benchmark import stack_samples
from fusepose.data.crops import CropSamples
from fusepose.data.prepare import load_cache
from fusepose.engine.data import TensorSamples
from fusepose.imu import resolve_imu_joints
from fusepose.skeleton import Skeleton

__all__ = ["training_splits"]

_SKELETONS = {"totalcapture": "totalcapture16", "human36m": "human36m17"}


def training_splits(cfg, mode: str, skeleton: Skeleton):
    """``(train, test)`` datasets of the cache at ``cfg.root``."""
    cache = load_cache(cfg.root)
    dataset = cache["options"]["dataset"]
    if cfg.source != dataset:
        raise ValueError(f"{cfg.root} is a {dataset} cache; data.source is {cfg.source!r}")
    if cfg.skeleton != _SKELETONS[dataset]:
        raise ValueError(f"{cfg.root}: a {dataset} cache needs data.skeleton={_SKELETONS[dataset]}")
    limbs = resolve_imu_joints(skeleton, "limbs8")
    out = []
    for k, split in enumerate(("train", "test")):
        a = cache[split]
        if "pose_gt" not in a:
            raise ValueError(
                f"{cfg.root}: the cache has no {split} frames (prepared with "
                f"--split {cache['options']['splits']}); prepare both splits to train"
            )
        samples = stack_samples(
            torch.from_numpy(a["pose_gt"]),
            torch.from_numpy(a["imu_rotations"]),
            torch.from_numpy(a["rest_pose"]),
            limbs,
            skeleton,
            cfg.imu_set,
            cfg.vision_noise_mm,
            cfg.occlusion,
            cfg.seed + k,
        )
        if mode == "fusion":
            out.append(TensorSamples(samples))
            continue
        if "crops" not in a:
            raise ValueError(
                f"{cfg.root}: end-to-end training needs crops: fusepose prepare {dataset} --crops"
            )
        samples.pop("pose_vis")
        samples["projections"] = torch.from_numpy(a["projections"])
        root = Path(cfg.root)
        out.append(CropSamples(samples, [[root / p for p in row] for row in a["crops"]]))
    return out[0], out[1]
