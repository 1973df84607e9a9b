"""Trainable models: the 2D encoder, the AdaFuse module, AdaDeepFuse and the end-to-end network."""

from fusepose.models.adafuse import AdaDeepFuse, AdaFuse, global_to_local
from fusepose.models.backbone import PoseBackbone, load_imagenet_weights
from fusepose.models.network import FusePoseNet, NetworkOutput

__all__ = [
    "AdaDeepFuse",
    "AdaFuse",
    "FusePoseNet",
    "NetworkOutput",
    "PoseBackbone",
    "global_to_local",
    "load_imagenet_weights",
]
