"""BVH rigs of the common exporters: built-in maps, matching by name, user TOML maps.

The fixtures are humanoid hierarchies written here from each exporter's public naming
convention (y up, facing +z, the subject's left at +x, centimetres), with random motion.
"""

from __future__ import annotations

import pytest
import torch

from fusepose.data.bvh import read_bvh
from fusepose.data.retarget import PRESET_POINTS, builtin_joint_map, detect_rig, retarget
from fusepose.data.rig_names import JointMapError, match_by_name, parse_name, read_joint_map

ZXY = ("Zrotation", "Xrotation", "Yrotation")
ROOT6 = ("Xposition", "Yposition", "Zposition", *ZXY)


def humanoid(n: dict, sides=("Left", "Right")) -> list:
    """A rig spec (see tests/data/conftest.py) from a naming table ``n``: ``pelvis``, ``spine``
    and ``neck`` (lists), ``head``, ``tip`` (a joint above the head, or None: an End Site),
    ``legroot`` (a joint between pelvis and thighs, or None), and per side (``{s}`` in the
    name) ``clavicle``, ``upperarm``, ``forearm``, ``hand``, ``thigh``, ``shin``, ``foot``;
    ``twist``: insert ``<name>Twist``-style joints named by ``twist.format(name)`` after the
    upper arm and thigh; ``extra``: joint names hung under the hand."""
    rig = [(n["pelvis"], -1, (0.0, 0.0, 0.0), ROOT6)]

    def add(name, parent, offset):
        index = [r[0] for r in rig].index(parent)
        rig.append((name, index, tuple(float(v) for v in offset), () if name is None else ZXY))

    parent = n["pelvis"]
    for name in n["spine"]:
        add(name, parent, (0, 12, 0))
        parent = name
    chest = parent
    for name in n["neck"]:
        add(name, parent, (0, 8, 0))
        parent = name
    add(n["head"], parent, (0, 10, 0))
    if n.get("tip"):
        add(n["tip"], n["head"], (0, 15, 0))
        add(None, n["tip"], (0, 2, 0))
    else:
        add(None, n["head"], (0, 15, 0))
    legs = n["pelvis"]
    if n.get("legroot"):
        add(n["legroot"], n["pelvis"], (0, -1, 0))
        legs = n["legroot"]
    for side, sign in zip(sides, (1.0, -1.0), strict=True):
        f = {
            k: n[k].format(s=side)
            for k in ("clavicle", "upperarm", "forearm", "hand", "thigh", "shin", "foot")
        }
        add(f["clavicle"], chest, (sign * 3, 10, 0))
        add(f["upperarm"], f["clavicle"], (sign * 15, 0, 0))
        arm = f["upperarm"]
        if n.get("twist"):
            add(n["twist"].format(f["upperarm"]), arm, (sign * 14, 0, 0))
            arm = n["twist"].format(f["upperarm"])
        add(f["forearm"], arm, (sign * 14 if n.get("twist") else sign * 28, 0, 0))
        add(f["hand"], f["forearm"], (sign * 25, 0, 0))
        add(None, f["hand"], (sign * 10, 0, 0))
        for extra in n.get("extra", ()):
            add(extra.format(s=side), f["hand"], (sign * 3, 0, 3))
            add(None, extra.format(s=side), (sign * 3, 0, 0))
        add(f["thigh"], legs, (sign * 9, 0, 0))
        leg = f["thigh"]
        if n.get("twist"):
            add(n["twist"].format(f["thigh"]), leg, (0, -21, 0))
            leg = n["twist"].format(f["thigh"])
        add(f["shin"], leg, (0, -22 if n.get("twist") else -43, 0))
        add(f["foot"], f["shin"], (0, -42, 0))
        add(None, f["foot"], (0, -6, 12))
    return rig


MB = dict(
    clavicle="{s}Shoulder",
    upperarm="{s}Arm",
    forearm="{s}ForeArm",
    hand="{s}Hand",
    thigh="{s}UpLeg",
    shin="{s}Leg",
    foot="{s}Foot",
)
RIGS = {
    "mixamo": (
        dict(
            pelvis="mixamorig:Hips",
            spine=["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
            neck=["mixamorig:Neck"],
            head="mixamorig:Head",
            tip="mixamorig:HeadTop_End",
            **{k: "mixamorig:" + v for k, v in MB.items()},
        ),
        ("Left", "Right"),
    ),
    "daz_secondlife": (
        dict(
            pelvis="hip",
            spine=["abdomen", "chest"],
            neck=["neck"],
            head="head",
            clavicle="{s}Collar",
            upperarm="{s}Shldr",
            forearm="{s}ForeArm",
            hand="{s}Hand",
            thigh="{s}Thigh",
            shin="{s}Shin",
            foot="{s}Foot",
        ),
        ("l", "r"),
    ),
    "daz_genesis": (
        dict(
            pelvis="hip",
            spine=["abdomenLower", "abdomenUpper", "chestLower", "chestUpper"],
            neck=["neckLower", "neckUpper"],
            head="head",
            legroot="pelvis",
            clavicle="{s}Collar",
            upperarm="{s}ShldrBend",
            forearm="{s}ForearmBend",
            hand="{s}Hand",
            thigh="{s}ThighBend",
            shin="{s}Shin",
            foot="{s}Foot",
            twist="{}_twist",
        ),
        ("l", "r"),
    ),
    "unreal_mannequin": (
        dict(
            pelvis="pelvis",
            spine=["spine_01", "spine_02", "spine_03"],
            neck=["neck_01"],
            head="head",
            clavicle="clavicle_{s}",
            upperarm="upperarm_{s}",
            forearm="lowerarm_{s}",
            hand="hand_{s}",
            thigh="thigh_{s}",
            shin="calf_{s}",
            foot="foot_{s}",
        ),
        ("l", "r"),
    ),
    "rokoko": (
        dict(
            pelvis="Hips",
            spine=["Spine1", "Spine2", "Spine3", "Spine4"],
            neck=["Neck"],
            head="Head",
            clavicle="{s}Shoulder",
            upperarm="{s}Arm",
            forearm="{s}ForeArm",
            hand="{s}Hand",
            thigh="{s}Thigh",
            shin="{s}Shin",
            foot="{s}Foot",
        ),
        ("Left", "Right"),
    ),
    "perception_neuron": (
        dict(
            pelvis="Hips",
            spine=["Spine", "Spine1", "Spine2", "Spine3"],
            neck=["Neck"],
            head="Head",
            extra=["{s}InHandIndex"],
            **MB,
        ),
        ("Left", "Right"),
    ),
    "rigify": (
        dict(
            pelvis="DEF-spine",
            spine=["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"],
            neck=["DEF-spine.004", "DEF-spine.005"],
            head="DEF-spine.006",
            clavicle="DEF-shoulder.{s}",
            upperarm="DEF-upper_arm.{s}",
            forearm="DEF-forearm.{s}",
            hand="DEF-hand.{s}",
            thigh="DEF-thigh.{s}",
            shin="DEF-shin.{s}",
            foot="DEF-foot.{s}",
            twist="{}.001",
        ),
        ("L", "R"),
    ),
}


def _motion(bvh_kit, rig_name: str, table=None, sides=None):
    spec = humanoid(*(RIGS[rig_name] if table is None else (table, sides)))
    path = bvh_kit.write(f"{rig_name}.bvh", spec, bvh_kit.random_frames(spec, 12, seed=4))
    return read_bvh(path, dtype=torch.float64)


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_each_exporters_rig_is_detected_and_mapped(bvh_kit, rig):
    motion = _motion(bvh_kit, rig)
    assert detect_rig(motion.names) == rig
    seq = retarget(motion, "totalcapture16")
    assert seq.meta["rig"] == rig
    sk, table, sides = seq.skeleton, *RIGS[rig]
    # the left knee is the file's left shin joint, the right wrist its right hand, and so on
    for joint, key, side in (
        ("lkne", "shin", 0),
        ("rwri", "hand", 1),
        ("lsho", "upperarm", 0),
        ("rhip", "thigh", 1),
        ("lank", "foot", 0),
        ("relb", "forearm", 1),
    ):
        source = motion.index(table[key].format(s=sides[side]))
        torch.testing.assert_close(seq.positions[:, sk.index(joint)], motion.positions[:, source])
    torch.testing.assert_close(
        seq.positions[:, sk.index("root")], motion.positions[:, motion.index(table["pelvis"])]
    )
    # shin and forearm are one segment in every rig (thighs and upper arms have twist joints
    # in some, which this random motion bends)
    assert seq.bone_length_std()[list(sk.indices(("lank", "rwri")))].max() < 1e-9


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_matching_by_name_finds_the_same_limbs(bvh_kit, rig):
    motion = _motion(bvh_kit, rig)
    points = match_by_name(motion)
    builtin = {
        p: builtin_joint_map(rig, "totalcapture16")[t]
        for t, p in PRESET_POINTS["totalcapture16"].items()
    }
    for side in "lr":
        for part in ("hip", "kne", "ank", "sho", "elb", "wri"):
            got, want = points[f"{side}{part}"], builtin[f"{side}{part}"]
            assert got.rsplit(":", 1)[-1].lower() == want.lower(), (side, part)


def test_an_unknown_rig_is_matched_by_name_in_any_case_and_separator(bvh_kit):
    table = dict(
        pelvis="BODY_PELVIS",
        spine=["BODY_SPINE_A", "BODY_SPINE_B", "BODY_SPINE_C"],
        neck=["BODY_NECK"],
        head="BODY_HEAD",
        clavicle="{s}_CLAVICLE",
        upperarm="{s}_UPPERARM",
        forearm="{s}_LOWERARM",
        hand="{s}_WRIST",
        thigh="{s}_THIGH",
        shin="{s}_KNEE",
        foot="{s}_ANKLE",
    )
    motion = _motion(bvh_kit, "custom", table, ("L", "R"))
    with pytest.raises(ValueError, match="no built-in rig"):
        detect_rig(motion.names)
    seq = retarget(motion, "totalcapture16")
    assert seq.meta["rig"] == "matched by name"
    m = seq.meta["joint_map"]
    assert m["lkne"] == "L_KNEE" and m["rwri"] == "R_WRIST" and m["root"] == "BODY_PELVIS"
    assert m["neck"] == "BODY_NECK" and m["belly"] == "BODY_SPINE_B"
    assert m["nose"] == ("BODY_HEAD", "BODY_HEAD_end")


def test_an_ambiguous_match_is_refused(bvh_kit):
    table = dict(RIGS["unreal_mannequin"][0], thigh="thigh_{s}", shin="upleg_{s}")  # two "hips"
    motion = _motion(bvh_kit, "ambiguous", table, ("l", "r"))
    with pytest.raises(JointMapError, match=r"lhip: several joints \(thigh_l, upleg_l\)"):
        match_by_name(motion)


@pytest.mark.parametrize(
    "name, parsed",
    [
        ("mixamorig:LeftUpLeg", ("l", "upleg")),
        ("DEF-thigh.L", ("l", "thigh")),
        ("lShldrBend", ("l", "shldrbend")),
        ("upperarm_r", ("r", "upperarm")),
        ("RIGHT-FORE-ARM", ("r", "forearm")),
        ("LHipJoint", ("l", "hipjoint")),
        ("Spine1", (None, "spine1")),
    ],
)
def test_parse_name(name, parsed):
    assert parse_name(name) == parsed


def test_user_toml_map(bvh_kit, tmp_path):
    motion = _motion(bvh_kit, "daz_secondlife")
    points = {p: s for p, s in RIGS_POINTS("daz_secondlife").items()}
    lines = ["# my rig", "[joints]"]
    for p, s in points.items():
        lines.append(f'{p} = "{s}"' if isinstance(s, str) else f'{p} = ["{s[0]}", "{s[1]}"]')
    good = tmp_path / "map.toml"
    good.write_text("\n".join(lines) + "\n")
    mapping = read_joint_map(good)
    seq = retarget(motion, "human36m17", joint_map=mapping)  # semantic points fit any preset
    assert seq.meta["rig"] == "custom" and seq.meta["joint_map"]["LKnee"] == "lShin"
    bad = tmp_path / "bad.toml"
    bad.write_text('[joints]\npelvis = "hip"\nlkne = 3\n')
    with pytest.raises(JointMapError, match=r"bad\.toml:3: lkne = 3"):
        read_joint_map(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[joints]\npelvis = \n")
    with pytest.raises(JointMapError, match=r"broken\.toml:2:[0-9]+: invalid TOML"):
        read_joint_map(broken)
    with pytest.raises(JointMapError, match=r"neither joints of the target"):
        retarget(motion, "totalcapture16", joint_map={"pelvis": "hip", "tail": "hip"})


def RIGS_POINTS(rig: str) -> dict:
    from fusepose.data.retarget import RIG_MAPS

    return RIG_MAPS[rig]
