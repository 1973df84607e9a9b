"""Datasets of the two training modes and the resumable, distributed batch order.

A sample is a dict of tensors: ``pose_gt (J, 3)``, ``rest_pose (J, 3)``, ``imu_rotations (K, 4)``,
``imu_valid (K,)``, and ``pose_vis (J, 3)`` (fusion mode) or ``images (V, 3, S, S)`` and
``projections (V, 3, 4)`` (end-to-end mode). Datasets implement ``__getitems__`` so a whole batch
is one indexing operation.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator

import torch
from torch.utils.data import Dataset, DistributedSampler

from fusepose.engine.config import DataConfig
from fusepose.engine.synthetic import corrupt, look_at_projections, render_blobs, synthetic_poses
from fusepose.skeleton import Skeleton


class TensorSamples(Dataset):
    """Samples held as stacked tensors ``{name: (N, ...)}``; ``render`` adds ``images`` lazily.

    Args:
        tensors: equal-length tensors.
        projections: optional ``(V, 3, 4)`` crop cameras shared by every sample (end-to-end).
        image_size: crop side when ``projections`` is given.
    """

    def __init__(
        self,
        tensors: dict[str, torch.Tensor],
        projections: torch.Tensor | None = None,
        image_size: int = 0,
    ) -> None:
        sizes = {k: v.shape[0] for k, v in tensors.items()}
        if len(set(sizes.values())) != 1:
            raise ValueError(f"tensors must share their first dim, got {sizes}")
        self.tensors, self.projections, self.image_size = tensors, projections, image_size

    def __len__(self) -> int:
        return next(iter(self.tensors.values())).shape[0]

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(indices, dtype=torch.long)
        batch = {k: v[idx] for k, v in self.tensors.items()}
        if self.projections is not None:
            batch["projections"] = self.projections.expand(len(indices), *self.projections.shape)
            batch["images"] = render_blobs(batch["pose_gt"], self.projections, self.image_size)
        return batch

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.__getitems__([index]).items()}


def _external(cfg: DataConfig, mode: str, skeleton: Skeleton) -> tuple[Dataset, Dataset]:
    modules = {
        "studio": "fusepose.engine.studio_fusion",
        "totalcapture": "fusepose.data.totalcapture",
        "human36m": "fusepose.data.human36m",
    }
    if cfg.source not in modules:
        raise ValueError(
            f"unknown data source {cfg.source!r}; choose synthetic, studio, totalcapture, human36m"
        )
    name = modules[cfg.source]
    try:
        module = importlib.import_module(name)
    except ImportError:
        module = None
    loader = getattr(module, "training_splits", None)
    if loader is None:
        raise RuntimeError(
            f"data source {cfg.source!r} needs {name}.training_splits(config, mode, skeleton) -> "
            "(train, test) datasets, which this installation does not provide yet; use "
            "data.source=synthetic (the built-in generator) meanwhile"
        )
    if cfg.source != "studio" and not cfg.root:
        raise ValueError(f"data source {cfg.source!r} needs data.root=<dataset folder>")
    return loader(cfg, mode, skeleton)


def build_datasets(cfg: DataConfig, mode: str) -> tuple[Dataset, Dataset, Skeleton]:
    """The train and test datasets of a config, and their skeleton.

    Raises:
        RuntimeError: when the configured source has no loader in this installation.
    """
    skeleton = Skeleton.preset(cfg.skeleton)
    if mode not in ("fusion", "end2end"):
        raise ValueError(f"mode must be 'fusion' or 'end2end', got {mode!r}")
    if cfg.source != "synthetic":
        train, test = _external(cfg, mode, skeleton)
        return train, test, skeleton
    out = []
    for split, num in ((0, cfg.num_train), (1, cfg.num_test)):
        g = torch.Generator().manual_seed(cfg.seed * 2 + split)
        samples = corrupt(
            synthetic_poses(num, skeleton, g), skeleton, g, cfg.imu_set,
            vision_noise_mm=cfg.vision_noise_mm, occlusion=cfg.occlusion,
            imu_noise_deg=cfg.imu_noise_deg,
        )
        samples.pop("global_rotations")
        if mode == "end2end":
            samples.pop("pose_vis")
            P = look_at_projections(cfg.num_views, cfg.image_size)
            out.append(TensorSamples(samples, P, cfg.image_size))
        else:
            out.append(TensorSamples(samples))
    return out[0], out[1], skeleton


class ResumableBatches:
    """Infinite stream of index batches, epoch after epoch, that can resume mid-epoch.

    The order of each epoch is :class:`torch.utils.data.DistributedSampler`'s (seeded by
    ``seed`` and the epoch, this rank's share); ``state()`` / ``load_state()`` record the epoch
    and the number of batches already consumed in it, so a resumed run continues with exactly
    the next batch.
    """

    def __init__(
        self, size: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1,
        shuffle: bool = True,
    ) -> None:
        per_rank = size // world_size
        if batch_size < 1 or per_rank < batch_size:
            raise ValueError(
                f"batch_size {batch_size} per rank needs at least {batch_size * world_size} samples, "
                f"the dataset has {size}"
            )
        self.sampler = DistributedSampler(
            range(size), num_replicas=world_size, rank=rank, shuffle=shuffle, seed=seed, drop_last=True
        )
        self.batch_size, self.epoch, self.position = batch_size, 0, 0

    @property
    def batches_per_epoch(self) -> int:
        return len(self.sampler) // self.batch_size

    def state(self) -> dict[str, int]:
        return {"epoch": self.epoch, "position": self.position}

    def load_state(self, state: dict[str, int]) -> None:
        self.epoch, self.position = int(state["epoch"]), int(state["position"])

    def remaining_in_epoch(self) -> list[list[int]]:
        """The batches of the current epoch not consumed yet."""
        self.sampler.set_epoch(self.epoch)
        order = list(self.sampler)
        b = self.batch_size
        return [order[i * b:(i + 1) * b] for i in range(self.position, self.batches_per_epoch)]

    def __iter__(self) -> Iterator[list[int]]:
        while True:
            for batch in self.remaining_in_epoch():
                self.position += 1
                yield batch
            self.epoch, self.position = self.epoch + 1, 0
