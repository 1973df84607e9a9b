"""Readers of the two Human3.6M annotation files most users hold, both numpy pickles read through
:mod:`fusepose.io.safe_pickle` (never ``allow_pickle=True`` on a user's file).

- The labels of the learnable-triangulation preprocessing (:func:`read_labels`): an ``np.save``d
  dict with ``subject_names``, ``camera_names``, ``action_names``, ``cameras`` (structured
  ``(n_subjects, n_cameras)``: ``R (3, 3)``, ``t (3, 1)`` mm, ``K (3, 3)``, ``dist (5,)``, with
  ``x_cam = R X + t``) and ``table`` (``subject_idx``, ``action_idx``, ``frame_idx`` 0-based,
  ``keypoints (17, 3)`` world mm, ``bbox_by_camera_tlbr (n_cameras, 4)``, all zero where a view
  is missing). Images: ``processed/<S>/<action>/imageSequence[-undistorted]/<camera>/
  img_%06d.jpg``, numbered ``frame_idx + 1``.
- VideoPose3D's ``data_3d_h36m.npz`` (:func:`read_videopose3d`): ``positions_3d[subject][action]``
  ``(N, 32, 3)`` metres, world; the 17-joint subset :data:`VP3D_SUBSET`.

Both give joints in the ``human36m17`` order. The labels' keypoints are in MPII order; they and
VideoPose3D's subset are mapped by name (:data:`MPII_TO_PRESET`, :data:`VP3D_TO_PRESET`). Both
come from the same joints of the 32-joint Human3.6M skeleton: 0 pelvis, 1-3 right hip/knee/ankle,
6-8 left, 12 (MPII "thorax", the preset's ``Spine``), 13 (MPII "neck", the preset's ``Thorax``),
14 (MPII "nose", the preset's ``Neck/Nose``), 15 (head top, ``Head``), 17-19 left and 25-27
right shoulder/elbow/wrist. Human3.6M's world is z up in mm already: no axis change.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.geometry.cameras import Camera
from fusepose.io.errors import FormatError
from fusepose.io.rigs import camera_from_h36m
from fusepose.io.safe_pickle import load_npy, load_npz
from fusepose.skeleton import Skeleton

__all__ = [
    "MPII_ORDER",
    "MPII_TO_PRESET",
    "VP3D_SUBSET",
    "VP3D_TO_PRESET",
    "H36mLabels",
    "read_labels",
    "read_videopose3d",
    "to_preset_order",
]

#: The 17 keypoints of the learnable-triangulation labels, in their order (MPII style).
MPII_ORDER = (
    "rank",
    "rkne",
    "rhip",
    "lhip",
    "lkne",
    "lank",
    "pelvis",
    "thorax",
    "neck",
    "head_top",
    "rwri",
    "relb",
    "rsho",
    "lsho",
    "lelb",
    "lwri",
    "nose",
)

#: MPII keypoint -> ``human36m17`` joint (see the module docstring for the source joints).
MPII_TO_PRESET = {
    "rank": "RAnk",
    "rkne": "RKnee",
    "rhip": "RHip",
    "lhip": "LHip",
    "lkne": "LKnee",
    "lank": "LAnk",
    "pelvis": "Pelvis",
    "thorax": "Spine",
    "neck": "Thorax",
    "head_top": "Head",
    "rwri": "RWri",
    "relb": "RElb",
    "rsho": "RSho",
    "lsho": "LSho",
    "lelb": "LElb",
    "lwri": "LWri",
    "nose": "Neck/Nose",
}

#: VideoPose3D's 17 of the 32 Human3.6M joints.
VP3D_SUBSET = (0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27)

#: Human3.6M 32-joint index -> ``human36m17`` joint.
VP3D_TO_PRESET = {
    0: "Pelvis",
    1: "RHip",
    2: "RKnee",
    3: "RAnk",
    6: "LHip",
    7: "LKnee",
    8: "LAnk",
    12: "Spine",
    13: "Thorax",
    14: "Neck/Nose",
    15: "Head",
    17: "LSho",
    18: "LElb",
    19: "LWri",
    25: "RSho",
    26: "RElb",
    27: "RWri",
}


def to_preset_order(
    keypoints: np.ndarray, sources: list, mapping: dict, skeleton: Skeleton | None = None
) -> np.ndarray:
    """``(..., len(sources), 3)`` keypoints named ``sources`` -> ``(..., J, 3)`` in the preset's
    order, through ``mapping`` (source name -> preset joint)."""
    skeleton = skeleton or Skeleton.preset("human36m17")
    column = {mapping[s]: i for i, s in enumerate(sources)}
    return keypoints[..., [column[name] for name in skeleton.names], :]


@dataclass
class H36mLabels:
    """The learnable-triangulation labels, joints in ``human36m17`` order.

    Attributes:
        path: the file.
        subjects, cameras_names, actions: the name lists.
        cameras: subject name -> its cameras (in ``camera_names`` order; fusepose world = the
            dataset's, mm).
        subject_idx, action_idx, frame_idx: ``(N,)`` int arrays (``frame_idx`` 0-based).
        keypoints: ``(N, 17, 3)`` world mm.
        boxes: ``(N, n_cameras, 4)`` ``top, left, bottom, right`` pixels (zero: view missing).
    """

    path: Path
    subjects: tuple[str, ...]
    camera_names: tuple[str, ...]
    actions: tuple[str, ...]
    cameras: dict[str, list[Camera]]
    subject_idx: np.ndarray
    action_idx: np.ndarray
    frame_idx: np.ndarray
    keypoints: np.ndarray
    boxes: np.ndarray


def _field(obj, key: str, path: Path):
    try:
        return obj[key]
    except (KeyError, ValueError, IndexError, TypeError):
        raise FormatError(f"{path}: the labels have no field {key!r} (see DATASETS.md)") from None


def read_labels(path: str | PathLike[str]) -> H36mLabels:
    """Read the learnable-triangulation ``.npy`` labels (module docstring).

    Raises:
        FormatError: a field is missing or has the wrong shape; UnsafePickleError: the pickle
        holds anything but numpy data and plain containers.
    """
    path = Path(path)
    data = load_npy(path)
    if not isinstance(data, dict):
        raise FormatError(f"{path}: expected a dict of labels, got {type(data).__name__}")
    subjects = tuple(str(s) for s in _field(data, "subject_names", path))
    cam_names = tuple(str(c) for c in _field(data, "camera_names", path))
    actions = tuple(str(a) for a in _field(data, "action_names", path))
    cams = np.asarray(_field(data, "cameras", path))
    if cams.shape != (len(subjects), len(cam_names)):
        raise FormatError(
            f"{path}[cameras]: shape {cams.shape}, expected "
            f"({len(subjects)}, {len(cam_names)}) (subjects x cameras)"
        )
    cameras = {}
    for i, s in enumerate(subjects):
        try:
            cameras[s] = [camera_from_h36m(cams[i, k], name=c) for k, c in enumerate(cam_names)]
        except ValueError as err:
            raise FormatError(f"{path}[cameras][{s}]: {err}") from None
    table = np.asarray(_field(data, "table", path))
    kp = np.asarray(_field(table, "keypoints", path), dtype=np.float64)
    n = len(table)
    if kp.shape != (n, 17, 3):
        raise FormatError(f"{path}[table][keypoints]: shape {kp.shape}, expected ({n}, 17, 3)")
    boxes = np.asarray(_field(table, "bbox_by_camera_tlbr", path), dtype=np.float64)
    if boxes.shape != (n, len(cam_names), 4):
        raise FormatError(
            f"{path}[table][bbox_by_camera_tlbr]: shape {boxes.shape}, expected "
            f"({n}, {len(cam_names)}, 4)"
        )
    idx = {
        k: np.asarray(_field(table, k, path)).astype(np.int64)
        for k in ("subject_idx", "action_idx", "frame_idx")
    }
    for k, limit in (("subject_idx", len(subjects)), ("action_idx", len(actions))):
        bad = np.nonzero((idx[k] < 0) | (idx[k] >= limit))[0]
        if len(bad):
            raise FormatError(
                f"{path}[table][{k}]: row {int(bad[0])} holds {int(idx[k][bad[0]])}, "
                f"outside 0..{limit - 1}"
            )
    return H36mLabels(
        path=path,
        subjects=subjects,
        camera_names=cam_names,
        actions=actions,
        cameras=cameras,
        subject_idx=idx["subject_idx"],
        action_idx=idx["action_idx"],
        frame_idx=idx["frame_idx"],
        keypoints=to_preset_order(kp, list(MPII_ORDER), MPII_TO_PRESET),
        boxes=boxes,
    )


def read_videopose3d(path: str | PathLike[str]) -> dict[str, dict[str, torch.Tensor]]:
    """Read VideoPose3D's ``data_3d_h36m.npz``: subject -> action -> ``(N, 17, 3)`` mm, world,
    ``human36m17`` order (metres x 1000, the subset :data:`VP3D_SUBSET`)."""
    path = Path(path)
    data = load_npz(path)
    if "positions_3d" not in data or not isinstance(data["positions_3d"], dict):
        raise FormatError(
            f"{path}: expected an array 'positions_3d' holding a dict "
            "subject -> action -> (N, 32, 3)"
        )
    out: dict[str, dict[str, torch.Tensor]] = {}
    for subject, actions in data["positions_3d"].items():
        if not isinstance(actions, dict):
            raise FormatError(f"{path}[positions_3d][{subject}]: expected a dict of actions")
        out[str(subject)] = {}
        for action, pos in actions.items():
            pos = np.asarray(pos, dtype=np.float64)
            if pos.ndim != 3 or pos.shape[1:] != (32, 3):
                raise FormatError(
                    f"{path}[positions_3d][{subject}][{action}]: shape {pos.shape}, "
                    "expected (N, 32, 3)"
                )
            sub = to_preset_order(
                pos[:, list(VP3D_SUBSET)] * 1000.0, list(VP3D_SUBSET), VP3D_TO_PRESET
            )
            out[str(subject)][str(action)] = torch.from_numpy(np.ascontiguousarray(sub))
    return out
