"""Real data: Pose2Sim's demo (4 calibrated portrait cameras, 100 frames of OpenPose BODY_25B).

Run with ``-s`` to see the measured figures. The bounds sit a little above what was measured here,
so that a regression (units, Rodrigues, joint order, person choice, weights) fails loudly.
"""

from __future__ import annotations

import functools
import itertools
import re
from pathlib import Path

import pytest
import torch

from fusepose import triangulate
from fusepose.geometry.cameras import stack_projections
from fusepose.io.openpose import BODY_25B, read_openpose_json
from fusepose.io.rigs import read_toml_rig
from fusepose.io.trc import read_trc

FRAMES = 100


@pytest.fixture
def demo(pose2sim_demo: Path) -> Path:
    return pose2sim_demo


def load_detections(root: Path, names: list[str]) -> torch.Tensor:
    """``(F, V, P, J, 3)`` keypoints of up to ``P`` people per view (missing people: zeros)."""
    idx = [BODY_25B.index(n) for n in names]
    views = []
    for v in range(4):
        files = [
            root / "pose" / f"cam{v + 1}_json" / f"cam{v + 1:02d}.{f:04d}.json"
            for f in range(FRAMES)
        ]
        views.append([read_openpose_json(p)[:, idx] for p in files])
    most = max(k.shape[0] for frames in views for k in frames)
    out = torch.zeros(FRAMES, 4, most, len(idx), 3, dtype=torch.float64)
    for v, frames in enumerate(views):
        for f, k in enumerate(frames):
            out[f, v, : k.shape[0]] = k
    return out


def associate(kp: torch.Tensor, cams, P: torch.Tensor):
    """Pick, per frame, the person per view whose triangulation reprojects best (as Pose2Sim does).

    ``kp (F, V, Pmax, J, 3)`` -> undistorted points ``(F, V, J, 2)`` and confidences ``(F, V, J)``.
    """
    F, V, Pm, J, _ = kp.shape
    exists = (kp[..., 2] > 0).any(dim=-1)  # (F, V, Pm)
    counts = [int(exists[:, v].sum(-1).max()) for v in range(V)]
    combos = torch.tensor(list(itertools.product(*(range(n) for n in counts))))  # (C, V)
    sel = kp[:, torch.arange(V), combos]  # (F, C, V, J, 3)
    uv = torch.stack([c.undistort_points(sel[..., v, :, :2]) for v, c in enumerate(cams)], dim=-3)
    conf = torch.where(sel[..., 2] > 0.5, sel[..., 2], 0.0)  # the views with confidence > 0.5
    r = triangulate(uv, P, conf, return_details=True)
    e = torch.where(r.views_used & r.valid.unsqueeze(-2), r.reprojection_error, float("nan"))
    score = e.flatten(-2).nanmedian(dim=-1).values.nan_to_num(float("inf"))  # (F, C)
    real = exists[:, torch.arange(V), combos].all(dim=-1)  # every chosen person is detected
    score = torch.where(real, score, float("inf"))
    best = score.argmin(dim=1)
    f = torch.arange(F)
    return uv[f, best], conf[f, best]


@pytest.fixture
def triangulated(demo: Path):
    return _triangulated(demo)


@functools.cache
def _triangulated(demo: Path):
    """Rig, associated detections and Pose2Sim's result (read once per session)."""
    cams = read_toml_rig(demo / "calibration" / "Calib_qualisys.toml")
    P = stack_projections(cams)
    trc = read_trc(demo / "pose3d_triangulated" / "Balancing_for_IK.trc")
    uv, conf = associate(load_detections(demo, trc.names), cams, P)
    # Pose2Sim writes metres in a Y-up frame: calibration-world (x, y, z) = trc (z, x, y)
    reference = trc.positions[..., [2, 0, 1]] * 1000.0
    return cams, P, uv, conf, trc, reference


def test_calibration_agrees_with_the_qualisys_export(demo: Path) -> None:
    cams = read_toml_rig(demo / "calibration" / "Calib_qualisys.toml")
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"]
    assert all(c.image_size == (1088, 1920) for c in cams)
    text = (demo / "calibration" / "Calib.qca.txt").read_text()
    pattern = r'x="([-\d.e]+)" y="([-\d.e]+)" z="([-\d.e]+)"'
    qca = [[float(v) for v in m] for m in re.findall(pattern, text)]
    # the .qca file holds each camera's position in mm: same as -R^T t from Rodrigues + metres
    centres = torch.stack([c.center for c in cams])
    assert (centres - torch.tensor(qca, dtype=torch.float64)).norm(dim=-1).max() < 1.0


def test_real_detections_triangulate_close_to_pose2sim(triangulated) -> None:
    cams, P, uv, conf, trc, reference = triangulated
    r = triangulate(uv, P, conf, return_details=True)
    kept = r.views_used & r.valid.unsqueeze(-2)
    err = r.reprojection_error[kept]
    dist = (r.points - reference).norm(dim=-1)
    per_joint = {n: dist[:, j].nanmedian().item() for j, n in enumerate(trc.names)}
    per_view = [r.reprojection_error[:, v][kept[:, v]].median().item() for v in range(4)]
    print(
        f"\nvalid {r.valid.float().mean():.3f}; reprojection median {err.median():.2f} px, "
        f"p95 {err.quantile(0.95):.2f} px; per view {[round(e, 1) for e in per_view]}; "
        f"distance to Pose2Sim median {dist.nanmedian():.2f} mm"
    )
    print({n: round(v, 1) for n, v in per_joint.items()})
    # measured: 94 % valid (the rest: joints seen with confidence > 0.5 by fewer than two views)
    assert r.valid.float().mean() > 0.9
    # measured 12.2 px median, 31 px p95: the calibration and OpenPose on 1920 px portrait frames
    # are not more consistent than that (about 12 px for this plain DLT)
    assert err.median() < 14.0 and err.quantile(0.95) < 40.0
    # measured 18.8 mm: Pose2Sim's output is its own robust triangulation, post-processed
    assert dist.nanmedian() < 25.0
    # ankles and neck agree best (measured 6-10 mm); hips worst (measured 45-60 mm)
    assert max(per_joint[n] for n in ("RAnkle", "LAnkle", "Neck")) < 12.0
    assert max(per_joint[n] for n in ("RHip", "LHip")) < 80.0


def test_robust_option_lowers_the_error_of_the_views_it_keeps(triangulated) -> None:
    _, P, uv, conf, _, reference = triangulated
    plain = triangulate(uv, P, conf, return_details=True)
    robust = triangulate(uv, P, conf, return_details=True, robust=True)
    kept = robust.views_used & robust.valid.unsqueeze(-2)
    before, after = plain.reprojection_error[kept], robust.reprojection_error[kept]
    dropped = (plain.views_used & ~robust.views_used).sum().item()
    dist = (robust.points - reference).norm(dim=-1)
    print(
        f"\nrobust: dropped {dropped} of {plain.views_used.sum().item()} views; kept views "
        f"median {before.median():.2f} -> {after.median():.2f} px, mean {before.mean():.2f} -> "
        f"{after.mean():.2f} px; distance to Pose2Sim median {dist.nanmedian():.2f} mm"
    )
    assert torch.equal(robust.valid, plain.valid)  # never fewer than two views
    assert not (robust.views_used & ~plain.views_used).any()
    # measured: 9 % of the views dropped (591 of 6563), kept-view median 11.3 -> 8.9 px and
    # mean 13.8 -> 9.7 px: the gross outliers (> 40 px) go
    assert 0.03 * plain.views_used.sum() < dropped < 0.2 * plain.views_used.sum()
    assert after.median() < 0.9 * before.median() and after.mean() < 0.85 * before.mean()
    # measured 13.9 mm (18.8 mm without): closer to Pose2Sim's result, itself a robust one
    assert dist.nanmedian() < 16.0
