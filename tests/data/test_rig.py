"""The studio rig: a Total-Capture-like ring, default views, seeded jitter, look-at geometry."""

import math

import pytest
import torch

from fusepose.data.synthetic.rig import (
    DEFAULT_VIEWS,
    RingRigConfig,
    look_at,
    ring_rig,
    select_views,
    studio_rig,
)
from fusepose.geometry.cameras import stack_projections
from fusepose.geometry.triangulation import triangulate


def test_ring_matches_total_capture_layout():
    cams = ring_rig(seed=3)
    assert len(cams) == 8
    assert [c.name for c in cams] == [f"cam{i}" for i in range(1, 9)]
    target = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    for c in cams:
        assert c.image_size == (1920, 1080)
        assert 1200 < float(c.K[0, 0]) < 1400 and c.K[0, 0] == c.K[1, 1]
        centre = c.center
        assert 3900 < float(centre[:2].norm()) < 6100
        assert 1500 <= float(centre[2]) <= 2500
        depth = c.world_to_camera(target)[2]
        assert depth > 3500  # the volume centre is in front, 4-6 m away
        uv = c.project(target)
        assert (uv - torch.tensor([959.5, 539.5], dtype=uv.dtype)).abs().max() < 80
        # a standing person at the centre is inside the image
        for z in (0.0, 1800.0):
            u = c.project(torch.tensor([0.0, 0.0, z], dtype=torch.float64))
            assert 0 < float(u[0]) < 1920 and 0 < float(u[1]) < 1080
    azimuths = [
        math.degrees(math.atan2(float(c.center[1]), float(c.center[0]))) % 360 for c in cams
    ]
    steps = [(b - a) % 360 for a, b in zip(azimuths, azimuths[1:] + azimuths[:1], strict=True)]
    assert all(30 < s < 60 for s in steps)  # evenly spaced ring, with jitter


def test_default_views_are_total_capture_cameras_1_3_5_7():
    assert DEFAULT_VIEWS == (0, 2, 4, 6)
    cams = studio_rig(seed=0)
    assert [c.name for c in cams] == ["cam1", "cam3", "cam5", "cam7"]
    assert len(studio_rig(views=None)) == 8


def test_seeded_jitter():
    a, b, c = ring_rig(seed=1), ring_rig(seed=1), ring_rig(seed=2)
    assert all(torch.equal(x.R, y.R) and torch.equal(x.K, y.K) for x, y in zip(a, b, strict=True))
    assert not torch.allclose(a[0].t, c[0].t)
    exact = ring_rig(jitter=False)
    for k, cam in enumerate(exact):
        centre = cam.center
        assert float(centre[:2].norm()) == pytest.approx(5000.0)
        assert float(centre[2]) == pytest.approx(2000.0)
        assert math.atan2(float(centre[1]), float(centre[0])) % (2 * math.pi) == pytest.approx(
            2 * math.pi * k / 8, abs=1e-9
        )


def test_config_changes_ring():
    cams = ring_rig(RingRigConfig(num_cameras=4, focal_px=1000.0), jitter=False)
    assert len(cams) == 4 and float(cams[0].K[0, 0]) == 1000.0
    with pytest.raises(ValueError, match="num_cameras"):
        ring_rig(RingRigConfig(num_cameras=1))


def test_look_at_geometry():
    eye = torch.tensor([5000.0, 1000.0, 2000.0], dtype=torch.float64)
    target = torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    R, t = look_at(eye, target)
    assert torch.allclose(R @ R.T, torch.eye(3, dtype=R.dtype), atol=1e-12)
    assert float(torch.linalg.det(R)) == pytest.approx(1.0)
    on_axis = R @ target + t
    assert on_axis[:2].abs().max() < 1e-9 and on_axis[2] > 0
    above = R @ (target + torch.tensor([0.0, 0.0, 100.0], dtype=R.dtype)) + t
    assert above[1] < 0  # world up is image up (OpenCV y points down)
    with pytest.raises(ValueError, match="parallel"):
        look_at(torch.tensor([0.0, 0.0, 5000.0]), torch.tensor([0.0, 0.0, 0.0]))


def test_select_views_and_triangulation_round_trip():
    cams = ring_rig(seed=5)
    with pytest.raises(ValueError, match="views"):
        select_views(cams, [0, 8])
    used = select_views(cams, DEFAULT_VIEWS)
    X = torch.tensor([[100.0, -200.0, 900.0], [0.0, 300.0, 1500.0]], dtype=torch.float64)
    uv = torch.stack([c.project(X) for c in used])  # (V, J, 2)
    assert torch.allclose(triangulate(uv, stack_projections(used)), X, atol=1e-6)
