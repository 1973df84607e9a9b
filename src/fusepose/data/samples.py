"""Samples as PyTorch datasets: stacked tensors, and end-to-end crops rendered or read per batch.

A sample is a dict of tensors: ``pose_gt (J, 3)``, ``rest_pose (J, 3)``, ``imu_rotations (K, 4)``,
``imu_valid (K,)``, and ``pose_vis (J, 3)`` (fusion mode) or ``images (V, 3, S, S)`` and
``projections (V, 3, 4)`` (end-to-end mode). Datasets implement ``__getitems__`` so a whole batch
is one indexing operation. Every data source (the studio, the random poses, Total Capture,
Human3.6M, a ``fusepose prepare`` cache) gives its samples through these classes.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from fusepose.skeleton import Skeleton

#: The ImageNet statistics the pretrained encoders expect images normalised with.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def imagenet_normalize(images: torch.Tensor) -> torch.Tensor:
    """``(..., 3, H, W)`` RGB in [0, 1] -> normalised with :data:`IMAGENET_MEAN` / ``_STD``."""
    mean = images.new_tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = images.new_tensor(IMAGENET_STD).view(3, 1, 1)
    return (images - mean) / std


class TensorSamples(Dataset):
    """Samples held as stacked tensors ``{name: (N, ...)}``; ``render`` adds ``images`` lazily.

    Args:
        tensors: equal-length tensors.
    """

    def __init__(self, tensors: dict[str, torch.Tensor]) -> None:
        sizes = {k: v.shape[0] for k, v in tensors.items()}
        if len(set(sizes.values())) != 1:
            raise ValueError(f"tensors must share their first dim, got {sizes}")
        self.tensors = tensors

    def __len__(self) -> int:
        return next(iter(self.tensors.values())).shape[0]

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(indices, dtype=torch.long)
        return {k: v[idx] for k, v in self.tensors.items()}

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.__getitems__([index]).items()}


class CropSamples(TensorSamples):
    """End-to-end samples: each batch's crops rendered from its ground truth by the studio
    renderer (:func:`fusepose.data.synthetic.render.render_crops`), ImageNet-normalised, with
    their crop cameras as ``projections (B, V, 3, 4)`` (crop pixels, mm).

    Args:
        tensors: equal-length tensors holding at least ``pose_gt (N, J, 3)``.
        cameras: the ``V`` source cameras filming the samples.
        image_size: crop side in pixels.
        skeleton: the joint tree (for the capsule body).
    """

    def __init__(
        self, tensors: dict[str, torch.Tensor], cameras, image_size: int, skeleton: Skeleton
    ) -> None:
        super().__init__(tensors)
        self.cameras, self.size, self.skeleton = list(cameras), image_size, skeleton

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        from fusepose.data.synthetic.render import render_crops
        from fusepose.geometry.cameras import stack_projections

        batch = super().__getitems__(indices)
        crops = render_crops(
            batch["pose_gt"].double(),
            self.skeleton,
            self.cameras,
            self.size,
            as_float=True,
            seed=int(indices[0]),
        )
        src = stack_projections(self.cameras).to(torch.float64)  # (V, 3, 4) = K [R | t]
        K_src = torch.stack([c.K.to(torch.float64) for c in self.cameras])
        P = crops.K @ torch.linalg.inv(K_src) @ src  # crop K [R | t]
        batch["images"] = imagenet_normalize(crops.images.float())
        batch["projections"] = P.float()
        return batch
