"""A capture given as the folder of the tool that recorded it: the rig and the detections found
inside (``fusepose fuse PROJECT --fps 60``).

- **Pose2Sim**: ``PROJECT/calibration/`` holding one ``.toml`` and ``PROJECT/pose/`` holding one
  folder of OpenPose-format JSON per camera (``cam01_json``...), in name order.
- **EasyMocap**: ``PROJECT/intri.yml`` and ``PROJECT/extri.yml`` and ``PROJECT/annots/`` holding
  one folder per camera (``01``...).

The cameras' order is then checked against the rig's names as for folders given one by one.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from fusepose.io.opencv_yaml import easymocap_pair


def _camera_folders(folder: Path) -> list[Path]:
    subs = sorted(p for p in folder.iterdir() if p.is_dir())
    if not subs:
        raise ValueError(f"{folder} holds no camera folders")
    return subs


def discover_project(folder: str | PathLike[str]) -> tuple[Path, list[Path]] | None:
    """``(rig file or folder, one detection folder per camera)`` of a Pose2Sim or EasyMocap
    project folder (module docstring); None when ``folder`` is neither. A Pose2Sim project with
    several calibration files is a ValueError naming them."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    calibration, pose = folder / "calibration", folder / "pose"
    if calibration.is_dir() and pose.is_dir():
        tomls = sorted(calibration.glob("*.toml"))
        if len(tomls) != 1:
            raise ValueError(
                f"{calibration}: {len(tomls)} calibration .toml files "
                f"({[t.name for t in tomls]}); give the rig file and the keypoint folders"
            )
        return tomls[0], _camera_folders(pose)
    annots = folder / "annots"
    if easymocap_pair(folder) is not None and annots.is_dir():
        return folder, _camera_folders(annots)
    return None
