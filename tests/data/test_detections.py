"""Simulated detections: occlusion geometry, quantisation bound, L/R confusions, confidences."""

import dataclasses

import pytest
import torch

from fusepose.data.synthetic.body import capsule_body, segment_segment_distance, self_occlusion
from fusepose.data.synthetic.detections import (
    DetectionConfig,
    box_scale,
    person_boxes,
    pose_novelty,
    quantize_to_heatmap,
    simulate_detections,
)
from fusepose.data.synthetic.procedural import generate_sequence
from fusepose.data.synthetic.rig import studio_rig
from fusepose.geometry.cameras import stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.skeleton import Skeleton
from helpers import studio_camera

SK = Skeleton.preset("totalcapture16")
NOISELESS = DetectionConfig(
    subcell_jitter=0.0,
    pixel_sigma=0.0,
    joint_sigma={},
    default_joint_sigma=0.0,
    exposure_s=0.0,
    visible_outlier_prob=0.0,
    occluded_scale=0.0,
    lr_swap_prob=0.0,
)


_camera = studio_camera


def _pose_hands_front_and_back() -> torch.Tensor:
    """Rest pose facing +y, left hand behind the back, right hand in front of the belly."""
    x = SK.rest_pose().to(torch.float64) + torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    i = SK.index
    x[i("lelb")] = torch.tensor([-200.0, -180.0, 1150.0], dtype=torch.float64)
    x[i("lwri")] = torch.tensor([0.0, -260.0, 1120.0], dtype=torch.float64)
    x[i("relb")] = torch.tensor([200.0, 180.0, 1150.0], dtype=torch.float64)
    x[i("rwri")] = torch.tensor([0.0, 260.0, 1120.0], dtype=torch.float64)
    return x[None]


def _motion(frames: int = 240, kind: str = "acting", seed: int = 0) -> torch.Tensor:
    return generate_sequence(kind, n_frames=frames, seed=seed, dtype=torch.float64).positions


def test_segment_distance_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    p1, q1, p2, q2 = (torch.randn(200, 3, generator=g, dtype=torch.float64) for _ in range(4))
    q2[:30] = p2[:30]  # point vs segment
    q1[30:60] = p1[30:60]
    q1[60:90] = p1[60:90] + 2 * (q2 - p2)[60:90]  # parallel
    s = torch.linspace(0, 1, 301, dtype=torch.float64)[:, None]
    a, b = p1[:, None] + s * (q1 - p1)[:, None], p2[:, None] + s * (q2 - p2)[:, None]
    brute = torch.cdist(a, b).amin((1, 2))
    d = segment_segment_distance(p1, q1, p2, q2)
    assert (d <= brute + 1e-9).all() and (brute - d).max() < 2e-2


def test_torso_hides_the_hand_behind_it_from_the_far_camera_only():
    front, back = _camera([0.0, 5000.0, 1500.0]), _camera([0.0, -5000.0, 1500.0])
    centres = torch.stack([front.center, back.center])
    occ = self_occlusion(_pose_hands_front_and_back(), centres, capsule_body(SK))[0]  # (V, J)
    lwri, rwri = SK.index("lwri"), SK.index("rwri")
    assert occ[0, lwri] and not occ[1, lwri]  # behind the back: hidden from the front camera
    assert occ[1, rwri] and not occ[0, rwri]  # in front of the belly: hidden from behind
    for name in ("root", "belly", "neck", "nose", "lhip", "rhip"):
        assert not occ[0, SK.index(name)], name  # the body's own front is visible


def test_side_camera_loses_the_far_shoulder():
    x = SK.rest_pose().to(torch.float64) + torch.tensor([0.0, 0.0, 1000.0], dtype=torch.float64)
    for side in "lr":  # arms hanging down
        sho, elb, wri = (SK.index(side + n) for n in ("sho", "elb", "wri"))
        x[elb] = x[sho] - torch.tensor([0.0, 0.0, 290.0], dtype=torch.float64)
        x[wri] = x[elb] - torch.tensor([0.0, 0.0, 250.0], dtype=torch.float64)
    right_side = _camera([5000.0, 0.0, 1500.0])  # on the subject's right (+x)
    occ = self_occlusion(x[None], right_side.center[None], capsule_body(SK))[0, 0]
    for name in ("sho", "elb", "wri"):
        assert occ[SK.index("l" + name)] and not occ[SK.index("r" + name)], name


def test_quantisation_error_bounded_by_the_grid():
    g = torch.Generator().manual_seed(1)
    uv = 300 + 600 * torch.rand(50, 16, 2, generator=g, dtype=torch.float64)
    boxes = person_boxes(uv, 0.25)
    s = box_scale(boxes, 320)[:, None, None]
    for recovery in (0.0, 0.5):
        q = quantize_to_heatmap(uv, boxes, 320, 4, recovery)
        bound = (1 - recovery) * 4 / 2 / s
        assert ((q - uv).abs() <= bound + 1e-9).all()
        assert ((q - uv).abs() > 0.8 * bound).any()  # the bound is reached, not loose
    cells = (quantize_to_heatmap(uv, boxes, 320, 4, 0.0) - boxes[:, None, :2]) * s / 4 - 0.5
    assert torch.allclose(cells, cells.round(), atol=1e-9)  # on the heatmap cell centres
    # the whole simulator without its noise terms: every joint within the grid bound
    x = _motion(60)
    cams = studio_rig()
    det = simulate_detections(x, SK, cams, NOISELESS)
    bound = 0.5 * 4 / 2 / box_scale(det.boxes, 320)[..., None, None]
    assert ((det.points - det.projections).abs() <= bound + 1e-9).all()


def test_motion_blur_is_the_shutters_whatever_frames_are_filmed():
    # A subject gliding at 1.5 m/s, filmed at 60 fps and every 8th frame (the studio's test
    # split): the blur is the 1/120 s shutter's smear in both, not a fraction of the frame gap.
    cfg = dataclasses.replace(NOISELESS, subcell_recovery=1.0, exposure_s=1 / 120)
    rest = SK.rest_pose().to(torch.float64) + torch.tensor(
        [-1500.0, 0.0, 1000.0], dtype=torch.float64
    )
    t = torch.arange(121, dtype=torch.float64) / 60  # x from -1.5 to 1.5 m
    x = rest + 1500.0 * t[:, None, None] * torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    cams = studio_rig()
    blur = {}
    for step in (1, 8):
        det = simulate_detections(x[::step], SK, cams, cfg, seed=3, fps=60.0 / step)
        off = (det.points - det.projections).norm(dim=-1)[1:]  # (T-1, V, J)
        speed = (det.projections[1:] - det.projections[:-1]).norm(dim=-1) * 60.0 / step  # px/s
        assert (off <= 0.5 / 120 * speed + 1e-9).all()  # within half the shutter's smear
        blur[step] = off.pow(2).mean().sqrt()
    assert 0.8 < float(blur[8] / blur[1]) < 1.25, blur
    with pytest.raises(ValueError, match="exposure_s"):
        DetectionConfig(exposure_s=-1.0)
    with pytest.raises(ValueError, match="fps"):
        simulate_detections(x[:2], SK, cams, cfg, fps=0.0)


def test_left_right_confusion_rate_as_configured():
    x = _motion(300, "freestyle")
    cams = studio_rig(views=None)
    cfg = dataclasses.replace(NOISELESS, lr_swap_prob=0.3)
    det = simulate_detections(x, SK, cams, cfg, seed=4)
    mirror = torch.arange(SK.num_joints)
    for a, b in SK.left_right:
        mirror[a], mirror[b] = b, a
    eligible = det.occluded & (mirror != torch.arange(SK.num_joints))
    assert eligible.sum() > 1000
    rate = det.swapped.sum() / eligible.sum()
    assert abs(float(rate) - 0.3) < 0.03
    assert not (det.swapped & ~eligible).any()
    # a swapped estimate lands on the mirror joint's projection (within the grid bound)
    bound = 1.0 / box_scale(det.boxes, 320)[..., None]
    off = (det.points - det.projections[:, :, mirror]).abs().amax(-1)
    assert (off[det.swapped] <= bound.expand_as(off)[det.swapped] + 1e-9).all()
    none = simulate_detections(x, SK, cams, NOISELESS, seed=4)
    assert not none.swapped.any()


def test_confidences_lower_on_occluded_joints_but_imperfect():
    det = simulate_detections(_motion(200, "acting"), SK, studio_rig(views=None), seed=2)
    assert det.occluded.any() and (~det.occluded).any()
    c_occ, c_vis = det.confidences[det.occluded], det.confidences[~det.occluded]
    assert c_occ.mean() < c_vis.mean() - 0.2
    assert c_occ.max() > c_vis.median()  # informative, not an oracle
    err = (det.points - det.projections).norm(dim=-1)[~det.occluded]
    corr = torch.corrcoef(torch.stack([err, c_vis]))[0, 1]
    assert corr < -0.2  # larger errors, lower confidence
    assert ((det.confidences > 0) & (det.confidences < 1)).all()


def test_shapes_dtype_seed_and_errors():
    x = _motion(30).to(torch.float32)
    cams = studio_rig()
    det = simulate_detections(x, SK, cams, seed=7)
    assert det.points.shape == (30, 4, 16, 2) and det.points.dtype == torch.float32
    assert det.confidences.shape == det.occluded.shape == det.swapped.shape == (30, 4, 16)
    assert det.boxes.shape == (30, 4, 4) and det.occluded.dtype == torch.bool
    again = simulate_detections(x, SK, cams, seed=7)
    other = simulate_detections(x, SK, cams, seed=8)
    assert torch.equal(det.points, again.points) and not torch.equal(det.points, other.points)
    with pytest.raises(ValueError, match="positions"):
        simulate_detections(x[:, :5], SK, cams)
    with pytest.raises(ValueError, match="cameras"):
        simulate_detections(x, SK, [])
    with pytest.raises(ValueError, match="lr_swap_prob"):
        DetectionConfig(lr_swap_prob=1.5)
    with pytest.raises(ValueError, match="occluded_dof"):
        DetectionConfig(occluded_dof=0)


def test_baseline_lands_near_the_paper():
    x = _motion(600, "walking", seed=1)
    cams = studio_rig()
    det = simulate_detections(x, SK, cams, seed=1)
    err = (triangulate(det.points, stack_projections(cams), det.confidences) - x).norm(dim=-1)
    per_joint = err.nanmean(0)
    assert 15 < float(err.nanmean()) < 40
    trunk = per_joint[list(SK.indices(["lhip", "rhip", "belly"]))].mean()
    wrists = per_joint[list(SK.indices(["lwri", "rwri"]))].mean()
    knees = per_joint[list(SK.indices(["lkne", "rkne"]))].mean()
    assert trunk < 16 and knees > trunk and wrists > knees


def test_pose_novelty_upright_zero_and_raised_arms_higher():
    x = SK.rest_pose().to(torch.float64)
    upright = x.clone()
    for side in "lr":
        sho, elb, wri = (SK.index(side + n) for n in ("sho", "elb", "wri"))
        upright[elb] = upright[sho] - torch.tensor([0.0, 0.0, 290.0], dtype=torch.float64)
        upright[wri] = upright[elb] - torch.tensor([0.0, 0.0, 250.0], dtype=torch.float64)
    nov = pose_novelty(torch.stack([upright, x]), SK)
    assert float(nov[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(nov[1]) == pytest.approx(4 / 11)  # T-pose: 4 of 11 bones at 90 degrees
    walking, freestyle = (
        pose_novelty(_motion(300, k), SK).mean() for k in ("walking", "freestyle")
    )
    assert walking < freestyle
