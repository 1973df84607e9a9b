"""A capture given as the folder of the tool that recorded it: the rig and the detections found
inside (``fusepose fuse PROJECT --fps 60``).

- **Pose2Sim**: a calibration folder (a name holding ``calib``, as Pose2Sim finds it:
  ``calibration/``, ``Calibration/``) holding one ``.toml`` (or one ``Calib*.toml``, the name
  Pose2Sim looks for, among others), in the project or, for a trial of a
  batch session, in the session folder above it; and the detections as Pose2Sim's triangulation
  takes them: ``pose-associated/`` (after its person association) if there, else ``pose-sync/``
  (after its synchronisation), else ``pose/``, each holding one folder of OpenPose-format JSON
  per camera (those named ``*json*`` where any is, in the order of their last number: ``cam2_json``
  before ``cam10_json``).
- **EasyMocap**: ``PROJECT/intri.yml`` and ``PROJECT/extri.yml`` and ``PROJECT/annots/`` holding
  one folder per camera (``01``...).
- **FreeMoCap**: a recording folder, its calibration TOML (``<name>_camera_calibration.toml``, or
  ``camera_calibration_data.toml`` in older versions) and ``output_data/`` holding one 2D array
  of every camera (``<tracker>_2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy``, in
  ``raw_data/`` or ``<tracker>/raw_data/``; the calibration board's ``charuco_`` array is not a
  person's; :mod:`fusepose.io.freemocap`). Several trackers' arrays are an error naming them.

The cameras' order is then checked against the rig's names as for folders given one by one.

The frame rate a project states is found by :mod:`fusepose.capture.project_rates`.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from fusepose.io.freemocap import ARRAY_SUFFIX
from fusepose.io.opencv_yaml import easymocap_pair
from fusepose.io.people import camera_folders

#: Pose2Sim's detection folders, in the order its triangulation prefers them.
POSE2SIM_POSE_FOLDERS = ("pose-associated", "pose-sync", "pose")


def _camera_folders(folder: Path) -> list[Path]:
    subs = camera_folders(folder)
    if not subs:
        raise ValueError(f"{folder} holds no camera folders")
    named = [p for p in subs if "json" in p.name.lower()]
    return named or subs


def _calibration_folders(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and "calib" in p.name.lower())


def _pose2sim_project(folder: Path) -> tuple[Path, list[Path]] | None:
    poses = [folder / n for n in POSE2SIM_POSE_FOLDERS if (folder / n).is_dir()]
    if not poses:
        return None
    found = _calibration_folders(folder) or _calibration_folders(folder.parent)
    if not found:
        return None
    if len(found) > 1:
        raise ValueError(
            f"{found[0].parent}: {len(found)} calibration folders ({[f.name for f in found]}); "
            "give the rig file and the keypoint folders"
        )
    tomls = sorted(found[0].glob("*.toml"))
    named = [t for t in tomls if t.name.lower().startswith("calib")]  # Pose2Sim's Calib*.toml
    if len(named) == 1:
        tomls = named
    if len(tomls) != 1:
        raise ValueError(
            f"{found[0]}: {len(tomls)} calibration .toml files "
            f"({[t.name for t in tomls]}); give the rig file and the keypoint folders"
        )
    return tomls[0], _camera_folders(poses[0])


def discover_project(folder: str | PathLike[str]) -> tuple[Path, list[Path]] | None:
    """``(rig file or folder, one detection source per camera)`` of a Pose2Sim, EasyMocap or
    FreeMoCap project folder (module docstring; FreeMoCap's one array stands for every camera);
    None when ``folder`` is none of them. A project with several calibration files (or
    FreeMoCap arrays) is a ValueError naming them."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    pose2sim = _pose2sim_project(folder)
    if pose2sim is not None:
        return pose2sim
    annots = folder / "annots"
    if easymocap_pair(folder) is not None and annots.is_dir():
        return folder, _camera_folders(annots)
    if (folder / "output_data").is_dir():
        return _freemocap_recording(folder)
    return None


def _freemocap_recording(folder: Path) -> tuple[Path, list[Path]] | None:
    arrays = sorted(
        p
        for p in (folder / "output_data").rglob(f"*{ARRAY_SUFFIX}")
        if not p.name.lower().startswith("charuco")
    )
    if not arrays:
        return None
    tomls = sorted(folder.glob("*calibration*.toml"))
    where = folder / "output_data"
    if len(arrays) != 1:
        found = [str(p.relative_to(where)) for p in arrays]
        raise ValueError(
            f"{where}: {len(arrays)} trackers' 2D arrays ({found}); give the rig file and one "
            "of them"
        )
    if len(tomls) != 1:
        raise ValueError(
            f"{folder}: {len(tomls)} calibration .toml files ({[t.name for t in tomls]}) beside "
            f"output_data/; give the rig file and {arrays[0]}"
        )
    return tomls[0], arrays
