"""Several people: detections matched across views by epipolar cost and tracked over time, on a
synthetic two-person scene (4 cameras, people listed in a random order per camera, a person
missing from a camera, a false detection, a person who leaves for three frames) and on the real
Pose2Sim demo (a bystander seen by two of its cameras)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from fusepose.capture.association import (
    associate_people,
    epipolar_costs,
    fundamental_matrix,
    match_views,
)
from fusepose.capture.keypoints import keypoint_map
from fusepose.capture.sources import fuse_people, read_people, read_views, resolve_layout_of
from fusepose.data.bvh import read_bvh
from fusepose.io.people import PeopleFrames
from fusepose.io.rigs import write_toml_rig
from fusepose.io.trc import read_trc
from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_identity
from fusepose.skeleton import Skeleton
from helpers import assert_close, studio_camera

T = 16
SKEL = Skeleton.preset("totalcapture16")
LAYOUT = SKEL.names  # the detector "sees" the skeleton's own joints


def cameras():
    return [
        studio_camera(e)
        for e in ((4500, 0, 1500), (0, 4500, 1600), (-4500, 300, 1400), (200, -4500, 1500))
    ]


def people() -> torch.Tensor:
    """``(2, T, 16, 3)``: A walks along +x, B stands 1.6 m away and turns his arm."""
    rest = SKEL.rest_pose(torch.tensor(SKEL.default_lengths, dtype=torch.float64))
    t = torch.arange(T, dtype=torch.float64)
    L = quat_identity((T, 16), dtype=torch.float64).clone()
    a = forward_kinematics(L, rest, SKEL, torch.stack([-900 + 30 * t, 0 * t, 950 + 0 * t], -1))
    half = 0.4 * torch.sin(t / 3)
    L[:, SKEL.index("lelb"), 1], L[:, SKEL.index("lelb"), 3] = torch.sin(half), torch.cos(half)
    b = forward_kinematics(L, rest, SKEL, torch.tensor([700.0, 900.0, 950.0]).expand(T, 3))
    return torch.stack([a, b])


def views(truth: torch.Tensor, cams) -> list[PeopleFrames]:
    g = torch.Generator().manual_seed(4)
    out = []
    for v, cam in enumerate(cams):
        frames, dets = [], []
        for t in range(T):
            ps = []
            for p in range(2):
                if p == 1 and (v == 2 or 6 <= t < 9):  # B: never in camera 2, away 3 frames
                    continue
                uv = cam.project(truth[p, t]) + torch.randn(16, 2, generator=g, dtype=torch.float64)
                ps.append(torch.cat([uv, torch.full((16, 1), 0.9, dtype=torch.float64)], -1))
            if v == 0 and t % 4 == 1:  # a false detection somewhere in camera 0
                junk = torch.rand(16, 2, generator=g, dtype=torch.float64) * 600 + 300
                ps.append(torch.cat([junk, torch.full((16, 1), 0.8, dtype=torch.float64)], -1))
            order = torch.randperm(len(ps), generator=g).tolist()
            frames.append(t + 10)
            dets.append(torch.stack([ps[i] for i in order]))
        out.append(PeopleFrames(frames, dets, None, f"cam{v}"))
    return out


def test_fundamental_matrix_holds_for_projected_points() -> None:
    a, b = cameras()[:2]
    X = torch.tensor([[100.0, -200.0, 900.0], [-300.0, 50.0, 1500.0]], dtype=torch.float64)
    xa = torch.cat([a.project(X, distort=False), torch.ones(2, 1, dtype=torch.float64)], -1)
    xb = torch.cat([b.project(X, distort=False), torch.ones(2, 1, dtype=torch.float64)], -1)
    assert float(torch.einsum("ni,ij,nj->n", xb, fundamental_matrix(a, b), xa).abs().max()) < 1e-9


def test_epipolar_costs_are_the_median_distance_over_common_keypoints() -> None:
    """Against a loop over the pairs and keypoints: the symmetric epipolar distance of each
    keypoint both detections see, its median (an even count: the mean of the middle two), inf
    under ``min_common`` keypoints."""
    g = torch.Generator().manual_seed(3)
    cams = cameras()
    F = fundamental_matrix(cams[0], cams[1])
    for K in (1, 4, 16):
        xa, xb = torch.rand(3, K, 2, generator=g) * 1000, torch.rand(4, K, 2, generator=g) * 1000
        ca, cb = torch.rand(3, K, generator=g) - 0.3, torch.rand(4, K, generator=g) - 0.3
        got = epipolar_costs(xa.double(), ca, xb.double(), cb, F, min_common=2)
        for a in range(3):
            for b in range(4):
                d = []
                for k in range(K):
                    if ca[a, k] > 0 and cb[b, k] > 0:
                        pa, pb = (torch.cat([x[k], torch.ones(1)]).double() for x in (xa[a], xb[b]))
                        lb, la = F @ pa, F.T @ pb
                        n = float((pb @ lb).abs())
                        d.append(0.5 * (n / float(la[:2].norm()) + n / float(lb[:2].norm())))
                want = (
                    float(torch.tensor(d, dtype=torch.float64).quantile(0.5))
                    if len(d) >= 2
                    else math.inf
                )
                assert math.isclose(float(got[a, b]), want, rel_tol=1e-9), (K, a, b)
        # batched over frames: each frame's costs as alone
        frames = epipolar_costs(
            torch.stack([xa, xa.flip(0)]).double(),
            torch.stack([ca, ca.flip(0)]),
            torch.stack([xb, xb.flip(0)]).double(),
            torch.stack([cb, cb.flip(0)]),
            F,
            min_common=2,
        )
        assert torch.equal(frames[0], got) and torch.equal(frames[1], got.flip(0, 1))


def test_the_pair_costs_are_the_same_in_chunks_of_any_size() -> None:
    """Frames batched in chunks (each view padded to its most in the chunk): one frame a chunk
    gives the costs of all frames at once, a frame of a camera that saw nobody an empty one."""
    from fusepose.capture.association import _pair_costs

    cams = cameras()
    F = {(a, b): fundamental_matrix(cams[a], cams[b]) for a in range(4) for b in range(a + 1, 4)}
    clean = [dict(zip(v.frames, v.people, strict=True)) for v in views(people(), cams)]
    clean[2][13] = clean[2][13][:0]
    frames = sorted(clean[0])
    whole, single = _pair_costs(clean, frames, F, 3), _pair_costs(clean, frames, F, 3, budget=1)
    for pair in F:
        assert len(whole[pair]) == len(single[pair]) == T
        for a, b in zip(whole[pair], single[pair], strict=True):
            n, m = b.shape
            assert torch.equal(torch.from_numpy(a[:n, :m]), torch.from_numpy(b))
    assert whole[(2, 3)][3].shape[0] >= 1 and single[(2, 3)][3].shape[0] == 0


def test_two_people_are_matched_across_views_and_tracked() -> None:
    truth, cams = people(), cameras()
    got = associate_people(views(truth, cams), cams, LAYOUT)
    assert got.num_tracks == 2  # the false detections are seen by one camera only: nobody
    assert got.frames.tolist() == list(range(10, 10 + T))
    centre = truth.mean(-2)  # (2, T, 3)
    # person 0 is A (seen in every frame), person 1 is B through his absence
    assert_close(got.centres[:, 0], centre[0], 5.0, "A's centre")
    back = [t for t in range(T) if not 6 <= t < 9]
    assert_close(got.centres[back, 1], centre[1, back], 5.0, "B's centre")
    assert bool(torch.isnan(got.centres[6:9, 1]).all())
    assert got.tracks[1].rows.tolist() == back  # each person kept on the frames seen only
    # each person's detections are his own in every camera
    for n in range(2):
        for v, cam in enumerate(cams):
            seen = (got.confidences[:, n, v] > 0).all(-1)
            want = [t for t in range(T) if not (n == 1 and (v == 2 or 6 <= t < 9))]
            assert seen.nonzero()[:, 0].tolist() == want, (n, v)
            if not want:
                continue
            err = (got.points[want, n, v] - cam.project(truth[n, want])).norm(dim=-1)
            assert float(err.max()) < 10.0
    one = got.person(1)
    assert one.points.shape == (T, 4, 16, 2) and bool(one.missing[:, 2].all())
    with pytest.raises(ValueError, match="person 2 does not exist: 2 people"):
        got.person(2)
    assert associate_people(views(truth, cams), cams, LAYOUT, max_people=1).num_tracks == 1


def test_a_person_hidden_longer_than_the_tracking_bridges_is_one_track() -> None:
    """B is out of view 3 frames: tracking that bridges only 1 splits him in two, joined again
    (his return where he left, A seen all the while: never A's); without joining, 3 tracks."""
    truth, cams = people(), cameras()
    got = associate_people(views(truth, cams), cams, LAYOUT, max_gap=1)
    back = [t for t in range(T) if not 6 <= t < 9]
    assert got.num_tracks == 2 and got.tracks[1].rows.tolist() == back
    split = associate_people(views(truth, cams), cams, LAYOUT, max_gap=1, max_rejoin_gap=0)
    assert split.num_tracks == 3
    assert [t.rows.tolist() for t in split.tracks[1:]] == [back[6:], back[:6]]  # longest first


def test_one_person_a_frame_is_associated_as_the_matching_would() -> None:
    """Views of at most one detection a frame take the shortcut (one track, every frame at once):
    the same person as the frame-by-frame matching gives, where a second detection in one frame
    sends the views through that matching."""
    truth, cams = people()[0], cameras()
    g = torch.Generator().manual_seed(5)
    one = []
    for v, cam in enumerate(cams):  # A alone; nobody in any camera at every fifth frame
        uv = cam.project(truth) + torch.randn(T, 16, 2, generator=g, dtype=torch.float64)
        dets = torch.cat([uv, torch.full((T, 16, 1), 0.9, dtype=torch.float64)], -1)
        nobody = torch.zeros(0, 16, 3, dtype=torch.float64)
        seen = [dets[t : t + 1] if t % 5 else nobody for t in range(T)]
        one.append(PeopleFrames(list(range(10, 10 + T)), seen, None, f"cam{v}"))

    one[1].people[3] = one[1].people[3][:0]  # frame 3 seen by cameras 0, 2, 3 only
    for v in (1, 2, 3):
        one[v].people[8] = one[v].people[8][:0]  # frame 8 by camera 0 alone: nobody
    fast = associate_people(one, cams, LAYOUT)
    junk = torch.cat([torch.full((1, 16, 2), 5000.0), torch.full((1, 16, 1), 0.05)], -1).double()
    slow_views = [PeopleFrames(v.frames, list(v.people), None, v.source) for v in one]
    slow_views[2].people[7] = torch.cat([slow_views[2].people[7], junk])  # two in one frame
    slow = associate_people(slow_views, cams, LAYOUT)
    assert fast.num_tracks == slow.num_tracks == 1
    assert torch.equal(fast.confidences, slow.confidences)
    assert torch.allclose(fast.points.nan_to_num(-1), slow.points.nan_to_num(-1))
    assert torch.allclose(fast.centres.nan_to_num(-1), slow.centres.nan_to_num(-1), atol=1e-9)
    assert bool(torch.isnan(fast.centres[[0, 5, 8, 10, 15], 0]).all())  # no two cameras saw A
    assert bool(torch.isfinite(fast.centres[3, 0]).all()) and not bool(fast.confidences[8].any())
    gone = [PeopleFrames(v.frames, [p[:0] for p in v.people], None, v.source) for v in one]
    assert associate_people(gone, cams, LAYOUT).num_tracks == 0


def _mmpose_dirs(root: Path, truth: torch.Tensor, cams, prefix: str = "cam") -> list[Path]:
    dirs = []
    for v, view in enumerate(views(truth, cams)):  # as MMPose per-image files
        d = root / f"{prefix}{v}"
        d.mkdir()
        for n, p in zip(view.frames, view.people, strict=True):
            inst = [
                {"keypoints": q[:, :2].tolist(), "keypoint_scores": q[:, 2].tolist()} for q in p
            ]
            (d / f"{n:06d}.json").write_text(json.dumps(inst))
        dirs.append(d)
    return dirs


def test_wrong_camera_order_of_several_people_is_an_error_before_the_association(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    truth, cams = people(), cameras()
    write_toml_rig(cams, tmp_path / "rig.toml")
    dirs = _mmpose_dirs(tmp_path, truth, cams, prefix="view")  # names that say nothing
    wrong = [dirs[1], dirs[0], dirs[2], dirs[3]]
    import fusepose.capture.sources as sources

    def never(*args, **kwargs):
        raise AssertionError("the association ran before the camera-order check")

    monkeypatch.setattr(sources, "associate_people", never)
    order = r"in the order view0 view1 view2 view3"
    with pytest.raises(ValueError, match=f"out of the rig's camera order.*{order}"):
        read_people(tmp_path / "rig.toml", wrong, layout=LAYOUT)
    with pytest.raises(ValueError, match=order):
        fuse_people(tmp_path / "rig.toml", wrong, person="all", layout=LAYOUT, method="none")
    from typer.testing import CliRunner

    from fusepose.cli import app

    rig = str(tmp_path / "rig.toml")
    args = ["fuse", rig, *map(str, wrong), "--method", "none", "--fps", "30", "--person", "all"]
    run = CliRunner().invoke(app, [*args, "--layout", ",".join(LAYOUT)])
    assert run.exit_code == 2 and len(run.output.strip().splitlines()) == 1, run.output
    assert "view0 view1 view2 view3" in run.output
    with pytest.raises(AssertionError, match="before the camera-order check"):  # unchecked
        read_people(tmp_path / "rig.toml", wrong, layout=LAYOUT, check_order=False)
    with pytest.raises(AssertionError, match="before the camera-order check"):  # right order
        read_people(tmp_path / "rig.toml", dirs, layout=LAYOUT)


def test_every_person_fused_from_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    truth, cams = people(), cameras()
    write_toml_rig(cams, tmp_path / "rig.toml")
    dirs = _mmpose_dirs(tmp_path, truth, cams)
    assert read_people(tmp_path / "rig.toml", dirs, layout=LAYOUT).num_tracks == 2
    results = fuse_people(
        tmp_path / "rig.toml", dirs, person="all", layout=LAYOUT, method="none", fps=30.0
    )
    assert sorted(results) == [0, 1]
    for n in range(2):
        r = results[n]
        ok = r.valid
        assert int(ok.sum()) == (T if n == 0 else T - 3)
        err = (r.triangulated[ok] - truth[n][ok]).norm(dim=-1)
        assert float(err.median()) < 10.0, n
    auto = fuse_people(tmp_path / "rig.toml", dirs, person="all", layout=LAYOUT, method="none",
                       fps=30.0, world_up="auto")  # fmt: skip
    turns = [auto[n].diagnostics["world_up"]["rotation"] for n in range(2)]
    assert turns[0] == turns[1]  # one world for everybody: the first person's up
    assert auto[1].diagnostics["world_up"]["option"] == auto[0].diagnostics["world_up"]["rig_up"]
    assert auto[0].diagnostics["world_up"]["subject_tilt_deg"] < 1e-6
    with pytest.raises(ValueError, match="person must be a number or 'all'"):
        fuse_people(tmp_path / "rig.toml", dirs, person="first", layout=LAYOUT, method="none")
    import fusepose.capture.pipeline as pipeline

    real = pipeline.fuse_capture

    def fails_for_b(rig, det, **kw):  # as for a person too little seen to build a skeleton
        if not bool((det.confidences[:, 2] > 0).any()):  # B: never in camera 2
            raise ValueError("bones ['belly'] were never triangulated")
        return real(rig, det, **kw)

    monkeypatch.setattr(pipeline, "fuse_capture", fails_for_b)
    with pytest.warns(UserWarning, match=r"1 of 2 people not fused: person 1: bones"):
        some = fuse_people(tmp_path / "rig.toml", dirs, person="all", layout=LAYOUT,
                           method="none", fps=30.0)  # fmt: skip
    assert list(some) == [0]
    import fusepose.capture.sources as sources

    monkeypatch.setattr(sources, "MIN_TRACK_FRAMES", 14)  # B is seen in 13 of the 16 frames
    with pytest.warns(UserWarning, match=r"1 of 2 people not fused: 1 seen in fewer than 14 fr"):
        assert list(fuse_people(tmp_path / "rig.toml", dirs, person="all", layout=LAYOUT,
                                method="none", fps=30.0)) == [0]  # fmt: skip
    with pytest.raises(ValueError, match=r"bones \['belly'\]"):  # asked for by number: an error
        fuse_people(tmp_path / "rig.toml", dirs, person=1, layout=LAYOUT, method="none", fps=30.0)
    monkeypatch.undo()
    # the command line: --person all writes one folder per person
    from typer.testing import CliRunner

    from fusepose.cli import app

    args = [
        "fuse",
        str(tmp_path / "rig.toml"),
        *map(str, dirs),
        "--method",
        "none",
        "--fps",
        "30",
        "--layout",
        ",".join(LAYOUT),
        "--out",
        str(tmp_path / "out"),
    ]
    run = CliRunner().invoke(
        app, [*args, "--person", "all", "--trc-markers", "pose2sim", "--bvh-unit", "m"]
    )
    assert run.exit_code == 0, run.output
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == [".fusepose-output", "fuse.toml", "person_0", "person_1"]  # one set
    one = tmp_path / "out" / "person_1"
    assert "RKnee" in read_trc(one / "capture_fused.trc").names
    bvh = read_bvh(one / "capture_fused.bvh", scale_to_mm="m", up="+y", forward="-z")
    assert float((bvh.positions[0, 0].double() - results[1].fused[0, 0]).norm()) < 1e-3
    run = CliRunner().invoke(app, [*args, "--bvh-unit", "inch"])
    assert run.exit_code != 0 and "--bvh-unit must be cm, m or mm" in run.output
    run = CliRunner().invoke(app, [*args, "--person", "7"])
    assert run.exit_code == 2 and "person 7 does not exist: 2 people" in run.output


def test_deeplabcut_files_of_several_animals(tmp_path: Path) -> None:
    truth, cams = people(), cameras()
    write_toml_rig(cams, tmp_path / "rig.toml")
    files = []
    for v, view in enumerate(views(truth, cams)):  # slots "ind1".."ind3", filled in file order
        head = ["scorer"] + ["DLC"] * 3 * 16 * 3
        inds = ["individuals"] + [f"ind{i}" for i in range(1, 4) for _ in range(16 * 3)]
        parts = ["bodyparts"] + [n for _ in range(3) for n in LAYOUT for _ in range(3)]
        coords = ["coords"] + ["x", "y", "likelihood"] * 16 * 3
        rows = [head, inds, parts, coords]
        for n, p in zip(view.frames, view.people, strict=True):
            cells = [f"{x:.4f}" for q in p for x in q.reshape(-1).tolist()]
            rows.append([str(n), *cells, *[""] * (3 * 16 * 3 - len(cells))])
        path = tmp_path / f"cam{v}DLC_resnet50.csv"
        path.write_text("\n".join(",".join(r) for r in rows) + "\n")
        files.append(path)
    result = fuse_people(tmp_path / "rig.toml", files, person=1, method="none", fps=30.0)[1]
    ok = result.valid
    assert int(ok.sum()) == T - 3
    assert float((result.triangulated[ok] - truth[1][ok]).norm(dim=-1).median()) < 10.0


def test_layout_resolution() -> None:
    whole = PeopleFrames([0], [torch.zeros(1, 133, 3)], None, "w")
    names, cut = resolve_layout_of([whole, whole], "auto")
    assert len(names) == 23 and names[-1] == "RHeel" and cut[0].people[0].shape == (1, 23, 3)
    dlc = PeopleFrames([0], [torch.zeros(1, 2, 3)], ("left_knee", "nose"), "d")
    assert resolve_layout_of([dlc], "auto")[0] == ("LKnee", "Nose")
    with pytest.raises(ValueError, match="17 keypoints per person, the layout 25"):
        resolve_layout_of([PeopleFrames([0], [torch.zeros(1, 17, 3)], None, "c")], "body25b")
    with pytest.raises(ValueError, match="different keypoint counts"):
        resolve_layout_of([whole, dlc], "auto")
    # HALPE-26 names its hip midpoint and neck: the skeleton's root and neck are those keypoints
    kmap = keypoint_map("halpe26", "totalcapture16")
    for joint, source in (("root", ("Hip",)), ("neck", ("Neck",)), ("lkne", ("LKnee",))):
        assert tuple(kmap.layout[i] for i in kmap.sources[SKEL.index(joint)]) == source
    assert len(keypoint_map("wholebody", "human36m17").layout) == 23


def test_pose2sim_demo_main_subject_and_a_bystander(pose2sim_demo: Path) -> None:
    from fusepose.capture.pipeline import fuse_capture

    rig = pose2sim_demo / "calibration" / "Calib_qualisys.toml"
    dirs = [pose2sim_demo / "pose" / f"cam{v}_json" for v in range(1, 5)]
    assert [max(p.shape[0] for p in v.people) for v in read_views(dirs)] == [3, 2, 1, 1]
    got = read_people(rig, dirs, layout="body25b")
    seen = (got.confidences > 0).any(-1)  # (T, N, V)
    # person 0 is the subject, in all four cameras; person 1 a bystander 4.5 m off, in two
    assert seen[:, 0].sum(0).tolist()[:3] == [100, 100, 100]
    assert seen[:, 1, 2:].sum() == 0 and int(seen[:, 1, :2].all(-1).sum()) > 80
    print(f"\nPose2Sim demo: {got.num_tracks} tracks; frames per camera {seen.sum(0).tolist()}")
    # OpenPose split the subject in two in camera 1's frame 37 (upper body, lower body); the
    # most confident detection there is the bystander. The association joins the two parts:
    kp = read_views(dirs[:1])[0].people[37]
    subject = got.person(0)
    conf = subject.confidences[37, 0]
    upper, lower = kp[0, :, 2] >= 0.3, kp[1, :, 2] >= 0.3
    assert not bool((upper & lower).any()) and bool((conf[upper | lower] > 0).all())
    assert_close(subject.points[37, 0][upper], kp[0, upper, :2], 0.0, "upper body")
    assert_close(subject.points[37, 0][lower], kp[1, lower, :2], 0.0, "lower body")
    # every other frame: the one-person pipeline's result (the most confident person per file)
    ours = fuse_capture(rig, subject, method="none", fps=60.0)
    plain = fuse_capture(rig, dirs, method="none", fps=60.0)
    other = torch.arange(100) != 37
    a, b = ours.triangulated[other], plain.triangulated[other]
    assert torch.equal(torch.isnan(a), torch.isnan(b))
    assert_close(a.nan_to_num(), b.nan_to_num(), 1e-9, "same as the one-person pipeline")
    # everyone: the bystander, seen from two cameras only, has no shoulders to build a skeleton
    with pytest.warns(UserWarning, match=r"1 of 2 people not fused: person 1: bones"):
        everyone = fuse_people(rig, dirs, person="all", method="none", fps=60.0)
    assert list(everyone) == [0]


def _greedy_pairs(cost: torch.Tensor, limit: float) -> set[tuple[int, int]]:
    """The greedy rule the assignment replaced: the cheapest pair first, each detection once."""
    order = sorted((float(cost[i, j]), i, j) for i in range(2) for j in range(2, 4))
    used: set[int] = set()
    out = set()
    for c, i, j in order:
        if c < limit and i not in used and j not in used:
            out.add((i, j))
            used |= {i, j}
    return out


def test_views_are_matched_by_least_total_cost_where_greedy_fails() -> None:
    # two cameras, two people: detection 0 of camera 0 lies near the epipolar line of person B
    # in camera 1 (cost 4), nearer than its own match there (6); greedy takes that pair first
    nodes = [(0, 0), (0, 1), (1, 0), (1, 1)]  # A0, B0, A1, B1
    cross = torch.tensor([[6.0, 4.0], [16.0, 6.0]])  # rows camera 0, columns camera 1
    cost = torch.full((4, 4), torch.inf, dtype=torch.float64)
    cost[:2, 2:], cost[2:, :2] = cross, cross.T
    seen = [torch.ones(2, 5, dtype=torch.bool)] * 2
    assert _greedy_pairs(cost, 40.0) == {(0, 3), (1, 2)}  # 4 + 16 = 20: A with B's detection
    groups = sorted(sorted(g) for g in match_views(nodes, cost, seen, 40.0))
    assert groups == [[0, 2], [1, 3]]  # 6 + 6 = 12, the least total cost
    # a pair at or over the limit is never matched: leaving both unmatched is cheaper
    cross[0, 1], cross[1, 0], cross[1, 1] = 45.0, 45.0, 40.0
    cost[:2, 2:], cost[2:, :2] = cross, cross.T
    assert sorted(sorted(g) for g in match_views(nodes, cost, seen, 40.0)) == [[0, 2], [1], [3]]
    # three cameras: the third joins each person by its mean cost to the group
    nodes3 = [*nodes, (2, 0), (2, 1)]
    cost3 = torch.full((6, 6), torch.inf, dtype=torch.float64)
    cost3[:4, :4] = cost
    cost3[:4, 4:] = torch.tensor([[3.0, 30.0], [30.0, 3.0], [5.0, 4.0], [25.0, 5.0]])
    cost3[4:, :4] = cost3[:4, 4:].T
    cost3[1, 3] = cost3[3, 1] = 6.0
    got = sorted(sorted(g) for g in match_views(nodes3, cost3, [seen[0]] * 3, 40.0))
    assert got == [[0, 2, 4], [1, 3, 5]]


def test_a_camera_matched_before_the_others_could_tell_is_matched_again() -> None:
    """Cameras A and B alone pair the two people wrongly (each with the other's detection 2 px
    nearer its epipolar line); camera C sees them apart. The first pass keeps A's wrong pairs
    and C cannot choose between the mixed groups (16 px either way); the passes that follow
    re-assign each camera to the others' groups and reach the right ones (pairwise costs 14
    against 40 px per person)."""
    inf = math.inf
    a0, a1, b0, b1, c0, c1 = range(6)
    nodes = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]
    cost = torch.full((6, 6), inf, dtype=torch.float64)
    pairs = {
        (a0, b0): 10, (a0, b1): 8, (a1, b1): 10, (a1, b0): 8,
        (c0, a0): 2, (c0, b0): 2, (c0, a1): 30, (c0, b1): 30,
        (c1, a1): 2, (c1, b1): 2, (c1, a0): 30, (c1, b0): 30,
    }  # fmt: skip
    for (i, j), c in pairs.items():
        cost[i, j] = cost[j, i] = c
    seen = [torch.ones(2, 3, dtype=torch.bool)] * 3  # two people per camera, never one's parts
    right = [[a0, b0, c0], [a1, b1, c1]]
    got = sorted(sorted(g) for g in match_views(nodes, cost, seen, 40.0))
    assert got == right
    first_pass = sorted(sorted(g) for g in match_views(nodes, cost, seen, 40.0, max_sweeps=0))
    assert first_pass != right  # what the passes after the first are for


def _walkers(frames: int) -> torch.Tensor:
    """``(2, frames, 16, 3)`` at 30 fps: A walks a circle of 1.2 m at 1 m/s, B walks up and down
    a line 1.5 m from its centre, both swinging an elbow."""
    rest = SKEL.rest_pose(torch.tensor(SKEL.default_lengths, dtype=torch.float64))
    t = torch.arange(frames, dtype=torch.float64) / 30.0
    L = quat_identity((frames, 16), dtype=torch.float64).clone()
    half = 0.4 * torch.sin(2 * math.pi * t)
    L[:, SKEL.index("lelb"), 1], L[:, SKEL.index("lelb"), 3] = torch.sin(half), torch.cos(half)
    a = torch.stack([1200 * torch.cos(t / 1.2), 1200 * torch.sin(t / 1.2), 950 + 0 * t], -1)
    b = torch.stack([-1500 + 0 * t, 1200 * torch.sin(t / 1.5), 950 + 0 * t], -1)
    return torch.stack([forward_kinematics(L, rest, SKEL, root) for root in (a, b)])


def test_cameras_out_of_sync_are_synced_before_the_association(tmp_path: Path) -> None:
    frames, true = 120, [0, 0, 10, 0]  # camera 2's frame f + 10 shows the moment of frame f
    truth, cams = _walkers(frames), cameras()
    g = torch.Generator().manual_seed(2)
    for v, cam in enumerate(cams):
        d = tmp_path / f"cam{v}"
        d.mkdir()
        for f in range(frames):
            moment, inst = f - true[v], []
            for p in range(2) if moment >= 0 else ():
                uv = cam.project(truth[p, moment])
                uv = uv + torch.randn(uv.shape, generator=g, dtype=torch.float64)
                inst.append({"keypoints": uv.tolist(), "keypoint_scores": [0.9] * 16})
            (d / f"{f:06d}.json").write_text(json.dumps(inst))
    rig, dirs = tmp_path / "rig.toml", [tmp_path / f"cam{v}" for v in range(4)]
    write_toml_rig(cams, rig)
    as_is = read_people(rig, dirs, layout=LAYOUT)  # camera 2's people 33 cm away: a third track
    assert as_is.frame_offsets == (0, 0, 0, 0) and as_is.num_tracks == 3
    found = read_people(rig, dirs, layout=LAYOUT, camera_offsets="auto")
    assert found.frame_offsets == tuple(true) and found.num_tracks == 2
    given = read_people(rig, dirs, layout=LAYOUT, camera_offsets="0,0,10.4,0")
    assert given.frame_offsets == tuple(true) and given.num_tracks == 2

    def fused(option, person) -> dict:
        got = fuse_people(rig, dirs, person=person, layout=LAYOUT, method="none", fps=30.0,
                          camera_offsets=option)  # fmt: skip
        for r in got.values():  # camera 0's frame numbers are the moments
            ok = r.valid & (r.frames >= 0) & (r.frames < frames)
            errs = [(r.triangulated[ok] - truth[p, r.frames[ok]]).norm(dim=-1) for p in (0, 1)]
            assert min(float(e.median()) for e in errs) < 5.0  # 1 px noise: 3.4 mm
        return {n: r.diagnostics["camera_offsets"] for n, r in got.items()}

    assert fused("0,0,10,0", "all") == {
        n: {"offsets": true, "source": "given", "before_association": true} for n in (0, 1)
    }
    auto = fused("auto", 0)[0]  # the rest found per person: nothing
    assert auto["offsets"] == true and auto["before_association"] == true


def test_two_people_who_cross_out_of_view_keep_who_they_are() -> None:
    """A and B walk towards each other and pass while no camera sees them (frames 5-10, longer
    than the tracking bridges): each comes back nearer where the other left, so their positions
    would join them swapped; B is 8 % smaller, and each is joined to himself."""
    t = torch.arange(T, dtype=torch.float64)
    L = quat_identity((T, 16), dtype=torch.float64)
    lengths = torch.tensor(SKEL.default_lengths, dtype=torch.float64)
    truth = []
    for scale, x0, dx, y in ((1.0, -600.0, 60.0, 0.0), (0.92, 600.0, -60.0, 150.0)):
        root = torch.stack([x0 + dx * t, y + 0 * t, 950 * scale + 0 * t], -1)
        truth.append(forward_kinematics(L, SKEL.rest_pose(lengths * scale), SKEL, root))
    truth = torch.stack(truth)  # (2, T, 16, 3)
    cams = cameras()
    g = torch.Generator().manual_seed(6)
    seen = [f for f in range(T) if not 5 <= f <= 10]
    views = []
    for v, cam in enumerate(cams):
        dets = []
        for f in range(T):
            ps = [
                torch.cat([cam.project(truth[p, f]) + torch.randn(16, 2, generator=g).double(),
                           torch.full((16, 1), 0.9, dtype=torch.float64)], -1)
                for p in range(2) if f in seen
            ]  # fmt: skip
            dets.append(torch.stack(ps) if ps else torch.zeros(0, 16, 3, dtype=torch.float64))
        views.append(PeopleFrames(list(range(T)), dets, None, f"cam{v}"))
    got = associate_people(views, cams, LAYOUT, max_gap=1)
    assert got.num_tracks == 2
    centre = truth.mean(-2)  # (2, T, 3)
    for n in range(2):
        who = int((got.centres[0, n] - centre[:, 0]).norm(dim=-1).argmin())  # at the start
        assert_close(got.centres[seen, n], centre[who, seen], 10.0, f"person {n}")
