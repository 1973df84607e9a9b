"""The capsule renderer: the body where the joints project, z-order, crop cameras, determinism."""

import pytest
import torch

from fusepose.data.synthetic.body import capsule_body
from fusepose.data.synthetic.render import render_crops
from fusepose.data.synthetic.rig import studio_rig
from fusepose.skeleton import Skeleton
from helpers import studio_camera

SK = Skeleton.preset("totalcapture16")
BODY = capsule_body(SK)


_camera = studio_camera


def _poses() -> torch.Tensor:
    """Two poses facing +y: arms down, and the right hand in front of the belly."""
    x = SK.rest_pose().to(torch.float64) + torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    for side in "lr":
        sho, elb, wri = (SK.index(side + n) for n in ("sho", "elb", "wri"))
        x[elb] = x[sho] - torch.tensor([0.0, 0.0, 290.0], dtype=torch.float64)
        x[wri] = x[elb] - torch.tensor([0.0, 0.0, 250.0], dtype=torch.float64)
    y = x.clone()
    y[SK.index("relb")] = torch.tensor([200.0, 180.0, 1150.0], dtype=torch.float64)
    y[SK.index("rwri")] = torch.tensor([0.0, 260.0, 1150.0], dtype=torch.float64)
    return torch.stack([x, y])


def _part_at(out, n: int, v: int, joint: str) -> str:
    u, w = out.joints2d[n, v, SK.index(joint)].round().long().tolist()
    k = int(out.parts[n, v, w, u])
    return "background" if k < 0 else BODY.parts[k]


def test_shapes_and_the_body_where_the_joints_project():
    cams = studio_rig()
    out = render_crops(_poses(), SK, cams, size=96)
    assert out.images.shape == (2, 4, 3, 96, 96) and out.images.dtype == torch.uint8
    assert out.parts.shape == (2, 4, 96, 96) and out.joints2d.shape == (2, 4, 16, 2)
    uv = out.joints2d.round().long()
    hit = out.parts.gather(-1, uv[..., 0].unsqueeze(-2).expand(-1, -1, 96, -1))  # columns
    hit = hit.gather(-2, uv[..., 1].unsqueeze(-2)).squeeze(-2)  # (N, V, J)
    assert (hit >= 0).all()  # every joint projects onto the drawn body
    fg = (out.parts >= 0).double().mean()
    assert 0.05 < fg < 0.5  # a person in a crop, background around it
    bg_pixels = out.images.permute(0, 1, 3, 4, 2)[out.parts < 0]
    fg_pixels = out.images.permute(0, 1, 3, 4, 2)[out.parts >= 0]
    assert not torch.equal(bg_pixels.float().mean(0), fg_pixels.float().mean(0))


def test_near_capsule_hides_far_one():
    front, back = _camera([0.0, 5000.0, 1500.0]), _camera([0.0, -5000.0, 1500.0])
    out = render_crops(_poses(), SK, [front, back], size=160)
    assert _part_at(out, 1, 0, "rwri") == "right_forearm"  # hand in front of the belly
    assert _part_at(out, 1, 1, "rwri") == "torso"  # seen from behind, the trunk hides it
    assert _part_at(out, 0, 0, "belly") == "torso"  # arms down: the belly shows
    side = render_crops(_poses()[:1], SK, [_camera([5000.0, 0.0, 1500.0])], size=160)
    assert _part_at(side, 0, 0, "rwri") == "right_forearm"
    assert _part_at(side, 0, 0, "lwri") != "left_forearm"  # the far arm is hidden


def test_shading_uses_part_colours():
    out = render_crops(_poses(), SK, studio_rig(), size=64, as_float=True, ambient=0.35)
    img = out.images.permute(0, 1, 3, 4, 2)
    colours = BODY.colours[out.parts.clamp_min(0)]
    fg = out.parts >= 0
    ratio = img[fg] / colours[fg].clamp_min(1e-6)
    assert (ratio >= 0.35 - 1e-5).all() and (ratio <= 1 + 1e-5).all()
    assert torch.allclose(ratio, ratio[:, :1].expand_as(ratio), atol=1e-4)  # grey shading


def test_crop_cameras_match_the_crop_targets():
    x = _poses()
    out = render_crops(x, SK, studio_rig(), size=128)
    for n in range(2):
        for v, cam in enumerate(out.crop_cameras(n)):
            assert cam.image_size == (128, 128)
            assert torch.allclose(cam.K, out.K[n, v], atol=1e-9)
            assert torch.allclose(cam.project(x[n]), out.joints2d[n, v], atol=1e-6)


def test_backgrounds_seeded_and_fixed_colour():
    x, cams = _poses(), studio_rig()
    a, b = render_crops(x, SK, cams, size=48, seed=1), render_crops(x, SK, cams, size=48, seed=1)
    c = render_crops(x, SK, cams, size=48, seed=2)
    assert torch.equal(a.images, b.images) and not torch.equal(a.images, c.images)
    grey = render_crops(x, SK, cams, size=48, background=(0.5, 0.5, 0.5))
    bg = grey.images.permute(0, 1, 3, 4, 2)[grey.parts < 0]
    assert (bg == 128).all()


def test_bad_input():
    cams = studio_rig()
    with pytest.raises(ValueError, match="positions"):
        render_crops(_poses()[:, :4], SK, cams)
    with pytest.raises(ValueError, match="cameras"):
        render_crops(_poses(), SK, [])
    with pytest.raises(ValueError, match="size"):
        render_crops(_poses(), SK, cams, size=4)


def test_tiled_renderer_equals_dense_reference():
    from fusepose.data.synthetic.procedural import generate_sequence

    x = generate_sequence("freestyle", n_frames=6, seed=3, dtype=torch.float64).positions
    cams = studio_rig(views=None)
    for size in (40, 100):  # 100 is not a multiple of the tile size
        tiled = render_crops(x, SK, cams, size=size, chunk=2)
        dense = render_crops(x, SK, cams, size=size, method="dense")
        assert (tiled.parts == dense.parts).double().mean() > 0.9999
        assert (tiled.images.int() - dense.images.int()).abs().max() <= 1
