"""Joint maps of BVH rigs no built-in map covers: matching by name, and a user's TOML map.

:func:`match_by_name` reads each joint name as a side (``Left``/``l``/``_L``/``.R``... in any case,
a namespace like ``mixamorig:`` and a ``DEF-`` prefix ignored) and a segment word (``UpLeg``,
``thigh``, ``Shin``, ``ForeArm``...), finds the limb joints by those words, the pelvis and the neck
base where the left and right limbs meet in the tree (the pelvis: where legs and arms meet), and
the spine halfway between pelvis and neck. It refuses a point two joints claim equally.

:func:`read_joint_map` reads a user's map from TOML: ``target = "source"`` or ``target =
["source_a", "source_b"]`` (their midpoint), at the top level or under ``[joints]``; targets are
a preset's joint names (``root``, ``lkne``...) or the semantic points of
:data:`fusepose.data.retarget.RIG_MAPS` (``pelvis``, ``spine``, ``thorax``, ``nose``,
``headtop``, ``lhip``...), which fit every preset. Errors name the file and line.
"""

from __future__ import annotations

import re
from pathlib import Path

Source = str | tuple[str, str]

#: Segment words of each limb point, best first: a later tier counts only when no joint of that
#: side has a word of an earlier one (a MotionBuilder ``LeftShoulder`` is a clavicle beside
#: ``LeftArm``; elsewhere ``Shoulder`` is the joint itself).
LIMB_WORDS: dict[str, tuple[tuple[str, ...], ...]] = {
    "hip": (("upleg", "upperleg", "uleg", "thigh", "thighbend", "hip"),),
    "kne": (("shin", "calf", "knee", "lowerleg", "lowleg", "lleg"), ("leg",)),
    "ank": (("foot", "ankle"),),
    "sho": (("arm", "upperarm", "uparm", "uarm", "shldr", "shldrbend", "humerus"), ("shoulder",)),
    "elb": (("forearm", "lowerarm", "lowarm", "larm", "elbow", "forearmbend"),),
    "wri": (("hand", "wrist"),),
}
_TIP_WORDS = ("headtop", "headend", "headnub", "top", "end")
_TOKENS = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


class JointMapError(ValueError):
    """A joint map that cannot be read or built (names the file, line or joints)."""


def parse_name(name: str) -> tuple[str | None, str]:
    """``(side, word)`` of a joint name: side ``"l"``, ``"r"`` or None, the word the other
    letters and digits in lower case (``mixamorig:LeftUpLeg`` -> ``("l", "upleg")``,
    ``DEF-thigh.L`` -> ``("l", "thigh")``, ``lShldrBend`` -> ``("l", "shldrbend")``,
    ``upperarm_r`` -> ``("r", "upperarm")``)."""
    bare = name.rsplit(":", 1)[-1]
    bare = re.sub(r"^(DEF|ORG|MCH)[-_.]", "", bare, flags=re.IGNORECASE)
    tokens = _TOKENS.findall(bare)
    side, rest = None, []
    for t in tokens:
        low = t.lower()
        if low in ("l", "left") and side is None:
            side = "l"
        elif low in ("r", "right") and side is None:
            side = "r"
        else:
            rest.append(low)
    return side, "".join(rest)


def _ancestors(parents: tuple[int, ...], k: int) -> list[int]:
    out = [k]
    while parents[out[-1]] >= 0:
        out.append(parents[out[-1]])
    return out


def _meet(parents: tuple[int, ...], a: int, b: int) -> int:
    """The lowest common ancestor of joints ``a`` and ``b``."""
    up = set(_ancestors(parents, a))
    return next(k for k in _ancestors(parents, b) if k in up)


def match_by_name(motion) -> dict[str, Source]:
    """Semantic point -> source joint(s) of ``motion``'s rig (a :class:`BvhMotion`), by name.

    Raises:
        JointMapError: a point no joint claims, or two joints claim equally (the message lists
            them and the fix: ``--bvh-map`` / ``joint_map=``).
    """
    names, parents, ends = motion.names, motion.parents, motion.end_site
    parsed = [parse_name(n) for n in names]
    joints = [k for k in range(len(names)) if not ends[k]]
    out: dict[str, int] = {}
    problems: list[str] = []
    for point, tiers in LIMB_WORDS.items():
        for side in "lr":
            found: list[int] = []
            for words in tiers:
                found = [
                    k for k in joints if parsed[k] == (side, parsed[k][1]) and parsed[k][1] in words
                ]
                if found:
                    break
            if len(found) == 1:
                out[f"{side}{point}"] = found[0]
            else:
                what = (
                    "no joint"
                    if not found
                    else "several joints (" + ", ".join(names[k] for k in found) + ")"
                )
                problems.append(f"{side}{point}: {what}")
    if problems:
        raise JointMapError(_refusal(motion, problems))
    chest = _meet(parents, out["lsho"], out["rsho"])
    pelvis = _meet(parents, _meet(parents, out["lhip"], out["rhip"]), chest)
    necks = [
        k
        for k in joints
        if parsed[k][0] is None and "neck" in parsed[k][1] and chest in _ancestors(parents, k)
    ]
    thorax = min(necks, key=lambda k: (len(_ancestors(parents, k)), k)) if necks else chest
    heads = [
        k
        for k in joints
        if parsed[k][0] is None
        and "head" in parsed[k][1]
        and not any(t in parsed[k][1] for t in _TIP_WORDS)
    ]
    if not heads:  # no joint called head: the end of the unsided chain above the neck base
        k = thorax
        while True:
            up = [c for c in joints if parents[c] == k and parsed[c][0] is None]
            if len(up) != 1:
                break
            k = up[0]
        heads = [k] if k != thorax else []
    if len(heads) != 1:
        what = (
            "no joint"
            if not heads
            else "several joints (" + ", ".join(names[k] for k in heads) + ")"
        )
        raise JointMapError(_refusal(motion, [f"head: {what}"]))
    head = heads[0]
    kids = [k for k in range(len(names)) if parents[k] == head]
    tips = [k for k in kids if any(t in parsed[k][1] for t in _TIP_WORDS)]
    tips = tips or [k for k in kids if ends[k]]
    if len(tips) != 1:
        raise JointMapError(
            _refusal(motion, [f"top of the head: {len(tips)} candidates under {names[head]}"])
        )
    chain = _ancestors(parents, thorax)
    if pelvis not in chain:
        raise JointMapError(
            _refusal(motion, [f"spine: {names[thorax]} is not above {names[pelvis]}"])
        )
    between = chain[1 : chain.index(pelvis)][::-1]  # pelvis -> thorax, both excluded
    points: dict[str, Source] = {p: names[k] for p, k in out.items()}
    points.update(
        pelvis=names[pelvis],
        thorax=names[thorax],
        headtop=names[tips[0]],
        nose=(names[head], names[tips[0]]),
    )
    points["spine"] = (
        names[between[(len(between) - 1) // 2]] if between else (names[pelvis], names[thorax])
    )
    return points


def _refusal(motion, problems: list[str]) -> str:
    return (
        f"{motion.path}: cannot match the rig's joints by name ({'; '.join(problems)}); give "
        f"a joint map (--bvh-map FILE.toml, or joint_map=). Joints: {list(motion.names)}"
    )


def read_joint_map(path: str | Path) -> dict[str, Source]:
    """A user's joint map from a TOML file (see the module docstring).

    Raises:
        JointMapError: unreadable TOML (its line), or an entry that is not a name or a pair of
            names (its line).
    """
    from fusepose.io.errors import FormatError
    from fusepose.io.toml import parse_toml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise JointMapError(f"{path}: cannot read the joint map ({err.strerror})") from None
    try:
        tables, lines = parse_toml(text, path)
    except FormatError as err:
        raise JointMapError(f"not a valid joint map: {err}") from None
    name = "joints" if "joints" in tables else ""
    out: dict[str, Source] = {}
    for key, value in tables[name].items():
        line = lines.get(f"{name}.{key}" if name else key, lines.get(f".{key}", 1))
        if isinstance(value, str) and value:
            out[key] = value
        elif (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, str) and v for v in value)
        ):
            out[key] = (value[0], value[1])
        else:
            raise JointMapError(
                f"{path}:{line}: {key} = {value!r}: expected a joint name or two names (a midpoint)"
            )
    if not out:
        raise JointMapError(f'{path}: the joint map is empty (target = "source joint" lines)')
    return out
