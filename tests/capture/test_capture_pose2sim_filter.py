"""Filtering, gap filling and the checks on the real Pose2Sim demo (4 cameras, BODY_25B, 60 Hz).

Run with ``-s`` for the figures (docs/capture.md quotes them).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.capture.export import POSE2SIM_MARKERS
from fusepose.capture.filtering import jitter
from fusepose.capture.pipeline import fuse_capture
from fusepose.io.trc import read_trc

FPS = 60.0
#: Our joint -> Pose2Sim marker, less the root's "Hip" (BODY_25B's TRC has no hip midpoint).
PAIRS = {j: n for j, n in POSE2SIM_MARKERS["totalcapture16"].items() if n != "Hip"}


def inputs(demo: Path):
    return demo / "calibration" / "Calib_qualisys.toml", [
        demo / "pose" / f"cam{v}_json" for v in range(1, 5)
    ]


def distance_to_pose2sim(poses: torch.Tensor, skel, demo: Path) -> float:
    """Median distance (mm) of the joints to Pose2Sim's own triangulation of the same frames."""
    trc = read_trc(demo / "pose3d_triangulated" / "Balancing_for_IK.trc")
    ref = trc.positions[..., [2, 0, 1]] * 1000.0  # Pose2Sim's Y-up metres -> z-up mm
    d = torch.stack(
        [
            (poses[:, skel.index(j)] - ref[:, trc.names.index(n)]).norm(dim=-1)
            for j, n in PAIRS.items()
        ]
    )
    return float(d.nanmedian())


def test_filter_halves_the_jitter_and_fills_frame_52(pose2sim_demo: Path) -> None:
    rig, dirs = inputs(pose2sim_demo)
    kw = {"method": "none", "fps": FPS}
    raw = fuse_capture(rig, dirs, **kw)
    filt = fuse_capture(rig, dirs, filter="butterworth", cutoff=6.0, **kw)
    lsq = fuse_capture(rig, dirs, filter="butterworth", cutoff=6.0, fit="lsq", **kw)
    skel = raw.skeleton
    # frame 52 lost the left hip, hence the root: put back from the right hip, then filled
    assert torch.isnan(raw.triangulated[52, skel.root]).all()
    assert filt.diagnostics["root_recovered_frames"] == [52]
    assert bool(torch.isfinite(filt.fused).all()) and bool(filt.filled[52, skel.root])
    lengths = skel.bone_lengths(filt.fused)[:, 1:]
    assert float((lengths - filt.bone_lengths[1:]).abs().max()) < 1e-6
    j_tri, j_filt = jitter(raw.triangulated), jitter(filt.fused)
    d_tri = distance_to_pose2sim(raw.triangulated, skel, pose2sim_demo)
    d_rigid = distance_to_pose2sim(filt.unfiltered, skel, pose2sim_demo)
    d_filt = distance_to_pose2sim(filt.fused, skel, pose2sim_demo)
    d_lsq_rigid = distance_to_pose2sim(lsq.unfiltered, skel, pose2sim_demo)
    d_lsq = distance_to_pose2sim(lsq.fused, skel, pose2sim_demo)
    j_lsq = jitter(lsq.fused)
    print(
        f"\nPose2Sim demo: jitter (mean |acceleration|, mm/frame^2) triangulated {j_tri:.2f}, "
        f"filtered {j_filt:.2f} (x{j_tri / j_filt:.1f} less), with fit=lsq {j_lsq:.2f}; median "
        f"distance to Pose2Sim's TRC: triangulated {d_tri:.1f} mm; rest-length skeleton by "
        f"canonical IK {d_rigid:.1f} mm unfiltered, {d_filt:.1f} mm filtered; by the "
        f"least-squares fit {d_lsq_rigid:.1f} mm unfiltered, {d_lsq:.1f} mm filtered"
    )
    assert j_filt < 0.5 * j_tri and j_lsq < 0.5 * j_tri
    assert d_filt < d_rigid + 2.0 and d_lsq < d_lsq_rigid + 2.0  # the filter moves nothing away
    assert d_lsq < d_filt - 5.0  # measured 13.3 vs 21.7 mm: chain errors no longer add up


def test_demo_checks(pose2sim_demo: Path) -> None:
    rig, dirs = inputs(pose2sim_demo)
    with pytest.raises(ValueError, match="give them as cam1_json cam2_json cam3_json"):
        fuse_capture(rig, [dirs[2], dirs[1], dirs[0], dirs[3]], method="none", fps=FPS)
    with pytest.raises(ValueError, match="look like 'body25b'"):
        fuse_capture(rig, dirs, method="none", fps=FPS, layout="body25")
    with pytest.raises(ValueError, match="fps is required"):
        fuse_capture(rig, dirs, method="none")
