"""The exports on the real Pose2Sim demo: TRC against Pose2Sim's own file (header, numbering,
marker names), BVH and MOT round trips, the viewer page. Run with ``-s`` for the figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.capture.pipeline import fuse_capture
from fusepose.data.bvh import read_bvh
from fusepose.io.mot import read_mot
from fusepose.io.trc import read_trc
from fusepose.kinematics import forward_kinematics, inverse_kinematics
from helpers import assert_close

FPS = 60.0


_SAVED: dict[Path, tuple] = {}


@pytest.fixture
def saved(pose2sim_demo: Path, tmp_path_factory: pytest.TempPathFactory):
    """The demo fused once (``method="none"``) and saved with every export (cached: the tests
    share it)."""
    if pose2sim_demo not in _SAVED:
        dirs = [pose2sim_demo / "pose" / f"cam{v}_json" for v in range(1, 5)]
        rig = pose2sim_demo / "calibration" / "Calib_qualisys.toml"
        result = fuse_capture(rig, dirs, method="none", fps=FPS)
        out = tmp_path_factory.mktemp("demo_out")
        written = result.save(out, fps=FPS, trc_markers="pose2sim", bvh_unit="m")
        _SAVED[pose2sim_demo] = (pose2sim_demo, result, written)
    return _SAVED[pose2sim_demo]


def test_trc_matches_pose2sims_own_file(saved) -> None:
    root, result, written = saved
    ours = read_trc(written["trc"])
    ref = read_trc(root / "pose3d_triangulated" / "Balancing_for_IK.trc")
    ours_lines = written["trc"].read_text().splitlines()
    ref_lines = (root / "pose3d_triangulated" / "Balancing_for_IK.trc").read_text().splitlines()
    assert ours_lines[1] == ref_lines[1]  # the header's keys
    # the same rate, frame count, units and original frames: only the marker count differs
    assert [c for k, c in enumerate(ours_lines[2].split("\t")) if k != 3] == [
        c for k, c in enumerate(ref_lines[2].split("\t")) if k != 3
    ]
    assert ours.frames.tolist() == ref.frames.tolist() == list(range(1, 101))
    assert_close(ours.times, ref.times, 1e-12, "times")
    common = [n for n in ours.names if n in ref.names]
    assert set(ours.names) - set(common) == {"Hip"}  # BODY_25B has no hip midpoint marker
    dist = {
        n: float(
            (ours.positions[:, ours.names.index(n)] - ref.positions[:, ref.names.index(n)])
            .norm(dim=-1)
            .nanmedian()
        )
        * 1000.0
        for n in common
    }
    print(
        f"\nour TRC vs Pose2Sim's, median distance per marker (mm): "
        f"{ {n: round(d, 1) for n, d in dist.items()} }"
    )
    assert max(dist.values()) < 60.0, dist  # measured 5-15 mm


def test_bvh_and_mot_round_trips(saved) -> None:
    _, result, written = saved
    skel, rest = result.skeleton, result.rest_pose
    # the BVH holds the capture on the subject's rest bone lengths: FK(IK(pose))
    L = inverse_kinematics(result.fused, rest, skel)
    want = forward_kinematics(L, rest, skel, root_position=result.fused[:, skel.root])
    back = read_bvh(written["bvh"], scale_to_mm="m", up="+y", forward="-z", dtype=torch.float64)
    got = back.positions[:, [back.names.index(n) for n in skel.names]]
    ok = result.valid
    err = float((got[ok] - want[ok]).abs().max())
    print(f"\nBVH round trip on {int(ok.sum())} complete frames: max error {err:.2g} mm")
    assert err < 1e-3
    assert bool(torch.isfinite(got).all())  # lost frames are held, never NaN
    mot = read_mot(written["mot"])
    assert mot.in_degrees and mot.values.shape == (100, 48)
    npz = np.load(written["npz"])
    angles = torch.from_numpy(npz["joint_angles"])
    assert npz["local_rotations"].shape == (100, 16, 4) and angles.shape == (100, 16, 3)
    bones = [j for j in range(16) if skel.parents[j] >= 0]
    assert_close(
        mot.values[:, 3:].reshape(100, 15, 3).nan_to_num(),
        torch.rad2deg(angles[:, bones]).nan_to_num(),
        1e-6,
        "mot vs npz",
    )
    assert_close(
        mot.values[:, :3].nan_to_num(),
        (result.fused[:, skel.root] / 1000.0).nan_to_num(),
        1e-8,
        "root",
    )
    assert "viewer" in written["html"].name and written["html"].stat().st_size > 10_000
