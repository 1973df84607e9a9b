"""Body-location labels of IMU files -> fusepose's bone names: the one table of the readers that
name their sensors by where they are strapped (Xsens MVN's segment labels, APDM's sensor labels).

A label is read without regard to case, spaces, ``_`` and ``-``: a side (``Right``, ``Left``)
then a limb part, or a pelvis label:

- ``UpperArm`` -> ``upper_arm``; ``ForeArm``, ``LowerArm``, ``Wrist`` -> ``forearm`` (a wrist
  sensor sits on the distal forearm and turns with it);
- ``UpperLeg``, ``Thigh`` -> ``thigh``; ``LowerLeg``, ``Shank``, ``Calf`` -> ``calf``;
- ``Pelvis``, ``Lumbar`` (APDM's low-back sensor, over the sacrum) -> ``pelvis`` (``pelvis_imu=``).

So MVN's ``RightForeArm`` is ``right_forearm`` and APDM's ``Right Upper Leg`` ``right_thigh``;
fusepose's own names (``right_upper_arm``, ``left_calf``) read as themselves. The APDM labels in
its published readers are ``Left/Right Foot``, ``Left/Right Lower Leg``, ``Left/Right Upper Leg``,
``Lumbar`` and ``Sternum``; the other spellings are accepted, not seen in an APDM file. Other
labels (MVN's ``T8``, ``RightHand``, ``RightFoot``; APDM's ``Sternum``, ``Left Foot``) are
returned as they are: no bone of fusepose's skeletons (the pipeline names them in a warning).
"""

from __future__ import annotations

import re
from collections.abc import Mapping

#: A label's limb part (lower case, no separators) -> fusepose's bone, after the side.
LIMB_PARTS = {
    "upperarm": "upper_arm",
    "forearm": "forearm",
    "lowerarm": "forearm",
    "wrist": "forearm",
    "upperleg": "thigh",
    "thigh": "thigh",
    "lowerleg": "calf",
    "shank": "calf",
    "calf": "calf",
}
#: Labels (lower case, no separators) of a sensor on the pelvis -> ``pelvis`` (``pelvis_imu=``).
PELVIS_LABELS = frozenset({"pelvis", "lumbar"})
#: Every bone name :func:`bone_of_label` gives (what is not one of these is a label kept as given).
LABEL_BONES = frozenset(
    {f"{side}_{bone}" for side in ("right", "left") for bone in LIMB_PARTS.values()} | {"pelvis"}
)


def bone_of_label(label: str) -> str:
    """A body-location label -> fusepose's bone name (module docstring); other labels as given."""
    key = re.sub(r"[\s_\-]+", "", label).lower()
    if key in PELVIS_LABELS:
        return "pelvis"
    for side in ("right", "left"):
        part = key.removeprefix(side)
        if part != key and part in LIMB_PARTS:
            return f"{side}_{LIMB_PARTS[part]}"
    return label


class LabelsNameNoBones(ValueError):
    """The labels name no bone (``both`` None), or two sensors ``both = (a, b, bone)`` one bone:
    the reader says so of its file and asks for a sensor map."""

    def __init__(self, both: tuple[str, str, str] | None = None) -> None:
        super().__init__("no label names a bone" if both is None else f"two sensors are {both[2]}")
        self.both = both


def bones_of_labels(labels: Mapping[str, str]) -> dict[str, str]:
    """``{sensor: bone}`` of sensors named by their body-location ``labels`` (``{sensor:
    label}``, :func:`bone_of_label`), for a file read without a sensor map.

    Raises:
        LabelsNameNoBones: no label names a bone, or two name the same one.
    """
    names = {s: bone_of_label(label) for s, label in labels.items()}
    if not LABEL_BONES & set(names.values()):
        raise LabelsNameNoBones()
    seen: dict[str, str] = {}
    for s, bone in names.items():
        if bone in seen:
            raise LabelsNameNoBones((seen[bone], s, bone))
        seen[bone] = s
    return names
