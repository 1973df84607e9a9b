"""Human3.6M: the learnable-triangulation labels and VideoPose3D's ground truth (read through a
restricted unpickler), the paper's protocol with virtual IMUs, datasets for the engine.

- :mod:`~fusepose.data.human36m.files`: the two readers, joints mapped onto ``human36m17``.
- :mod:`~fusepose.data.human36m.sequences`: test/train sequences with virtual IMUs.
"""

from __future__ import annotations

from fusepose.data.human36m.files import (
    MPII_ORDER,
    MPII_TO_PRESET,
    VP3D_SUBSET,
    VP3D_TO_PRESET,
    H36mLabels,
    read_labels,
    read_videopose3d,
)
from fusepose.data.human36m.sequences import eval_sequences, image_path, load_split, virtual_imus

__all__ = [
    "MPII_ORDER",
    "MPII_TO_PRESET",
    "VP3D_SUBSET",
    "VP3D_TO_PRESET",
    "H36mLabels",
    "image_path",
    "load_split",
    "read_labels",
    "read_videopose3d",
    "eval_sequences",
    "training_splits",
    "virtual_imus",
]


def training_splits(cfg, mode: str, skeleton):
    """``(train, test)`` datasets of the Human3.6M protocol (S1, 5, 6, 7, 8 / S9, 11) for the
    engine; fusion mode: virtual IMUs (noisy when ``data.imu_noise_deg > 0``) and a vision pose
    with the synthetic source's errors; end-to-end: crops cut on the fly from the
    labels' images (or a ``fusepose prepare --crops`` cache, faster)."""
    from fusepose.data.benchmark import fusion_datasets, samples_of
    from fusepose.data.protocols import HUMAN36M

    if cfg.skeleton != "human36m17":
        raise ValueError("Human3.6M is evaluated on human36m17; set data.skeleton=human36m17")
    noise = cfg.imu_noise_deg > 0
    train, _ = load_split(
        cfg.root,
        HUMAN36M.train_subjects,
        HUMAN36M,
        skeleton,
        stride=1,
        imu_noise=noise,
        seed=cfg.seed,
    )
    test, _ = load_split(
        cfg.root, HUMAN36M.test_subjects, HUMAN36M, skeleton, imu_noise=noise, seed=cfg.seed + 1
    )
    if mode == "fusion":
        return fusion_datasets(train, test, cfg, skeleton)
    from fusepose.data.crops import LiveCrops

    if train[0].cameras is None:
        raise ValueError(
            f"{cfg.root}: end-to-end training needs the cameras and images of the "
            "learnable-triangulation preprocessing (its labels .npy and processed/ images)"
        )
    return tuple(
        LiveCrops(
            samples_of(seqs, skeleton, cfg.imu_set, cfg.vision_noise_mm, cfg.occlusion, cfg.seed),
            seqs,
            lambda seq, cam, frame: image_path(
                cfg.root, seq.subject, seq.sequence, cam.name, frame
            ),
            cfg.image_size,
        )
        for seqs in (train, test)
    )
