"""The synthetic studio as training data, and fusion-only AdaDeepFuse trained for the demo.

- :func:`studio_samples`: the frames of a studio split as the engine's sample tensors
  (AlgTri vision pose, calibrated IMU rotations, ground truth, the subject's rest pose).
- :func:`training_splits`: the ``studio`` data source of the engine (``data.source=studio``):
  fusion mode on those tensors; end-to-end mode on capsule-body crops rendered on the fly by
  :func:`fusepose.data.synthetic.render.render_crops` with their crop cameras.
- :func:`train_on_studio`: what ``fusepose demo`` calls: train on the training split and return
  ``fn(pose_vis (T, J, 3), imu_rotations (T, K, 4), rest_pose (J, 3)) -> (T, J, 3)``.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import replace

import torch

from fusepose.engine.config import DataConfig, TrainConfig, override, preset
from fusepose.engine.data import TensorSamples
from fusepose.engine.synthetic import IMAGENET_MEAN, IMAGENET_STD
from fusepose.skeleton import Skeleton


def studio_samples(studio, split: str, lengths: str = "estimated", finite_only: bool = False) -> dict[str, torch.Tensor]:
    """Stack the frames of ``split`` (float32): ``pose_vis``, ``imu_rotations``, ``imu_valid``,
    ``pose_gt``, ``rest_pose`` (each ``(N, ...)``). ``finite_only`` drops frames whose vision
    pose or ground truth has a NaN (training)."""
    from fusepose.experiment import subject_rest_poses

    parts: dict[str, list[torch.Tensor]] = {k: [] for k in
                                            ("pose_vis", "imu_rotations", "imu_valid", "pose_gt", "rest_pose")}
    rests = subject_rest_poses(studio, lengths)
    for seq in studio.split(split):
        T = seq.vision.shape[0]
        parts["pose_vis"].append(seq.vision)
        parts["imu_rotations"].append(seq.imu_rotations)
        parts["imu_valid"].append(torch.isfinite(seq.imu_rotations).all(-1))
        parts["pose_gt"].append(seq.motion.positions)
        parts["rest_pose"].append(rests[seq.subject].expand(T, -1, -1))
    if not parts["pose_vis"]:
        raise ValueError(f"the studio has no {split!r} performances")
    out = {k: torch.cat(v).float() if k != "imu_valid" else torch.cat(v) for k, v in parts.items()}
    if finite_only:
        keep = torch.isfinite(out["pose_vis"]).all((-1, -2)) & torch.isfinite(out["pose_gt"]).all((-1, -2))
        out = {k: v[keep] for k, v in out.items()}
    return out


class StudioCrops(TensorSamples):
    """End-to-end samples: each batch's crops rendered from the ground truth by the studio
    renderer; ``projections`` are the crop cameras ``(B, V, 3, 4)`` (crop pixels, mm)."""

    def __init__(
        self, tensors: dict[str, torch.Tensor], cameras, image_size: int, skeleton: Skeleton
    ) -> None:
        super().__init__(tensors)
        self.cameras, self.size, self.skeleton = list(cameras), image_size, skeleton

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        from fusepose.cameras import stack_projections
        from fusepose.data.synthetic.render import render_crops

        batch = super().__getitems__(indices)
        crops = render_crops(batch["pose_gt"].double(), self.skeleton, self.cameras, self.size,
                             as_float=True, seed=int(indices[0]))
        src = stack_projections(self.cameras).to(torch.float64)  # (V, 3, 4) = K [R | t]
        K_src = torch.stack([c.K.to(torch.float64) for c in self.cameras])
        P = crops.K @ torch.linalg.inv(K_src) @ src  # crop K [R | t]
        mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
        std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
        batch["images"] = (crops.images.float() - mean) / std
        batch["projections"] = P.float()
        return batch


def _build(cfg: DataConfig):
    from fusepose.data.synthetic.studio import StudioConfig, build_studio

    quick = cfg.num_train <= 4000
    config = (StudioConfig.quick if quick else StudioConfig)(seed=cfg.seed, imus=cfg.imu_set)
    return build_studio(config)


def training_splits(cfg: DataConfig, mode: str, skeleton: Skeleton):
    """The engine's ``studio`` source: ``(train, test)`` datasets of the studio (quick size
    when ``data.num_train <= 4000``)."""
    if cfg.skeleton != "totalcapture16":
        raise ValueError("the studio films the totalcapture16 skeleton; set data.skeleton=totalcapture16")
    studio = _build(cfg)
    train = studio_samples(studio, "train", finite_only=True)
    test = studio_samples(studio, "test", finite_only=True)
    if mode == "fusion":
        return TensorSamples(train), TensorSamples(test)
    cams = studio.cameras[: cfg.num_views]
    for d in (train, test):
        d.pop("pose_vis")
    return (StudioCrops(train, cams, cfg.image_size, skeleton),
            StudioCrops(test, cams, cfg.image_size, skeleton))


PAPER_EPOCHS = 15  # "we train ... for 15 epochs using Adam" (paper, Sec. IV, Total Capture)


def train_on_studio(
    studio, seed: int = 0, lengths: str = "estimated", progress=None,
    config: TrainConfig | None = None, epochs: float = PAPER_EPOCHS,
) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
    """Train fusion-only AdaDeepFuse on ``studio``'s training split (for ``fusepose demo``).

    The training length is the paper's protocol, ``epochs`` passes over the training split
    (default 15): about 1100 steps of 128 on the default studio, 185 on the quick one, 170 on the
    first halves of the five real clips, whose 24 s a fixed step budget would show ~90 times.

    Args:
        studio: a built :class:`~fusepose.data.synthetic.studio.Studio`.
        seed: training seed.
        lengths: rest-pose bone lengths, ``"estimated"`` or ``"known"`` (as the evaluation).
        progress: optional rich ``Progress`` to show a "Training AdaDeepFuse" task on.
        config: the training config (default: the ``studio-quick`` preset, outputs in a temp dir,
            ``epochs`` over the training split); its own ``optim.steps`` when given.
        epochs: passes over the training split when ``config`` is None.

    Returns:
        ``fn(pose_vis (T, J, 3), imu_rotations (T, K, 4), rest_pose (J, 3)) -> (T, J, 3)``.
    """
    from fusepose.engine.trainer import run_training

    train = TensorSamples(studio_samples(studio, "train", lengths, finite_only=True))
    if config is None:
        base = preset("studio-quick")
        steps = max(1, round(epochs * len(train) / base.optim.batch_size))
        config = override(base, [
            f"seed={seed}", "progress=false", "checkpoint_every=0", "device=cpu",
            f"optim.steps={steps}", "optim.lr=2e-3",
            f"output_dir={tempfile.mkdtemp(prefix='fusepose-adf-')}",
        ])
    cfg = replace(config, data=replace(config.data, source="studio"))
    skeleton = studio.sequences[0].motion.skeleton
    task = progress.add_task("Training AdaDeepFuse", total=cfg.optim.steps, item="") if progress else None

    def on_step(step: int) -> None:
        if progress is not None:
            progress.update(task, completed=step)

    result = run_training(cfg, datasets=(train, None, skeleton), on_step=on_step)
    model = result.model.eval()

    def fuse(pose_vis: torch.Tensor, imu_rotations: torch.Tensor, rest_pose: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            out = model(pose_vis.float(), imu_rotations.float(), None, rest_pose.float())
        return out.pose.to(pose_vis.dtype)

    return fuse
