import pytest
import torch

from fusepose import Skeleton


def test_totalcapture16_structure():
    s = Skeleton.preset("totalcapture16")
    assert s.names[:4] == ("root", "rhip", "rkne", "rank")
    assert s.num_joints == 16 and s.root == 0
    assert s.names[s.parents[s.index("lsho")]] == "neck"
    assert s.names[s.parents[s.index("nose")]] == "neck"
    assert s.names[s.parents[s.index("belly")]] == "root"
    assert s.children[s.index("neck")] == tuple(s.indices(["nose", "lsho", "rsho"]))
    assert (s.index("lelb"), s.index("relb")) in s.left_right
    assert len(s.left_right) == 6
    order = s.topological_order
    assert all(order.index(s.parents[j]) < order.index(j) for j in range(16) if j != s.root)


def test_human36m17_root_at_6_and_general_order():
    s = Skeleton.preset("human36m17")
    assert s.root == 6 and s.names[6] == "Pelvis"
    assert s.names[0] == "RAnk" and s.names[16] == "Neck/Nose"
    assert s.names[s.parents[s.index("Head")]] == "Neck/Nose"
    assert s.levels[0] == (6,)
    assert s.depths[s.index("RAnk")] == 3


def test_unknown_names_are_clear_errors():
    s = Skeleton.preset("totalcapture16")
    with pytest.raises(ValueError, match="unknown joint name 'elbow'"):
        s.index("elbow")
    with pytest.raises(ValueError, match="unknown skeleton preset"):
        Skeleton.preset("smpl")
    assert s.index("LSHO") == s.index("lsho")


def test_custom_skeleton_validation():
    s = Skeleton.from_parent_names(["pelvis", "lleg", "rleg"], [None, "pelvis", "pelvis"])
    assert s.parents == (-1, 0, 0) and s.left_right == ((1, 2),)
    with pytest.raises(ValueError, match="exactly one root"):
        Skeleton(names=("a", "b"), parents=(-1, -1))
    with pytest.raises(ValueError, match="cycle"):
        Skeleton(names=("a", "b", "c"), parents=(-1, 2, 1))
    with pytest.raises(ValueError, match="unique"):
        Skeleton(names=("a", "a"), parents=(-1, 0))
    with pytest.raises(ValueError, match="not a joint name"):
        Skeleton.from_parent_names(["a", "b"], [None, "x"])
    with pytest.raises(ValueError, match="rest_directions"):
        s.rest_pose(torch.ones(3))


def test_immutable():
    s = Skeleton.preset("totalcapture16")
    with pytest.raises(AttributeError):
        s.parents = (0,)
    assert hash(s) == hash(Skeleton.preset("totalcapture16"))


@pytest.mark.parametrize("preset", ["totalcapture16", "human36m17"])
def test_rest_pose_is_a_t_pose_with_the_given_lengths(preset):
    s = Skeleton.preset(preset)
    lengths = s.default_bone_lengths(torch.float64) * 1.1
    rest = s.rest_pose(lengths)
    torch.testing.assert_close(
        s.bone_lengths(rest), lengths * (torch.arange(s.num_joints) != s.root)
    )
    bones = s.bone_vectors(rest)
    arms = [j for j, n in enumerate(s.names) if n.lower()[1:4] in ("elb", "wri")]
    legs = [j for j, n in enumerate(s.names) if n.lower()[1:4] in ("kne", "ank")]
    assert torch.allclose(bones[arms, 2], torch.zeros(len(arms), dtype=torch.float64))  # horizontal
    assert (bones[legs, 2] < 0).all() and torch.allclose(
        bones[legs, :2], torch.zeros(len(legs), 2, dtype=torch.float64)
    )
    batched = s.rest_pose(torch.stack([lengths, 2 * lengths]))
    torch.testing.assert_close(batched[1], 2 * rest)


def test_rest_pose_world_from_body_rotates():
    s = Skeleton.preset("totalcapture16")
    q = torch.tensor(
        [0.7071067811865476, 0.0, 0.0, 0.7071067811865476], dtype=torch.float64
    )  # +90 about x
    rest = s.rest_pose(s.default_bone_lengths(torch.float64), world_from_body=q)
    head = rest[s.index("nose")]
    # +90 deg about x takes the body's up (+z) to -y: the head points along -y.
    assert head[1] < -600
    torch.testing.assert_close(head[2], torch.tensor(0.0, dtype=torch.float64), atol=1e-9, rtol=0)


def test_estimate_bone_lengths_is_robust_and_symmetric():
    s = Skeleton.preset("totalcapture16")
    truth = s.default_bone_lengths(torch.float64)
    rest = s.rest_pose(truth)
    g = torch.Generator().manual_seed(0)
    poses = rest + torch.randn(500, 16, 3, generator=g, dtype=torch.float64) * 5.0
    poses[::10, s.index("lwri")] += 400.0  # 10 % gross outliers
    poses[7, s.index("relb")] = torch.nan
    est = s.estimate_bone_lengths(poses)
    assert est[s.root] == 0
    assert (est - truth).abs().max() < 6.0
    sym = s.estimate_bone_lengths(poses, symmetric=True)
    assert sym[s.index("lwri")] == sym[s.index("rwri")]
    valid = torch.ones(500, 16, dtype=torch.bool)
    valid[::10, s.index("lwri")] = False
    clean = s.estimate_bone_lengths(poses, valid=valid)
    assert abs(clean[s.index("lwri")] - truth[s.index("lwri")]) < 2.0
    with pytest.raises(ValueError, match="valid must have shape"):
        s.estimate_bone_lengths(poses, valid=valid[0])


def test_bone_lengths_shape_errors():
    s = Skeleton.preset("totalcapture16")
    with pytest.raises(ValueError, match=r"pose must have shape \(\.\.\., 16, 3\)"):
        s.bone_lengths(torch.zeros(5, 17, 3))
