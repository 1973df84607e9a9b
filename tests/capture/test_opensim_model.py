"""The ``.mot`` coordinates checked in OpenSim itself, against a full-body model file.

Needs the ``opensim`` package (``pip install opensim``) and a Rajagopal-type full-body model,
``FUSEPOSE_OPENSIM_MODEL=path/to/model.osim`` (Rajagopal 2015, or Pose2Sim's models, which keep
its coordinates and name the lumbar ones ``L5_S1_*``); skipped otherwise. Random coordinates are
set in OpenSim, the segments' orientations it computes are turned into our bone rotations, and
:func:`fusepose.capture.opensim.opensim_coordinates` has to give the coordinates back: a sign or
axis error shows as twice the angle. ``docs/capture-formats.md`` gives the figures.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import roma
import torch

from fusepose.capture.opensim import COORDINATES, opensim_coordinates
from fusepose.skeleton import Skeleton

osim = pytest.importorskip("opensim", reason="OpenSim's Python package is not installed")
MODEL = os.environ.get("FUSEPOSE_OPENSIM_MODEL")
pytestmark = pytest.mark.skipif(
    not MODEL, reason="FUSEPOSE_OPENSIM_MODEL (a full-body .osim file) is not set"
)

SKEL = Skeleton.preset("totalcapture16")
#: OpenSim's (X forward, Y up, Z right) from ours (x right, y forward, z up): (X, Y, Z) = (y, z, x)
M = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
REST = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
#: our joints whose bone rotation is the body's (the pelvis and torso bones move as one)
BODIES = {
    "pelvis": ("rhip", "lhip", "belly"),
    "torso": ("neck", "lsho", "rsho", "nose"),
    "femur_r": ("rkne",),
    "tibia_r": ("rank",),
    "femur_l": ("lkne",),
    "tibia_l": ("lank",),
    "humerus_r": ("relb",),
    "radius_r": ("rwri",),
    "humerus_l": ("lelb",),
    "radius_l": ("lwri",),
}
#: ranges sampled (deg); the arm's adduction stays above -90 (past it the Z-X-Y angles wrap)
RANGES = {
    "pelvis_tilt": (-30, 30),
    "pelvis_list": (-20, 20),
    "pelvis_rotation": (-40, 40),
    "hip_flexion": (-20, 80),
    "hip_adduction": (-25, 25),
    "hip_rotation": (-30, 30),
    "knee_angle": (0, 100),
    "lumbar_extension": (-25, 25),
    "lumbar_bending": (-20, 20),
    "lumbar_rotation": (-25, 25),
    "arm_flex": (-40, 90),
    "arm_add": (-85, 0),
    "arm_rot": (-40, 40),
    "elbow_flex": (0, 120),
    "pro_sup": (0, 80),
}
#: median |error| allowed (deg): the model's knee, elbow and forearm axes are oblique where our
#: decomposition uses the principal ones (module docstring of fusepose.capture.opensim)
TOLERANCE = {"knee_angle": 2.0, "elbow_flex": 3.0, "pro_sup": 12.0}


def _kind(name: str) -> str:
    """``hip_flexion_r`` -> ``hip_flexion``."""
    return name.removesuffix("_r").removesuffix("_l")


class Model:
    def __init__(self, path: str) -> None:
        self.model = osim.Model(path)
        self.state = self.model.initSystem()
        self.coords = self.model.getCoordinateSet()
        names = {self.coords.get(i).getName() for i in range(self.coords.getSize())}
        self.alias = {n: n for n in COORDINATES}
        if "lumbar_extension" not in names:  # Pose2Sim's models
            self.alias.update(
                lumbar_extension="L5_S1_Flex_Ext",
                lumbar_bending="L5_S1_Lat_Bending",
                lumbar_rotation="L5_S1_axial_rotation",
            )
        missing = [n for n in self.alias.values() if n not in names]
        assert not missing, f"{path} lacks the coordinates {missing}"
        self.rest = self.orientations({"arm_add_r": -90.0, "arm_add_l": -90.0})

    def orientations(self, q: dict[str, float]) -> dict[str, np.ndarray]:
        """Each body's rotation in ground at the coordinates ``q`` (deg, ours' names)."""
        for i in range(self.coords.getSize()):
            self.coords.get(i).setValue(self.state, 0.0, False)
        for name, value in q.items():
            self.coords.get(self.alias[name]).setValue(self.state, math.radians(value), False)
        self.model.realizePosition(self.state)
        out = {}
        for body in BODIES:
            R = self.model.getBodySet().get(body).getTransformInGround(self.state).R()
            out[body] = np.array([[R.get(i, j) for j in range(3)] for i in range(3)])
        return out

    def bone_rotations(self, q: dict[str, float]) -> torch.Tensor:
        """``(1, J, 4)``: our bone rotations relative to the rest T-pose, in our axes."""
        R = self.orientations(q)
        G = torch.zeros(1, SKEL.num_joints, 4, dtype=torch.float64)
        G[..., 3] = 1.0
        for body, joints in BODIES.items():
            rel = torch.from_numpy(M.T @ R[body] @ self.rest[body].T @ M)
            for j in joints:
                G[0, SKEL.index(j)] = roma.rotmat_to_unitquat(rel)
        return G


def test_coordinates_come_back_from_opensim() -> None:
    model = Model(MODEL)
    rng = np.random.default_rng(0)
    angles = [n for n in COORDINATES if n not in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    errors: dict[str, list[float]] = {n: [] for n in angles}
    for _ in range(100):
        q = {n: float(rng.uniform(*RANGES[_kind(n)])) for n in angles}
        G = model.bone_rotations(q)
        names, values = opensim_coordinates(G, torch.zeros(1, 3, dtype=torch.float64), REST, SKEL)
        got = dict(zip(names, values[0].tolist(), strict=True))
        for n in angles:
            errors[n].append(got[n] - q[n])
    medians = {n: float(np.median(np.abs(e))) for n, e in errors.items()}
    print("\nmedian |coordinate error| (deg):", {n: round(v, 2) for n, v in medians.items()})
    for n, m in medians.items():
        assert m < TOLERANCE.get(_kind(n), 0.5), (n, m)
