"""OpenCap camera calibrations (``cameraIntrinsicsExtrinsics.pickle``, one per camera) -> fusepose
cameras (``x_cam = R X + t``, mm).

OpenCap keeps each camera's calibration as a pickled dict of numpy arrays, in a session's
``Videos/Cam<N>/cameraIntrinsicsExtrinsics.pickle``:

- ``intrinsicMat`` ``(3, 3)`` pixels; ``distortion`` ``(1, 5)`` OpenCV's ``k1 k2 p1 p2 k3``;
  ``imageSize`` ``(2, 1)`` the image's **height, then width**;
- ``rotation`` ``(3, 3)`` and ``translation`` ``(3, 1)`` in **mm**: world to camera, as OpenCap's
  own triangulation uses them (``K (R X + t)``); ``rotation_EulerAngles`` (its Rodrigues vector,
  despite the name) is not read.

OpenCap's world is its checkerboard's, and the board stands upright: the world's up is one of the
board's axes, not z. ``fusepose fuse --world-up auto`` turns the world so that the subject
stands along z (:mod:`fusepose.capture.world_up`); without it the subject lies on its side and a
warning says so.

Read from a folder holding ``Cam<N>/cameraIntrinsicsExtrinsics.pickle`` (the session's
``Videos/``), cameras ``Cam0``, ``Cam1``... in their numbers' order, or a folder of
``.pickle`` files (one a camera, as Pose2Sim's ``calib_toml_to_opencap`` writes them: ``cam01``
...). The pickles go through :func:`fusepose.io.safe_pickle.safe_loads` (numpy arrays and plain
containers only): a pickle naming anything else is refused, not run. Facts of the format from
OpenCap's public processing code and Pose2Sim's converters; no file of an OpenCap session was
read here. Errors are :class:`~fusepose.io.errors.FormatError` naming the file and the key.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fusepose.geometry.cameras import Camera, camera_problems, rotation_problem
from fusepose.geometry.distortion import opencv_distortion
from fusepose.io.errors import FormatError
from fusepose.io.people import number_order
from fusepose.io.safe_pickle import safe_loads

__all__ = ["CALIBRATION_NAME", "is_opencap_calibration", "opencap_files", "read_opencap_rig"]

#: The file name of one camera's calibration in an OpenCap session.
CALIBRATION_NAME = "cameraIntrinsicsExtrinsics.pickle"
_KEYS = {"intrinsicMat": (3, 3), "distortion": None, "rotation": (3, 3), "translation": (3,)}


def opencap_files(folder: str | PathLike[str]) -> list[Path]:
    """The cameras' calibration pickles of ``folder`` (module docstring), in camera order; empty
    where it holds none."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    nested = [p / CALIBRATION_NAME for p in folder.iterdir() if (p / CALIBRATION_NAME).is_file()]
    if nested:
        return sorted(nested, key=lambda p: number_order(p.parent.name))
    return sorted(
        (p for p in folder.glob("*.pickle") if p.is_file()), key=lambda p: number_order(p.stem)
    )


def is_opencap_calibration(path: str | PathLike[str]) -> bool:
    """Whether ``path`` is a folder of OpenCap calibration pickles (module docstring)."""
    return bool(opencap_files(path))


def _array(path: Path, data: dict[str, Any], key: str) -> np.ndarray:
    if key not in data:
        raise FormatError(f"{path}: no {key!r} (an OpenCap calibration has {sorted(_KEYS)})")
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"{path}: {key!r} is not an array of numbers") from None
    want = _KEYS.get(key)
    if want is not None and value.size == int(np.prod(want)):
        value = value.reshape(want)
    if want is not None and value.shape != want:
        raise FormatError(f"{path}: {key!r} must be {want}, got {value.shape}")
    if not np.isfinite(value).all():
        raise FormatError(f"{path}: {key!r} holds values that are not finite")
    return value


def _camera(path: Path, name: str, dtype: torch.dtype) -> Camera:
    data = safe_loads(path.read_bytes(), str(path))
    if not isinstance(data, dict):
        raise FormatError(f"{path}: not an OpenCap calibration (a {type(data).__name__}, no dict)")
    K, R = _array(path, data, "intrinsicMat"), _array(path, data, "rotation")
    t, dist = _array(path, data, "translation"), _array(path, data, "distortion").ravel()
    problem = rotation_problem(torch.from_numpy(R))
    if problem is not None:
        raise FormatError(f"{path}: 'rotation' {problem}")
    try:
        coefficients = opencv_distortion(dist.tolist())
    except ValueError as e:
        raise FormatError(f"{path}: 'distortion': {e}") from None
    size = None
    if "imageSize" in data:
        hw = np.asarray(data["imageSize"], dtype=np.float64).ravel()
        if hw.size != 2 or not np.isfinite(hw).all() or (hw < 0).any():
            raise FormatError(f"{path}: 'imageSize' must be (height, width), got {hw.tolist()}")
        if (hw > 0).all():
            size = (round(float(hw[1])), round(float(hw[0])))
    camera = Camera(
        K=torch.tensor(K, dtype=dtype),
        R=torch.tensor(R, dtype=dtype),
        t=torch.tensor(t, dtype=dtype),
        dist=torch.tensor(coefficients, dtype=dtype),
        image_size=size,
        name=name,
    )
    problems = camera_problems(camera)
    if problems:
        raise FormatError(f"{path}: " + "; ".join(problems))
    return camera


def read_opencap_rig(
    folder: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> list[Camera]:
    """The cameras of an OpenCap session's calibration pickles (module docstring), in mm.

    Raises:
        FormatError: no calibration pickle in ``folder``, fewer than two, or one that is not
            OpenCap's (a missing key, a shape, a rotation that is none: file and key named).
        UnsafePickleError: a pickle naming anything but numpy arrays and plain containers.
    """
    folder = Path(folder)
    files = opencap_files(folder)
    if len(files) < 2:
        raise FormatError(
            f"{folder}: {len(files)} OpenCap camera calibration(s) (Cam<N>/{CALIBRATION_NAME} "
            "or <camera>.pickle); a rig needs two or more"
        )
    names = [p.parent.name if p.name == CALIBRATION_NAME else p.stem for p in files]
    return [_camera(p, n, dtype) for p, n in zip(files, names, strict=True)]
