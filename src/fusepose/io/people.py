"""2D detections of several people, per camera and frame, whatever the detector's file format.

:class:`PeopleFrames` is what every reader returns for one camera: the frame numbers, and per
frame a ``(P_t, K, 3)`` tensor of each person's keypoints ``(x, y, confidence)`` in pixels as
detected (distorted). A missing keypoint has confidence 0 (its coordinates may be anything).

- :func:`read_openpose_people`: a folder of OpenPose ``*.json`` (one per frame).
- :func:`fusepose.io.mmpose.read_mmpose`: MMPose/RTMPose JSON.
- :func:`fusepose.io.deeplabcut.read_deeplabcut_csv`: a DeepLabCut CSV.

:func:`frame_number` reads the frame number of a file name (its last number);
:func:`camera_folders` lists a folder's camera sub-folders in their numbers' order
(:func:`last_number`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError, warn_unreadable
from fusepose.io.openpose import read_openpose_files

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


@dataclass
class PeopleFrames:
    """One camera's detections.

    Attributes:
        frames: ``T`` frame numbers, increasing.
        people: per frame ``(P_t, K, 3)`` float64 ``x, y, confidence`` (``P_t`` may be 0).
        keypoints: the ``K`` keypoint names when the file states them, else None.
        source: the file or folder read.
        normalized: ``x, y`` are fractions of the image's width and height, not pixels (YOLO's
            labels): the rig's image size makes them pixels.
    """

    frames: list[int]
    people: list[torch.Tensor]
    keypoints: tuple[str, ...] | None
    source: str
    normalized: bool = False

    @property
    def num_keypoints(self) -> int | None:
        """``K`` (None when nobody was detected in any frame and the file names no keypoint)."""
        for p in self.people:
            if p.shape[0]:
                return p.shape[1]
        return len(self.keypoints) if self.keypoints is not None else None


def frame_number(path: Path, suffixes: tuple[str, ...] = (".json", "_keypoints")) -> int:
    """The last number in a file name (``cam01.0042.json`` -> 42) without its ``suffixes``."""
    stem = path.name
    for s in suffixes:
        stem = stem.removesuffix(s)
    m = _LAST_NUMBER.search(stem)
    if m is None:
        raise FormatError(f"{path}:1: no frame number in the file name")
    return int(m.group(1))


def last_number(name: str) -> int | None:
    """The last number in ``name`` (``cam10_json`` -> 10), None without one."""
    m = _LAST_NUMBER.search(name)
    return int(m.group(1)) if m else None


def number_order(name: str) -> tuple[int, str]:
    """A sort key of names by their last number (``cam2`` before ``cam10``), those without one
    first, then by name."""
    n = last_number(name)
    return (n if n is not None else -1, name)


def camera_folders(folder: Path) -> list[Path]:
    """The sub-folders of ``folder``, by the last number in their names where each has one
    (``cam2_json`` before ``cam10_json``, as Pose2Sim orders them), else by name."""
    subs = sorted(p for p in folder.iterdir() if p.is_dir())
    numbers = [last_number(p.name) for p in subs]
    if subs and all(n is not None for n in numbers):
        return [p for _, p in sorted(zip(numbers, subs, strict=True))]
    return subs


def numbered_files(folder: Path, pattern: str = "*.json") -> dict[int, Path]:
    """``{frame number: file}`` of a folder's files, each number once."""
    if not folder.is_dir():
        raise ValueError(f"keypoints folder {folder} does not exist")
    out: dict[int, Path] = {}
    for p in sorted(folder.glob(pattern)):
        n = frame_number(p)
        if n in out:
            raise FormatError(f"{p}:1: frame {n} also in {out[n].name}")
        out[n] = p
    if not out:
        raise ValueError(f"keypoints folder {folder} holds no {pattern} files")
    return dict(sorted(out.items()))


def read_openpose_people(folder: str | PathLike[str]) -> PeopleFrames:
    """A folder of OpenPose JSON files (one per frame) -> :class:`PeopleFrames`.

    A keypoint with a coordinate exactly 0 is missing (OpenPose's ``(0, 0, 0)``, and ``(0, y, c)``
    seen in the Pose2Sim demo).
    """
    folder = Path(folder)
    files = numbered_files(folder)
    people = []
    read, unreadable = read_openpose_files(list(files.values()))
    warn_unreadable(folder, unreadable)
    for k in read:
        k = k.to(torch.float64)
        if k.numel():
            zero = (k[..., :2] == 0).any(-1)
            k[..., 2] = torch.where(zero, 0.0, k[..., 2])
        people.append(k)
    return PeopleFrames(list(files), people, None, str(folder))
