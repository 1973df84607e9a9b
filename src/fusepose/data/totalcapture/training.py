"""The engine's ``totalcapture`` data source: the paper's train and test splits as samples.

Fusion mode (``fusepose train -p totalcapture --set mode=fusion --set data.root=DIR``): each frame
is a sample with the real IMUs (Eq. 5 on the ``.sensors`` files), the ground truth, the subject's
rest pose (the BVH's bone lengths, else the ground truth's median) and a vision pose made from the
ground truth with the synthetic source's error model (``data.vision_noise_mm``, ``data.occlusion``:
Gaussian noise and occluded limb joints), since the dataset ships no 3D estimate. End-to-end mode
reads the crops of a ``fusepose prepare --crops`` cache (:mod:`fusepose.data.cache`).
"""

from __future__ import annotations

from fusepose.data.benchmark import BenchmarkSequence, fusion_datasets
from fusepose.data.protocols import TOTALCAPTURE, Protocol
from fusepose.data.totalcapture.layout import TotalCaptureTree
from fusepose.data.totalcapture.sequences import load_sequence
from fusepose.skeleton import Skeleton

__all__ = ["eval_sequences", "train_sequences", "training_splits"]


def _subject_number(name: str) -> int:
    return int(name.lstrip("Ss"))


def eval_sequences(
    root, protocol: Protocol = TOTALCAPTURE, skeleton: Skeleton | None = None, rest: str = "bvh"
) -> list[BenchmarkSequence]:
    """Every test sequence of the protocol (every ``protocol.stride``-th frame)."""
    tree = TotalCaptureTree(root) if not isinstance(root, TotalCaptureTree) else root
    return [
        load_sequence(tree, _subject_number(s), q, skeleton, protocol, rest=rest)
        for s in protocol.test_subjects
        for q in protocol.test_sequences
    ]


def train_sequences(
    root, protocol: Protocol = TOTALCAPTURE, skeleton: Skeleton | None = None, rest: str = "auto"
) -> list[BenchmarkSequence]:
    """Every training sequence of the protocol, all frames."""
    tree = TotalCaptureTree(root) if not isinstance(root, TotalCaptureTree) else root
    return [
        load_sequence(tree, _subject_number(s), q, skeleton, protocol, stride=1, rest=rest)
        for s in protocol.train_subjects
        for q in protocol.train_sequences
    ]


def training_splits(cfg, mode: str, skeleton: Skeleton):
    """``(train, test)`` datasets of the paper's Total Capture protocol for the engine."""
    if cfg.skeleton != "totalcapture16":
        raise ValueError(
            "Total Capture is evaluated on totalcapture16; set data.skeleton=totalcapture16"
        )
    tree = TotalCaptureTree(cfg.root)
    train = train_sequences(tree, skeleton=skeleton)
    test = eval_sequences(tree, skeleton=skeleton, rest="auto")
    if mode == "fusion":
        return fusion_datasets(train, test, cfg, skeleton)
    raise ValueError(
        "end-to-end training on Total Capture reads image crops from a cache: run "
        f"'fusepose prepare totalcapture --root {cfg.root} --out CACHE --crops' and set "
        "data.root=CACHE"
    )
