"""Finding the Total Capture files under a root, whatever the archives' capitalisation and trees.

The official archives differ in case (``S1`` / ``s1``, ``Acting1`` / ``acting1``) and in whether
each data type has its own tree (``vicon/S1/acting1/...``, ``imu/s1/...``).
:class:`TotalCaptureTree` indexes every file under the root once and finds each by its name,
case-insensitively; a file whose name does not carry the subject (``gt_skel_gbl_pos.txt``,
``acting1_Xsens.sensors``) must lie under a folder named after the subject (and, for the ground
truth, the sequence).
"""

from __future__ import annotations

import os
from os import PathLike
from pathlib import Path

__all__ = ["TotalCaptureTree", "MissingFileError"]


class MissingFileError(FileNotFoundError):
    """A file a sequence needs is not under the root."""


class TotalCaptureTree:
    """An index of the files under a Total Capture root.

    Args:
        root: the folder holding the dataset (any layout of the official archives).
    """

    def __init__(self, root: str | PathLike[str]) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise MissingFileError(f"Total Capture root {self.root} is not a folder")
        self._by_name: dict[str, list[Path]] = {}
        for folder, _, files in os.walk(self.root, followlinks=True):
            for name in files:
                self._by_name.setdefault(name.lower(), []).append(Path(folder) / name)

    def _parts(self, path: Path) -> set[str]:
        return {p.lower() for p in path.relative_to(self.root).parts[:-1]}

    def find(
        self,
        names: list[str],
        subject: int | None = None,
        sequence: str | None = None,
        what: str = "file",
        required: bool = True,
        sequence_folder: bool = True,
    ) -> Path | None:
        """The file named ``names[0]``, else ``names[1]``... (case-insensitive, first name found
        wins), under a folder named after ``subject`` (``s1``, unless the name holds it) and
        ``sequence`` (when ``sequence_folder``).

        Raises:
            MissingFileError: none found (when ``required``), or several of one name.
        """
        hits: list[Path] = []
        for name in names:
            low = name.lower()
            named = subject is not None and (
                low.startswith(f"s{subject}_") or f"_s{subject}_" in low
            )
            for path in self._by_name.get(low, []):
                parts = self._parts(path)
                if subject is not None and not named and f"s{subject}" not in parts:
                    continue
                if sequence_folder and sequence is not None and sequence.lower() not in parts:
                    continue
                hits.append(path)
            if hits:
                break
        hits = sorted(set(hits))
        where = f" of S{subject}" if subject is not None else ""
        where += f" {sequence}" if sequence is not None else ""
        if not hits:
            if not required:
                return None
            folders = " and ".join(
                f"a folder named {x!r}"
                for x in ([f"s{subject}"] if subject is not None else [])
                + ([sequence] if sequence and sequence_folder else [])
            )
            under = f" under {folders}" if folders else ""
            raise MissingFileError(
                f"Total Capture {self.root}: no {what}{where}: looked for "
                f"{' or '.join(repr(n) for n in names)}{under} (any capitalisation); "
                "see DATASETS.md"
            )
        if len(hits) > 1:
            raise MissingFileError(
                f"Total Capture {self.root}: several {what}{where}: "
                + ", ".join(str(h) for h in hits[:4])
            )
        return hits[0]

    # -- the files of one sequence ------------------------------------------------------------

    def gt_positions(self, subject: int, sequence: str) -> Path:
        return self.find(["gt_skel_gbl_pos.txt"], subject, sequence, "ground-truth positions")

    def gt_orientations(self, subject: int, sequence: str) -> Path:
        return self.find(["gt_skel_gbl_ori.txt"], subject, sequence, "ground-truth orientations")

    def imu_ref(self, subject: int, sequence: str) -> Path:
        return self.find(
            [f"s{subject}_{sequence}_calib_imu_ref.txt"],
            subject,
            sequence,
            "IMU reference calibration",
            sequence_folder=False,
        )

    def imu_bone(self, subject: int, sequence: str) -> Path:
        return self.find(
            [f"s{subject}_{sequence}_calib_imu_bone.txt"],
            subject,
            sequence,
            "IMU bone calibration",
            sequence_folder=False,
        )

    def sensors(self, subject: int, sequence: str) -> Path:
        names = [
            f"s{subject}_{sequence}_Xsens.sensors",
            f"{sequence}_Xsens_AuxFields.sensors",
            f"s{subject}_{sequence}_Xsens_AuxFields.sensors",
            f"{sequence}_Xsens.sensors",
        ]
        return self.find(names, subject, sequence, "IMU readings (.sensors)", sequence_folder=False)

    def bvh(self, subject: int, sequence: str, required: bool = True) -> Path | None:
        names = [f"{sequence}_BlenderZXY_YmZ.bvh", f"s{subject}_{sequence}_BlenderZXY_YmZ.bvh"]
        return self.find(
            names, subject, sequence, "BVH (rest bones)", required, sequence_folder=False
        )

    def any_bvh(self, subject: int) -> Path | None:
        """A BVH of the subject, any sequence (they share the subject's rest bones)."""
        hits = sorted(
            p
            for n, ps in self._by_name.items()
            if n.endswith("_blenderzxy_ymz.bvh")
            for p in ps
            if f"s{subject}" in self._parts(p) or n.startswith(f"s{subject}_")
        )
        return hits[0] if hits else None

    def video(self, subject: int, sequence: str, camera: int, required: bool = True) -> Path | None:
        return self.find(
            [f"TC_S{subject}_{sequence}_cam{camera}.mp4"],
            None,
            None,
            f"video of camera {camera} for S{subject} {sequence}",
            required,
        )

    def calibration(self) -> Path:
        return self.find(["calibration.cal"], None, None, "camera calibration")
