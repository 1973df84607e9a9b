"""2D encoder: a torchvision ResNet, a deconvolution head (joint heatmaps) and a confidence head.

The heatmap head is the "simple baselines" one (stride-2 transposed convolutions, batch norm,
ReLU, then a 1x1 convolution to one map per joint); the confidence head is the one of learnable
triangulation (Iskakov et al.): global pooling of the encoder features, a small MLP and a
softplus, one non-negative weight per joint and view for the algebraic triangulation.

ImageNet weights are never downloaded: ``pretrained="imagenet"`` loads torchvision's file when it
is already in the torch hub cache (``torch.hub.get_dir()/checkpoints``), a path loads that file,
and otherwise a warning says they are missing and the encoder starts from random weights.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import torch
from torch import nn

DEPTHS = (18, 34, 50, 101, 152)


def _resnet(depth: int) -> tuple[nn.Module, object]:
    try:
        import torchvision.models as tvm
    except ImportError as err:  # pragma: no cover - torchvision is in the test extra
        raise ImportError(
            "the image backbone needs torchvision: pip install 'fusepose[vision]'"
        ) from err
    if depth not in DEPTHS:
        raise ValueError(f"backbone depth must be one of {DEPTHS}, got {depth}")
    weights = getattr(tvm, f"ResNet{depth}_Weights").IMAGENET1K_V1
    return getattr(tvm, f"resnet{depth}")(weights=None), weights


def load_imagenet_weights(encoder: nn.Module, weights: object, pretrained: str | os.PathLike) -> bool:
    """Load ImageNet weights into ``encoder`` without downloading; True when loaded.

    Args:
        encoder: a torchvision ResNet.
        weights: its torchvision weights enum entry (gives the cache file name).
        pretrained: ``"imagenet"`` (look in the torch hub cache) or a path to a state dict.
    """
    if str(pretrained) == "imagenet":
        path = Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(weights.url)
        where = f"the torch hub cache ({path})"
    else:
        path = Path(pretrained)
        where = str(path)
    if not path.is_file():
        warnings.warn(
            f"ImageNet weights are missing: nothing at {where}; the encoder starts from random "
            "weights (fusepose never downloads; place the file there or give its path)",
            stacklevel=3,
        )
        return False
    state = torch.load(path, map_location="cpu", weights_only=True)
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = encoder.load_state_dict(state, strict=False)
    if unexpected or [k for k in missing if not k.startswith("fc.")]:
        raise ValueError(f"{path}: not a ResNet state dict (missing {missing}, unexpected {unexpected})")
    return True


class PoseBackbone(nn.Module):
    """ResNet encoder + deconvolution heatmap head + per-view confidence head.

    Args:
        num_joints: J.
        depth: ResNet depth, one of 18, 34, 50, 101, 152.
        deconv_layers: number of stride-2 transposed convolutions (each doubles the resolution).
        deconv_channels: their width.
        pretrained: None (random), ``"imagenet"`` (hub cache only) or a path to a state dict.

    ``forward(images (N, 3, H, W)) -> (heatmaps (N, J, H/32 * 2^d, W/32 * 2^d), confidences (N, J))``.
    Images are expected normalised with the ImageNet mean and std.
    """

    def __init__(
        self,
        num_joints: int,
        depth: int = 50,
        deconv_layers: int = 3,
        deconv_channels: int = 256,
        pretrained: str | os.PathLike | None = None,
    ) -> None:
        super().__init__()
        net, weights = _resnet(depth)
        self.pretrained_loaded = (
            load_imagenet_weights(net, weights, pretrained) if pretrained else False
        )
        self.encoder = nn.Sequential(
            net.conv1, net.bn1, net.relu, net.maxpool, net.layer1, net.layer2, net.layer3, net.layer4
        )
        channels = net.fc.in_features
        layers: list[nn.Module] = []
        width = channels
        for _ in range(deconv_layers):
            layers += [
                nn.ConvTranspose2d(width, deconv_channels, 4, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(deconv_channels),
                nn.ReLU(inplace=True),
            ]
            width = deconv_channels
        self.deconv = nn.Sequential(*layers)
        self.final = nn.Conv2d(width, num_joints, kernel_size=1)
        self.confidence = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(channels, 256), nn.ReLU(inplace=True),
            nn.Linear(256, num_joints), nn.Softplus(),
        )
        self.stride = 32 // (2**deconv_layers)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(images.shape)}")
        features = self.encoder(images)
        heatmaps = self.final(self.deconv(features))
        confidences = self.confidence(features) + 1e-4
        return heatmaps, confidences
