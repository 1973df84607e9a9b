"""End-to-end network on tiny crops: shapes, gradients into the encoder, the loss goes down;
ImageNet weights only from a local file."""

from __future__ import annotations

import pytest
import torch

from fusepose.engine.config import DataConfig
from fusepose.engine.data import build_datasets
from fusepose.models import FusePoseNet, PoseBackbone
from fusepose.models.losses import adadeepfuse_loss


@pytest.fixture(scope="module")
def crops():
    """32 studio frames (capsule-body crops, 2 views, 64 px, their crop cameras)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # module fixtures run before the per-test single-thread fixture
    try:
        cfg = DataConfig(source="studio", num_train=1000, num_views=2, image_size=64, seed=5)
        train, _, skeleton = build_datasets(cfg, "end2end")
        return skeleton, train.__getitems__(list(range(0, 320, 10)))
    finally:
        torch.set_num_threads(before)


def _net(skeleton) -> FusePoseNet:
    torch.manual_seed(0)
    return FusePoseNet(
        skeleton,
        skeleton.rest_pose(),
        depth=18,
        deconv_layers=2,
        deconv_channels=32,
        pretrained=None,
        fuse_hidden=32,
    )


def _loss(net, batch, skeleton):
    out = net(
        batch["images"],
        batch["projections"],
        batch["imu_rotations"],
        batch["imu_valid"],
        batch["rest_pose"],
    )
    return out, adadeepfuse_loss(
        out.pose, out.local_rotations, batch["pose_gt"], batch["rest_pose"], skeleton
    ).total


def test_output_shapes(crops):
    skeleton, batch = crops
    net = _net(skeleton)
    b = {k: v[:2] for k, v in batch.items()}
    out = net(b["images"], b["projections"][0], b["imu_rotations"], b["imu_valid"])
    assert out.pose.shape == (2, 16, 3) and out.pose_vis.shape == (2, 16, 3)
    assert out.joints2d.shape == (2, 2, 16, 2) and out.confidences.shape == (2, 2, 16)
    assert out.local_rotations.shape == (2, 16, 4) and out.heatmaps.shape == (2, 2, 16, 8, 8)
    assert (out.confidences > 0).all() and torch.isfinite(out.pose).all()
    with pytest.raises(ValueError, match="images"):
        net(b["images"][:, 0], b["projections"], b["imu_rotations"])


def test_gradients_reach_the_encoder_through_triangulation_and_ik(crops):
    skeleton, batch = crops
    net = _net(skeleton)
    b = {k: v[:4] for k, v in batch.items()}
    net.fusion.adafuse.head.weight.data.zero_()
    out, _ = _loss(net, b, skeleton)
    # only the vision pose path: the fused pose depends on the encoder only via P^vis -> IK -> FK
    (out.pose - b["pose_gt"]).abs().mean().backward()
    g = net.backbone.encoder[0].weight.grad
    assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0
    assert net.backbone.confidence[2].weight.grad.abs().sum() > 0


def test_a_few_steps_lower_the_loss(crops):
    skeleton, batch = crops
    net = _net(skeleton)
    b = {k: v[:6] for k, v in batch.items()}
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    losses = []
    for _ in range(10):
        _, loss = _loss(net, b, skeleton)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
    assert min(losses[-3:]) < 0.8 * losses[0], losses


def test_imagenet_weights_missing_warns_and_file_loads(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with pytest.warns(UserWarning, match="ImageNet weights are missing"):
        bb = PoseBackbone(16, depth=18, deconv_layers=1, deconv_channels=8, pretrained="imagenet")
    assert not bb.pretrained_loaded
    import torchvision

    ref = torchvision.models.resnet18(weights=None)
    torch.save(ref.state_dict(), tmp_path / "r18.pth")
    bb = PoseBackbone(
        16, depth=18, deconv_layers=1, deconv_channels=8, pretrained=tmp_path / "r18.pth"
    )
    assert bb.pretrained_loaded
    torch.testing.assert_close(bb.encoder[0].weight, ref.conv1.weight)
    with pytest.raises(ValueError, match="depth"):
        PoseBackbone(16, depth=20)
