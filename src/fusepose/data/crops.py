"""Image crops of the benchmark datasets and the cameras that see them.

- :func:`gt_box`: a square crop box around the ground truth projected into a view (a margin
  around the joints); :func:`tlbr_box`: a square box around a given one (the Human3.6M labels'
  boxes).
- :func:`cut_crop`: the crop of an image, resized, and the camera updated for crop and resize
  (:meth:`fusepose.geometry.cameras.Camera.crop_and_resize`); parts of the box outside the image
  are black.
- :func:`video_frames`: the frames of a video through PyAV (the ``video`` extra).
- :class:`CropSamples`: end-to-end samples read from JPEG crops (a ``fusepose prepare --crops``
  cache): ``images (V, 3, S, S)`` ImageNet-normalised and ``projections (V, 3, 4)``;
  :class:`LiveCrops`: the same cut on the fly from full images (Human3.6M's ``processed/``).

The projection matrices ignore lens distortion (Total Capture's single radial term, Human3.6M's
distorted ``imageSequence`` frames): use undistorted images where they exist.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import torch

from fusepose.data.samples import TensorSamples, imagenet_normalize
from fusepose.geometry.cameras import Camera

__all__ = [
    "gt_box",
    "tlbr_box",
    "cut_crop",
    "video_frames",
    "encode_jpeg",
    "read_jpeg",
    "CropSamples",
    "LiveCrops",
]


def gt_box(camera: Camera, pose: torch.Tensor, margin: float = 1.25) -> tuple[int, int, int]:
    """``(left, top, side)`` integer square box around ``pose`` ``(J, 3)`` seen by ``camera``:
    the joints' pixel extent, its longer side times ``margin``, centred."""
    uv = camera.project(pose.to(camera.K))
    lo, hi = uv.amin(0), uv.amax(0)
    centre = (lo + hi) / 2
    side = max(float((hi - lo).max()) * margin, 16.0)
    left = math.floor(float(centre[0]) - side / 2 + 0.5)
    top = math.floor(float(centre[1]) - side / 2 + 0.5)
    return left, top, int(math.ceil(side))


def tlbr_box(tlbr, margin: float = 1.0) -> tuple[int, int, int] | None:
    """``(left, top, side)`` square box around a given ``top, left, bottom, right`` box (the
    learnable-triangulation labels' ``bbox_by_camera_tlbr``), its longer side times ``margin``;
    None for an all-zero box (the view is missing)."""
    top, left, bottom, right = (float(v) for v in tlbr)
    if top == left == bottom == right == 0.0:
        return None
    side = max(bottom - top, right - left) * margin
    cx, cy = (left + right) / 2, (top + bottom) / 2
    return (
        math.floor(cx - side / 2 + 0.5),
        math.floor(cy - side / 2 + 0.5),
        max(int(math.ceil(side)), 1),
    )


def cut_crop(
    image: torch.Tensor, camera: Camera, box: tuple[int, int, int], size: int
) -> tuple[torch.Tensor, Camera]:
    """Crop ``image`` ``(3, H, W)`` uint8 to the square ``box = (left, top, side)`` resized to
    ``size``; returns ``(crop (3, size, size) uint8, camera of the crop)``."""
    from torchvision.transforms.v2 import functional as F

    left, top, side = box
    crop = F.resized_crop(image, top, left, side, side, [size, size], antialias=True)
    edges = (left - 0.5, top - 0.5, left + side - 0.5, top + side - 0.5)
    return crop, camera.crop_and_resize(edges, (size, size))


def video_frames(path: str | Path) -> Iterator[torch.Tensor]:
    """Every frame of a video as ``(3, H, W)`` uint8 RGB, decoded by PyAV."""
    try:
        import av
    except ImportError:
        raise RuntimeError("decoding videos needs PyAV: pip install 'fusepose[video]'") from None
    try:
        container = av.open(str(path))
    except av.error.FFmpegError as err:
        raise RuntimeError(f"{path}: cannot open the video ({err})") from None
    with container:
        for frame in container.decode(video=0):
            yield torch.from_numpy(frame.to_ndarray(format="rgb24")).permute(2, 0, 1)


def encode_jpeg(image: torch.Tensor, quality: int = 90) -> bytes:
    """``(3, H, W)`` uint8 -> JPEG bytes (Pillow, the ``video`` extra)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image.permute(1, 2, 0).contiguous().numpy()).save(buf, "JPEG", quality=quality)
    return buf.getvalue()


def read_jpeg(path: str | Path) -> torch.Tensor:
    """A JPEG (or any image Pillow reads) as ``(3, H, W)`` uint8 RGB."""
    import numpy as np
    from PIL import Image

    try:
        with Image.open(path) as img:
            array = np.asarray(img.convert("RGB"))
    except OSError as err:
        raise RuntimeError(f"{path}: not a readable image ({err})") from None
    return torch.from_numpy(array.copy()).permute(2, 0, 1)


class CropSamples(TensorSamples):
    """End-to-end samples: the per-sample tensors plus ``V`` JPEG crops each.

    Args:
        tensors: ``{name: (N, ...)}`` (``pose_gt``, ``rest_pose``, ``imu_rotations``,
            ``imu_valid``, ``projections (N, V, 3, 4)``).
        files: ``N`` lists of ``V`` crop paths.
    """

    def __init__(self, tensors: dict[str, torch.Tensor], files: Sequence[Sequence[Path]]) -> None:
        super().__init__(tensors)
        if len(files) != len(self):
            raise ValueError(f"{len(files)} crop lists for {len(self)} samples")
        self.files = [list(f) for f in files]

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        batch = super().__getitems__(indices)
        images = []
        for i in indices:
            views = [read_jpeg(p).float() / 255.0 for p in self.files[i]]
            images.append(imagenet_normalize(torch.stack(views)))
        batch["images"] = torch.stack(images)
        return batch


class LiveCrops(TensorSamples):
    """End-to-end samples whose crops are cut when a batch is drawn, from full images.

    Args:
        tensors: the stacked samples of ``sequences`` in order (``pose_gt`` ...; ``pose_vis`` is
            dropped), one per frame.
        sequences: the :class:`~fusepose.data.benchmark.BenchmarkSequence` objects, each with
            its ``cameras`` and optionally ``info["boxes"]`` ``(T, V, 4)`` tlbr.
        image: ``fn(sequence, camera, frame) -> path`` of a full image.
        size: crop side.
    """

    def __init__(self, tensors: dict[str, torch.Tensor], sequences, image, size: int) -> None:
        tensors = {k: v for k, v in tensors.items() if k != "pose_vis"}
        super().__init__(tensors)
        counts = [len(s.frames) for s in sequences]
        if sum(counts) != len(self):
            raise ValueError(f"{sum(counts)} frames in the sequences for {len(self)} samples")
        self.sequences, self.image, self.size = list(sequences), image, size
        self.owner = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
        self.start = torch.cumsum(torch.tensor([0, *counts[:-1]]), 0)

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        batch = super().__getitems__(indices)
        images, projections = [], []
        for i in indices:
            s = int(self.owner[i])
            seq, k = self.sequences[s], i - int(self.start[s])
            boxes = seq.info.get("boxes")
            views, proj = [], []
            for v, cam in enumerate(seq.cameras):
                box = tlbr_box(boxes[k, v]) if boxes is not None else None
                box = box or gt_box(cam, seq.gt[k])
                crop, crop_cam = cut_crop(
                    read_jpeg(self.image(seq, cam, int(seq.frames[k]))), cam, box, self.size
                )
                views.append(imagenet_normalize(crop.float() / 255.0))
                proj.append(crop_cam.projection_matrix().float())
            images.append(torch.stack(views))
            projections.append(torch.stack(proj))
        batch["images"] = torch.stack(images)
        batch["projections"] = torch.stack(projections)
        return batch
