"""Body-location labels of IMU files (Xsens MVN's, APDM's) onto fusepose's bones: one table."""

from __future__ import annotations

import pytest

from fusepose.capture.sensor_labels import bone_of_label
from fusepose.imu import IMU_SETS


@pytest.mark.parametrize(
    "label, bone",
    [
        ("RightForeArm", "right_forearm"),  # MVN
        ("LeftLowerLeg", "left_calf"),
        ("Pelvis", "pelvis"),
        ("Right Upper Leg", "right_thigh"),  # APDM
        ("Left Lower Leg", "left_calf"),
        ("Lumbar", "pelvis"),
        ("Left Wrist", "left_forearm"),
        ("right upper arm", "right_upper_arm"),
        ("Right-Thigh", "right_thigh"),
        ("left_forearm", "left_forearm"),  # fusepose's own
    ],
)
def test_labels_become_bones(label: str, bone: str) -> None:
    assert bone_of_label(label) == bone


@pytest.mark.parametrize("label", ["RightHand", "T8", "Sternum", "Left Foot", "Head", "Right"])
def test_other_labels_are_kept_as_given(label: str) -> None:
    assert bone_of_label(label) == label


def test_every_bone_of_the_imu_sets_reads_as_itself() -> None:
    bones = {b for s in IMU_SETS.values() for b in s}
    assert {bone_of_label(b) for b in bones} == bones


def test_bones_of_labels_and_what_they_cannot_tell() -> None:
    from fusepose.capture.sensor_labels import LabelsNameNoBones, bones_of_labels

    got = bones_of_labels({"A1": "Right Upper Leg", "B2": "Lumbar", "C3": "Sternum"})
    assert got == {"A1": "right_thigh", "B2": "pelvis", "C3": "Sternum"}
    with pytest.raises(LabelsNameNoBones) as none:
        bones_of_labels({"A1": "Sternum", "B2": "Head"})
    assert none.value.both is None
    with pytest.raises(LabelsNameNoBones) as twice:
        bones_of_labels({"A1": "LeftThigh", "B2": "left_upper_leg"})
    assert twice.value.both == ("A1", "B2", "left_thigh")
