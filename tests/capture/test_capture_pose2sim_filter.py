"""Filtering, gap filling and the checks on the real Pose2Sim demo (4 cameras, BODY_25B, 60 Hz).

Run with ``-s`` for the figures (docs/capture.md quotes them).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.capture.export import POSE2SIM_MARKERS
from fusepose.capture.filtering import jitter, smooth_poses, smooth_positions
from fusepose.capture.fitting import fit_skeleton_lengths
from fusepose.capture.keypoints import read_openpose_folders
from fusepose.capture.pipeline import fuse_capture
from fusepose.capture.vision_inputs import layout_fit, read_rig, triangulate_detections
from fusepose.io.trc import read_trc

FPS = 60.0
#: Our joint -> Pose2Sim marker, less the root's "Hip" (BODY_25B's TRC has no hip midpoint).
PAIRS = {j: n for j, n in POSE2SIM_MARKERS["totalcapture16"].items() if n != "Hip"}


def inputs(demo: Path):
    return demo / "calibration" / "Calib_qualisys.toml", [
        demo / "pose" / f"cam{v}_json" for v in range(1, 5)
    ]


def pose2sim_markers(demo: Path):
    """Pose2Sim's TRC: ``(T, M, 3)`` z-up mm (from its Y-up metres) and the marker names."""
    trc = read_trc(demo / "pose3d_triangulated" / "Balancing_for_IK.trc")
    return trc.positions[..., [2, 0, 1]].double() * 1000.0, trc.names


def distance_to_pose2sim(poses: torch.Tensor, skel, demo: Path) -> float:
    """Median distance (mm) of the joints to Pose2Sim's own triangulation of the same frames."""
    ref, names = pose2sim_markers(demo)
    d = torch.stack(
        [(poses[:, skel.index(j)] - ref[:, names.index(n)]).norm(dim=-1) for j, n in PAIRS.items()]
    )
    return float(d.nanmedian())


def pose2sim_as_skeleton(skel, demo: Path) -> torch.Tensor:
    """Pose2Sim's markers as our joints, the virtual ones made as from the detections."""
    ref, names = pose2sim_markers(demo)
    out = torch.full((ref.shape[0], skel.num_joints, 3), torch.nan, dtype=torch.float64)
    for j, n in PAIRS.items():
        out[:, skel.index(j)] = ref[:, names.index(n)]
    hips = [ref[:, names.index(n)] for n in ("LHip", "RHip")]
    shoulders = [ref[:, names.index(n)] for n in ("LShoulder", "RShoulder")]
    out[:, skel.index("root")] = sum(hips) / 2
    out[:, skel.index("belly")] = sum(hips + shoulders) / 4
    return out


def test_constant_lengths_cost_against_pose2sim(pose2sim_demo: Path) -> None:
    """Is the comparison fair? Pose2Sim's TRC is itself low-pass filtered with free lengths."""
    rig, dirs = inputs(pose2sim_demo)
    raw = fuse_capture(rig, dirs, method="none", fps=FPS)
    skel, tri = raw.skeleton, raw.triangulated
    free = smooth_positions(tri, FPS, "butterworth", 6.0)  # each coordinate: lengths vary
    p2s = pose2sim_as_skeleton(skel, pose2sim_demo)
    # the lower bound: the same constant-length fit and filter applied to Pose2Sim's own output
    start = skel.rest_pose(skel.estimate_bone_lengths(p2s, symmetric=True))
    fitted, lengths = fit_skeleton_lengths(p2s, start, skel, symmetric=True)
    rest = skel.rest_pose(lengths)
    bound = smooth_poses(fitted, rest, skel, FPS, "butterworth", 6.0)
    d_free, d_fit, d_bound = (
        distance_to_pose2sim(x, skel, pose2sim_demo) for x in (free, fitted, bound)
    )
    print(
        f"\nPose2Sim's TRC jitter {jitter(p2s):.2f} mm/frame^2 (ours triangulated "
        f"{jitter(tri):.2f}, Butterworth 6 Hz per coordinate {jitter(free):.2f}); median "
        f"distance to it: our triangulation so filtered {d_free:.1f} mm; Pose2Sim's own output "
        f"fitted with constant lengths {d_fit:.1f} mm, then filtered {d_bound:.1f} mm"
    )
    assert jitter(p2s) < 0.2 * jitter(tri)  # Pose2Sim's result is filtered, ours raw is not
    assert d_free < distance_to_pose2sim(tri, skel, pose2sim_demo)
    assert d_bound > d_free  # constant lengths cost more than filtering gains


def test_filter_halves_the_jitter_and_fills_frame_52(pose2sim_demo: Path) -> None:
    rig, dirs = inputs(pose2sim_demo)
    kw = {"method": "none", "fps": FPS}
    raw = fuse_capture(rig, dirs, **kw)
    filt = fuse_capture(rig, dirs, filter="butterworth", cutoff=6.0, **kw)
    lsq = fuse_capture(rig, dirs, filter="butterworth", cutoff=6.0, fit="lsq", **kw)
    rep = fuse_capture(rig, dirs, filter="butterworth", cutoff=6.0, fit="reprojection", **kw)
    pos = fuse_capture(
        rig, dirs, filter="butterworth", cutoff=6.0, fit="lsq", filter_space="positions", **kw
    )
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
    d_rep, j_rep = distance_to_pose2sim(rep.fused, skel, pose2sim_demo), jitter(rep.fused)
    d_pos, j_pos = distance_to_pose2sim(pos.fused, skel, pose2sim_demo), jitter(pos.fused)
    print(
        f"\nPose2Sim demo: jitter (mean |acceleration|, mm/frame^2) triangulated {j_tri:.2f}, "
        f"filtered {j_filt:.2f} (x{j_tri / j_filt:.1f} less), with fit=lsq {j_lsq:.2f}; median "
        f"distance to Pose2Sim's TRC: triangulated {d_tri:.1f} mm; rest-length skeleton by "
        f"canonical IK {d_rigid:.1f} mm unfiltered, {d_filt:.1f} mm filtered; by the "
        f"least-squares fit {d_lsq_rigid:.1f} mm unfiltered, {d_lsq:.1f} mm filtered; by "
        f"fit=reprojection {d_rep:.1f} mm filtered (jitter {j_rep:.2f}); joints filtered "
        f"before the lsq fit (filter_space=positions) {d_pos:.1f} mm (jitter {j_pos:.2f})"
    )
    assert j_filt < 0.5 * j_tri and j_lsq < 0.5 * j_tri and j_rep < 0.5 * j_tri
    assert j_pos < 0.5 * j_tri and pos.diagnostics["bone_length_std_fused_mm"] < 1e-6
    rep_lengths = skel.bone_lengths(rep.fused)[:, 1:]
    assert float((rep_lengths - rep.bone_lengths[1:]).abs().max()) < 1e-6
    assert d_filt < d_rigid + 2.0 and d_lsq < d_lsq_rigid + 2.0  # the filter moves nothing away
    assert d_lsq < d_filt - 5.0  # chain errors no longer add up (docs/capture.md: the figures)


def test_demo_checks(pose2sim_demo: Path) -> None:
    rig, dirs = inputs(pose2sim_demo)
    with pytest.raises(ValueError, match="give them as cam1_json cam2_json cam3_json"):
        fuse_capture(rig, [dirs[2], dirs[1], dirs[0], dirs[3]], method="none", fps=FPS)
    with pytest.raises(ValueError, match="look like 'body25b'"):
        fuse_capture(rig, dirs, method="none", fps=FPS, layout="body25")
    auto = fuse_capture(rig, dirs, method="none", fps=FPS)  # layout="auto", the default
    assert auto.diagnostics["layout"] == "body25b"
    det = read_openpose_folders(dirs, "body25b", warn=False)
    points, ok, _ = triangulate_detections(det, read_rig(rig), 0.3, True, 40.0)
    skel = auto.skeleton
    fits = {n: layout_fit(points, ok, n, skel) for n in ("body25b", "body25")}
    print(f"layout fit on the demo: BODY_25B {fits['body25b']:.2f}, BODY_25 {fits['body25']:.2f}")
    assert fits["body25b"] > fits["body25"] + 0.1  # the margin of the check
    with pytest.raises(ValueError, match="fps is required"):
        fuse_capture(rig, dirs, method="none")
