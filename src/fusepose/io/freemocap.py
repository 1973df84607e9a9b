"""FreeMoCap's 2D detections (one ``.npy`` for all the cameras) -> one
:class:`~fusepose.io.people.PeopleFrames` per camera, and MediaPipe's BlazePose keypoints.

FreeMoCap stores each tracker's 2D output as one NumPy array,
``output_data/raw_data/<tracker>_2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy`` (or
``output_data/<tracker>/raw_data/...``; ``mediapipe2dData_...`` in early versions): ``(cameras,
frames, points, 2 or 3)`` in pixels of each camera's image, NaN where a point was not detected
(FreeMoCap blanks MediaPipe's body points of visibility under 0.5). A third column is MediaPipe's
depth estimate, not a confidence, and is ignored. The cameras are in the order of the recording's
videos, which is the order of its calibration TOML's ``[cam_0]``, ``[cam_1]``... tables.

MediaPipe Holistic's arrays hold 543 or 553 points (the 33 of BlazePose's body, then 21 per hand
and the face's 468 or 478): only the body's 33 are kept (:data:`BLAZEPOSE_33`), read as the body
layout ``blazepose``. Other trackers' arrays (YOLO's 17 COCO keypoints...) keep every point and
are named by count as any other detection file is.

There is no per-point confidence in the file: a point detected has confidence 1, a NaN one 0.
The array is read memory-mapped, so a long Holistic recording (about 1 GB for 10 minutes of four
cameras) costs only its body part in memory. Written by hand: FreeMoCap's own loaders come with
its whole application.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.io.errors import FormatError
from fusepose.io.people import PeopleFrames

#: MediaPipe Pose's 33 landmarks (BlazePose) in their published order, named OpenPose-style.
BLAZEPOSE_33 = (
    "Nose", "LEyeInner", "LEye", "LEyeOuter", "REyeInner", "REye", "REyeOuter", "LEar", "REar",
    "MouthL", "MouthR", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist",
    "LPinky", "RPinky", "LIndex", "RIndex", "LThumb", "RThumb", "LHip", "RHip", "LKnee", "RKnee",
    "LAnkle", "RAnkle", "LHeel", "RHeel", "LFootIndex", "RFootIndex",
)  # fmt: skip
#: Point counts of MediaPipe Holistic's arrays (body, hands, face with or without the irises),
#: whose first 33 points are the body's.
HOLISTIC_COUNTS = (543, 553)
#: The name ending of FreeMoCap's 2D arrays.
ARRAY_SUFFIX = "2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy"


def is_freemocap_array(path: str | PathLike[str]) -> bool:
    """Whether ``path`` names a FreeMoCap 2D array (by its ``.npy`` suffix)."""
    return Path(path).suffix.lower() == ".npy"


def _load(path: Path) -> np.ndarray:
    try:
        data = np.load(path, mmap_mode="r", allow_pickle=False)
    except FileNotFoundError:
        raise FormatError(f"{path}:1: no such file") from None
    except (OSError, ValueError) as e:  # not an .npy, cut short, or an object array
        raise FormatError(f"{path}:1: not a NumPy .npy array of numbers ({e})") from None
    if not isinstance(data, np.ndarray) or data.ndim != 4 or data.shape[-1] not in (2, 3):
        shape = getattr(data, "shape", None)
        raise FormatError(
            f"{path}:1: a FreeMoCap 2D array has the shape (cameras, frames, points, 2 or 3), "
            f"this one {shape}"
        )
    if data.dtype.kind not in "fiu":
        raise FormatError(f"{path}:1: the array holds {data.dtype}, not pixel coordinates")
    return data


def read_freemocap_npy(path: str | PathLike[str]) -> list[PeopleFrames]:
    """A FreeMoCap 2D array (module docstring) -> one :class:`PeopleFrames` per camera, frames
    ``0..T-1``, one person per frame (none where every point is NaN); ``keypoints`` names the
    BlazePose body of a MediaPipe array (33 points, or Holistic's) and is None otherwise.

    Raises:
        FormatError: naming the file, for what is not an ``(C, T, N, 2|3)`` array of numbers.
    """
    path = Path(path)
    data = _load(path)
    C, T, N, _ = data.shape
    body = N in HOLISTIC_COUNTS or N == len(BLAZEPOSE_33)
    keep = len(BLAZEPOSE_33) if body else N
    names = BLAZEPOSE_33 if body else None
    nobody = torch.zeros(0, keep, 3, dtype=torch.float64)
    out = []
    for c in range(C):
        xy = torch.from_numpy(np.array(data[c, :, :keep, :2], dtype=np.float64))  # (T, K, 2)
        seen = torch.isfinite(xy).all(-1)
        points = torch.cat([xy, seen[..., None].double()], -1)  # x, y, confidence
        anyone = seen.any(-1).tolist()
        people = [points[t : t + 1] if anyone[t] else nobody for t in range(T)]
        out.append(PeopleFrames(list(range(T)), people, names, f"{path} camera {c}"))
    return out
