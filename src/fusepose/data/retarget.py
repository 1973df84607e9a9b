"""Retargeting a BVH rig onto the fusepose skeletons by a joint-name map.

A map sends each target joint to one source joint of the file, or to the midpoint of two (a
``(name_a, name_b)`` tuple), e.g. the head centre between ``Head`` and its End Site. Built-in maps
(:data:`RIG_MAPS`) cover the cgspeed CMU conversions (MotionBuilder- and 3dsMax-friendly), the Meta
FAIR rig, the Xsens MVN segment names, Mixamo (``mixamorig:`` and other namespace prefixes are
ignored), Daz / Second Life (``hip``, ``abdomen``, ``lThigh``...) and Daz Genesis
(``lThighBend``...), the Unreal mannequin (``thigh_l``...), Rokoko, Perception Neuron and Blender
Rigify's deform bones (``DEF-thigh.L``); they are written once per rig in terms of semantic points
and translated to each preset by :data:`PRESET_POINTS`. The rig is auto-detected from the file's
joint names; a rig none of them fits is matched by name (:func:`match_by_name`: left/right markers
and segment words, any case and separator), which refuses an ambiguous match; any other takes a
user map (:func:`read_joint_map` reads one from TOML).

Rotations with twist: a bone ``pa(j) -> j`` is carried by the BVH segment in which both of its
end points are fixed (a point is fixed in its own segment, its parent's, and through zero-length
offsets in those of coincident joints); when there is none (a bone that spans several source
segments, as the spine) the segment that moves the child end relative to its parent is used. With
``R_s(t)`` that segment's world orientation, ``W`` the file-to-world rotation (every segment's
orientation in the file's rest pose, all channels zero), ``r_j`` the rest bone and ``b_j^rest``
the bone in the file's rest pose, ``G_j(t) = R_s(t) W^-1 C_j`` with ``C_j = quat_between(r_j,
b_j^rest)``: the segment's rotation away from the file's rest pose, after the least rotation that
takes fusepose's T-pose bone onto the file's rest bone (the identity for a rig whose rest pose is
fusepose's T-pose; an abduction for the arms-down or leg-splayed rest poses of the CMU rigs). So
``G_j`` is relative to the rest pose whatever the clip's first frame is (a subject turned half a
turn there, an arm twisted), and ``G_j(t) r_j`` follows the bone, carrying the segment's twist:
exactly for a rigid bone, approximately otherwise, where by default the least extra swing puts it
on the bone (``swing_correction``; the residual it removed is kept in
``meta["residual_max_deg"]``). The root's ``G`` is the pelvis orientation: ``C_root`` is the
rotation that best fits the rest bones of its children onto those of the file's rest pose
(Wahba), carried by the root's segment.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import roma
import torch

from fusepose.data.bvh import BvhMotion, read_bvh
from fusepose.data.motion import MotionSequence
from fusepose.data.rig_names import JointMapError, match_by_name
from fusepose.rotations import (
    quat_apply,
    quat_between,
    quat_canonical,
    quat_conj,
    quat_mul,
    rotmat_to_quat,
    vector_angle,
)
from fusepose.skeleton import Skeleton

Source = str | tuple[str, str]

_LIMBS = ("hip", "kne", "ank", "sho", "elb", "wri")
_MB_LIMBS = ("UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand")


def _sided(names: tuple[str, ...], sides: tuple[str, str], pattern: str) -> dict[str, str]:
    """Limb points from a pattern with ``{s}`` for the side marker, ``names`` in _LIMBS' order."""
    return {
        f"{s}{p}": pattern.format(s=side, n=n)
        for s, side in zip("lr", sides, strict=True)
        for p, n in zip(_LIMBS, names, strict=True)
    }


_HEAD = {"nose": ("Head", "Head_end"), "headtop": "Head_end"}

#: Built-in rigs: semantic point -> source joint(s). ``<joint>_end`` names an End Site.
#: ``thorax`` is the base of the neck, fixed in the thorax segment, as Total Capture's ``Neck``
#: (a child of ``Spine3`` beside the clavicles): the cgspeed CMU ``Neck`` / ``lowerneck``, where
#: both clavicles start (their ``Neck1`` / ``Neck`` lie 10 cm up the neck: the shoulder bones
#: hung from there stretched by 6-7 mm std as the head nodded), and ``spine`` halfway up to it,
#: so that every CMU trunk and shoulder bone is one rigid source segment.
RIG_MAPS: dict[str, dict[str, Source]] = {
    "cmu_motionbuilder": {
        "pelvis": "Hips",
        "spine": "Spine",
        "thorax": "Neck",
        **_HEAD,
        **_sided(_MB_LIMBS, ("Left", "Right"), "{s}{n}"),
    },
    "cmu_3dsmax": {
        "pelvis": "Hips",
        "spine": "Chest",
        "thorax": "lowerneck",
        **_HEAD,
        **_sided(
            ("Hip", "Knee", "Ankle", "Shoulder", "Elbow", "Wrist"), ("Left", "Right"), "{s}{n}"
        ),
    },
    "fair": {
        "pelvis": "Hips",
        "spine": "Spine2",
        "thorax": "Neck",
        **_HEAD,
        **_sided(_MB_LIMBS, ("Left", "Right"), "{s}{n}"),
    },
    "xsens_mvn": {
        "pelvis": "Pelvis",
        "spine": "T12",
        "thorax": "Neck",
        **_HEAD,
        **_sided(
            ("UpperLeg", "LowerLeg", "Foot", "UpperArm", "ForeArm", "Hand"),
            ("Left", "Right"),
            "{s}{n}",
        ),
    },
    "mixamo": {  # names as exported, less their "mixamorig:" (or other) namespace
        "pelvis": "Hips",
        "spine": "Spine1",
        "thorax": "Neck",
        "nose": ("Head", "HeadTop_End"),
        "headtop": "HeadTop_End",
        **_sided(_MB_LIMBS, ("Left", "Right"), "{s}{n}"),
    },
    "daz_secondlife": {
        "pelvis": "hip",
        "spine": "abdomen",
        "thorax": "neck",
        "nose": ("head", "head_end"),
        "headtop": "head_end",
        **_sided(("Thigh", "Shin", "Foot", "Shldr", "ForeArm", "Hand"), ("l", "r"), "{s}{n}"),
    },
    "daz_genesis": {
        "pelvis": "hip",
        "spine": "abdomenUpper",
        "thorax": "neckLower",
        "nose": ("head", "head_end"),
        "headtop": "head_end",
        **_sided(
            ("ThighBend", "Shin", "Foot", "ShldrBend", "ForearmBend", "Hand"),
            ("l", "r"),
            "{s}{n}",
        ),
    },
    "unreal_mannequin": {
        "pelvis": "pelvis",
        "spine": "spine_02",
        "thorax": "neck_01",
        "nose": ("head", "head_end"),
        "headtop": "head_end",
        **_sided(("thigh", "calf", "foot", "upperarm", "lowerarm", "hand"), ("l", "r"), "{n}_{s}"),
    },
    "rokoko": {
        "pelvis": "Hips",
        "spine": "Spine2",
        "thorax": "Neck",
        **_HEAD,
        **_sided(("Thigh", "Shin", "Foot", "Arm", "ForeArm", "Hand"), ("Left", "Right"), "{s}{n}"),
    },
    "perception_neuron": {
        "pelvis": "Hips",
        "spine": "Spine1",
        "thorax": "Neck",
        **_HEAD,
        **_sided(_MB_LIMBS, ("Left", "Right"), "{s}{n}"),
    },
    "rigify": {  # the deform bones; a bone's BVH joint sits at its head
        "pelvis": "DEF-spine",
        "spine": "DEF-spine.002",
        "thorax": "DEF-spine.004",
        "nose": ("DEF-spine.006", "DEF-spine.006_end"),
        "headtop": "DEF-spine.006_end",
        **_sided(
            ("thigh", "shin", "foot", "upper_arm", "forearm", "hand"), ("L", "R"), "DEF-{n}.{s}"
        ),
    },
}

#: Joints that tell the built-in rigs apart, beyond those their maps use (the cgspeed
#: MotionBuilder conversion and the FAIR rig share every mapped name).
RIG_SIGNATURES: dict[str, tuple[str, ...]] = {
    "cmu_motionbuilder": ("LHipJoint", "RHipJoint", "Neck1"),
    "cmu_3dsmax": ("LHipJoint", "RHipJoint"),
    "fair": ("Spine3",),
    "rokoko": ("Spine3", "Spine4"),
    "perception_neuron": ("Spine3", "LeftInHandIndex", "RightInHandIndex"),
}

#: Preset joint -> semantic point of :data:`RIG_MAPS`.
PRESET_POINTS: dict[str, dict[str, str]] = {
    "totalcapture16": {
        "root": "pelvis",
        "belly": "spine",
        "neck": "thorax",
        "nose": "nose",
        **{f"{s}{p}": f"{s}{p}" for s in "lr" for p in _LIMBS},
    },
    "human36m17": {
        "Pelvis": "pelvis",
        "Spine": "spine",
        "Thorax": "thorax",
        "Neck/Nose": "nose",
        "Head": "headtop",
        **{
            f"{s.upper()}{n}": f"{s}{p}"
            for s in "lr"
            for p, n in zip(_LIMBS, ("Hip", "Knee", "Ank", "Sho", "Elb", "Wri"), strict=True)
        },
    },
}


def builtin_joint_map(rig: str, target: str) -> dict[str, Source]:
    """The built-in map of ``rig`` (a key of :data:`RIG_MAPS`) onto preset ``target``."""
    if rig not in RIG_MAPS:
        raise ValueError(f"unknown rig {rig!r}; built-in rigs are {sorted(RIG_MAPS)}")
    if target not in PRESET_POINTS:
        raise ValueError(f"no built-in map onto {target!r}; presets are {sorted(PRESET_POINTS)}")
    return {t: RIG_MAPS[rig][p] for t, p in PRESET_POINTS[target].items()}


def _names_of(source: Source) -> tuple[str, ...]:
    return (source,) if isinstance(source, str) else tuple(source)


def bare_name(name: str) -> str:
    """A joint name less its namespace (``mixamorig:Hips`` -> ``hips``), lower case."""
    return name.rsplit(":", 1)[-1].lower()


def detect_rig(names: tuple[str, ...] | list[str]) -> str:
    """The built-in rig all of whose source joints and :data:`RIG_SIGNATURES` are among
    ``names`` (case- and namespace-insensitive); of several, the one with the most signature
    joints (a Perception Neuron rig has every FAIR name, and hand joints besides)."""
    low = {bare_name(n) for n in names}
    found = [
        rig
        for rig, points in RIG_MAPS.items()
        if all(n.lower() in low for s in points.values() for n in _names_of(s))
        and all(n.lower() in low for n in RIG_SIGNATURES.get(rig, ()))
    ]
    if len(found) > 1:
        most = max(len(RIG_SIGNATURES.get(r, ())) for r in found)
        found = [r for r in found if len(RIG_SIGNATURES.get(r, ())) == most]
    if len(found) != 1:
        what = "no built-in rig matches" if not found else f"several rigs match ({found})"
        raise ValueError(
            f"{what} the joints {sorted(names)}; pass joint_map= (target name -> source name "
            f"or (name_a, name_b) for a midpoint), or one of {sorted(RIG_MAPS)}"
        )
    return found[0]


def resolve_sources(mapping: Mapping[str, Source], names: Sequence[str]) -> dict[str, Source]:
    """``mapping`` with every source name replaced by the file's own spelling of it (exact,
    else case-insensitive, else less the namespace: ``Hips`` -> ``mixamorig:Hips``); names
    found nowhere are kept (the retargeting then names them in its error)."""
    exact, low, bare = set(names), {n.lower(): n for n in names}, {}
    for n in names:
        bare.setdefault(bare_name(n), n)

    def one(n: str) -> str:
        return n if n in exact else low.get(n.lower(), bare.get(bare_name(n), n))

    return {
        t: one(v) if isinstance(v, str) else tuple(one(x) for x in v) for t, v in mapping.items()
    }


class _Rig:
    """Which BVH segments hold each point fixed, from the rig's tree and offsets."""

    def __init__(self, motion: BvhMotion) -> None:
        self.motion = motion
        self.depth = motion.skeleton.depths
        n = len(motion.names)
        moving = [any(c.endswith("position") for c in ch) for ch in motion.channels]
        zero = (torch.linalg.vector_norm(motion.offsets.double(), dim=-1) < 1e-3).tolist()
        top = list(range(n))  # the highest joint at the same place (through zero offsets)
        for k in range(n):
            p = motion.parents[k]
            if p >= 0 and zero[k] and not moving[k]:
                top[k] = top[p]
        self.fixed: list[frozenset[int]] = []
        for k in range(n):
            seg = {i for i in range(n) if top[i] == top[k] and not motion.end_site[i]}
            p = motion.parents[top[k]]
            if p >= 0 and not moving[top[k]]:
                seg.add(p)
            self.fixed.append(frozenset(seg))

    def fixed_in(self, source: Source) -> frozenset[int]:
        out = None
        for n in _names_of(source):
            f = self.fixed[self.motion.index(n)]
            out = f if out is None else out & f
        return out or frozenset()

    def carrier(self, parent: Source | None, child: Source) -> int:
        """The segment carrying bone ``parent -> child`` (``parent`` None: the root's own)."""
        child_set = self.fixed_in(child)
        if not child_set:  # midpoint of unrelated joints: the segment of the first
            child_set = self.fixed[self.motion.index(_names_of(child)[0])]
        if parent is not None:
            common = child_set & self.fixed_in(parent)
            if common:
                return max(common, key=lambda s: (self.depth[s], s))
        return min(child_set, key=lambda s: (self.depth[s], s))


SEMANTIC_POINTS = frozenset(p for m in PRESET_POINTS.values() for p in m.values())


def _to_target(
    joint_map: Mapping[str, Source], skeleton: Skeleton, target: str | Skeleton
) -> Mapping[str, Source]:
    """A user map onto the target's joint names: as given, or translated from semantic points
    (``pelvis``, ``thorax``, ``lhip``...) when it names some that are not target joints."""
    names = set(skeleton.names)
    foreign = set(joint_map) - names
    if not foreign or not isinstance(target, str) or target not in PRESET_POINTS:
        return joint_map
    unknown = sorted(foreign - SEMANTIC_POINTS)
    if unknown:
        raise JointMapError(
            f"joint_map names {unknown}: neither joints of the target ({sorted(names)}) nor "
            f"semantic points ({sorted(SEMANTIC_POINTS)})"
        )
    return {t: joint_map[p] for t, p in PRESET_POINTS[target].items() if p in joint_map}


def _gather(motion: BvhMotion, sources: list[Source]) -> torch.Tensor:
    """Positions ``(T, J, 3)`` of each target joint's source (mean of a midpoint's two)."""
    cols = []
    for s in sources:
        idx = [motion.index(n) for n in _names_of(s)]
        cols.append(motion.positions[:, idx].mean(dim=1))
    return torch.stack(cols, dim=1)


def _gather_rest(motion: BvhMotion, sources: list[Source]) -> torch.Tensor:
    """Positions ``(J, 3)`` of each target joint's source in the file's rest pose (world axes)."""
    rest = motion.rest_positions().double()
    return torch.stack([rest[[motion.index(n) for n in _names_of(s)]].mean(0) for s in sources])


def retarget(
    motion: BvhMotion,
    target: str | Skeleton = "totalcapture16",
    joint_map: str | Mapping[str, Source] | None = None,
    name: str | None = None,
    subject: str = "",
    swing_correction: bool = True,
) -> MotionSequence:
    """A BVH motion on a fusepose skeleton, with twist-carrying bone rotations.

    Args:
        motion: from :func:`fusepose.data.read_bvh`.
        target: a preset name (``"totalcapture16"``, ``"human36m17"``) or a :class:`Skeleton`
            with ``rest_directions``.
        joint_map: None (auto-detect a built-in rig, else :func:`match_by_name`), a rig name of
            :data:`RIG_MAPS`, or a dict
            target joint name -> source joint name or a tuple of names (their midpoint or
            centroid; ``"<joint>_end"`` names an End Site), covering every target joint.
        name, subject: the sequence's labels (default name: the file stem).
        swing_correction: follow the carried ``G_j`` by the least rotation that puts ``G_j r_j``
            on the observed bone (the identity for a rigid bone; for the spine and clavicles it
            removes the residual, which ``meta["residual_max_deg"]`` still reports per joint).
            False keeps the plain carried ``G_j`` (its residual shows in
            :meth:`MotionSequence.rotation_residual`).

    Returns:
        :class:`MotionSequence` with positions ``(T, J, 3)`` mm and rotations ``(T, J, 4)``.
    """
    if motion.num_frames == 0:
        raise ValueError(f"{motion.path}: no frames to retarget")
    skeleton = Skeleton.preset(target) if isinstance(target, str) else target
    if joint_map is None or isinstance(joint_map, str):
        if not isinstance(target, str):
            raise ValueError("a custom target skeleton needs an explicit joint_map dict")
        if joint_map is None:
            try:
                rig = detect_rig(motion.names)
            except ValueError as err:
                if not str(err).startswith("no built-in rig"):
                    raise
                rig = "matched by name"
        else:
            rig = joint_map
        if rig == "matched by name":
            points = match_by_name(motion)
            mapping: Mapping[str, Source] = {t: points[p] for t, p in PRESET_POINTS[target].items()}
        else:
            mapping = builtin_joint_map(rig, target)
    else:
        rig, mapping = "custom", _to_target(joint_map, skeleton, target)
    mapping = resolve_sources(mapping, motion.names)
    missing = [n for n in skeleton.names if n not in mapping]
    if missing:
        raise ValueError(f"joint_map has no source for the target joints {missing}")
    sources = [mapping[n] for n in skeleton.names]
    for s in sources:
        for n in _names_of(s):
            motion.index(n)  # raises naming the file and the rig's joints
    positions = _gather(motion, sources).double()
    bone_lengths = skeleton.estimate_bone_lengths(positions)
    rest = skeleton.bone_vectors(skeleton.rest_pose(bone_lengths))
    file_rest = skeleton.bone_vectors(_gather_rest(motion, sources))

    tree = _Rig(motion)
    parents = skeleton.parents
    root = skeleton.root
    carriers = [
        tree.carrier(None if parents[j] < 0 else sources[parents[j]], sources[j])
        for j in range(skeleton.num_joints)
    ]
    c = quat_between(rest, file_rest)  # (J, 4): fusepose's T-pose bone -> the file's rest bone
    kids = list(skeleton.children[root])
    if kids:
        rot = roma.rigid_vectors_registration(rest[kids], file_rest[kids])
        c[root] = rotmat_to_quat(rot)
    else:
        c[root] = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=c.dtype)
    seg = motion.rotations[:, carriers].double()  # (T, J, 4)
    w_inv = quat_conj(motion.world_from_file.double())
    glob = quat_mul(quat_mul(seg, w_inv.expand_as(seg)), c[None].expand_as(seg))
    bones = skeleton.bone_vectors(positions)
    carried = quat_apply(glob, rest.expand_as(bones))
    residual = vector_angle(carried, bones)
    residual[:, root] = 0.0
    if swing_correction:  # the least turn putting G r on the observed bone; twist kept
        fix = quat_between(carried, bones)
        fix[:, root] = c.new_tensor([0.0, 0.0, 0.0, 1.0])
        glob = quat_mul(fix, glob)
    dtype = motion.positions.dtype
    return MotionSequence(
        skeleton=skeleton,
        positions=positions.to(dtype),
        global_rotations=quat_canonical(glob).to(dtype),
        bone_lengths=bone_lengths.to(dtype),
        fps=motion.fps,
        name=Path(motion.path).stem if name is None else name,
        subject=subject,
        meta={
            "source": motion.path,
            "rig": rig,
            "unit": motion.unit,
            "scale_to_mm": motion.scale_to_mm,
            "joint_map": dict(zip(skeleton.names, sources, strict=True)),
            "carriers": dict(zip(skeleton.names, (motion.names[c] for c in carriers), strict=True)),
            "swing_correction": swing_correction,
            "residual_max_deg": dict(
                zip(skeleton.names, torch.rad2deg(residual.amax(0)).tolist(), strict=True)
            ),
        },
    )


def load_bvh(
    path: str | Path,
    target: str | Skeleton = "totalcapture16",
    joint_map: str | Mapping[str, Source] | None = None,
    fps: float | None = None,
    subject: str = "",
    swing_correction: bool = True,
    **read_kwargs,
) -> MotionSequence:
    """:func:`read_bvh` then :func:`retarget`, optionally resampled to ``fps``.

    ``read_kwargs`` go to :func:`read_bvh` (``scale_to_mm``, ``up``, ``forward``, ``height_mm``,
    ``dtype``).
    """
    motion = read_bvh(path, **read_kwargs)
    seq = retarget(motion, target, joint_map, subject=subject, swing_correction=swing_correction)
    return seq if fps is None else seq.resample(fps)
