"""What :func:`fusepose.capture.fuse_capture` returns (:class:`CaptureResult`), and how it saves
itself: the exports as one transaction."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.capture import export
from fusepose.capture.outputs import OUTPUT_FORMATS, rotation_arrays, write_outputs
from fusepose.imu import ImuCalibration
from fusepose.io.c3d import write_c3d
from fusepose.io.folders import folder_transaction, relocate
from fusepose.skeleton import Skeleton

#: What :meth:`CaptureResult.save` can write (``fusepose fuse --exports``).
EXPORT_FORMATS = ("csv", "npz", "json", "trc", "c3d", *OUTPUT_FORMATS)
KINEMATIC_ARRAYS = ("root_recovered", "filled", "root_positions", "local_rotations", "unfiltered")


@dataclass
class CaptureResult:
    """What :func:`fuse_capture` produced (``T`` frames, ``J`` joints, ``K`` IMUs).

    Attributes:
        skeleton: the target skeleton.
        frames: ``(T,)`` frame numbers; ``times`` ``(T,)`` seconds (``frames / fps``).
        triangulated: ``(T, J, 3)`` mm, NaN where not triangulated.
        fused: ``(T, J, 3)`` mm (``method="none"``: the triangulated pose).
        joint_valid: ``(T, J)`` the joint was triangulated; ``valid`` ``(T,)`` all were.
        bone_lengths: ``(J,)`` mm; ``rest_pose`` ``(J, 3)``.
        imu_bones / imu_joints: the IMU sensors used and the joints owning their bones.
        imu_rotations: ``(T, K, 4)`` ``G^imu`` on the camera frames (NaN: no reading), or None.
        replaced: ``(T, K)`` bones the fusion took from the IMU; ``angles`` ``(T, K)`` the IMU to
            vision angles (rad), or None.
        diagnostics: figures worth printing (see :func:`fuse_capture`).
        root_recovered: ``(T,)`` frames whose lost root was put back from the hips or the pelvis
            IMU (:func:`fusepose.capture.gaps.recover_root`); ``filled`` ``(T, J)`` joints not
            triangulated yet in the output (filled over a short gap, a recovered root, or an IMU
            bone under a missing vision bone); both None without a kinematic pass
            (``method="none"`` and no filter).
        root_positions, local_rotations: ``(T, 3)`` mm and ``(T, J, 4)`` the output's kinematic
            state (FK of them on ``rest_pose`` gives ``fused``); ``unfiltered`` ``(T, J, 3)`` the
            output before the temporal filter.
        twist_rotations: ``(T, K, 4)`` the IMU rotations whose twist about each IMU bone the
            exported rotations carry: ``imu_rotations`` through the temporal filter when it ran
            in kinematic space (so the twist is smoothed like the other rotations), else None
            (the readings as they are).
        imu_calibration: the IMU offsets used (found by ``calibration="auto"`` or read), or None.
    """

    skeleton: Skeleton
    method: str
    frames: torch.Tensor
    times: torch.Tensor
    triangulated: torch.Tensor
    fused: torch.Tensor
    joint_valid: torch.Tensor
    valid: torch.Tensor
    bone_lengths: torch.Tensor
    rest_pose: torch.Tensor
    imu_bones: tuple[str, ...] = ()
    imu_joints: tuple[int, ...] = ()
    imu_rotations: torch.Tensor | None = None
    replaced: torch.Tensor | None = None
    angles: torch.Tensor | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)
    root_recovered: torch.Tensor | None = None
    filled: torch.Tensor | None = None
    root_positions: torch.Tensor | None = None
    local_rotations: torch.Tensor | None = None
    unfiltered: torch.Tensor | None = None
    imu_calibration: ImuCalibration | None = None
    twist_rotations: torch.Tensor | None = None

    def save(
        self,
        out_dir: str | PathLike[str],
        formats: Sequence[str] = EXPORT_FORMATS,
        fps: float | None = None,
        stem: str = "capture",
        trc_markers: str | None = None,
        bvh_unit: str = "cm",
    ) -> dict[str, Path]:
        """Write the exports into ``out_dir`` as one set; returns ``{kind: path}``.

        ``csv``: ``<stem>_fused.csv`` and ``<stem>_triangulated.csv``; ``npz``, ``json``: every
        array (joint rotations and angles included) and the diagnostics; ``trc``: the fused pose
        (metres, Pose2Sim axes and numbering, ``trc_markers="pose2sim"`` for its marker names);
        ``c3d``: the fused pose, mm in the world axes, the same markers
        (:func:`fusepose.io.c3d.write_c3d`); ``mot``, ``bvh``, ``html``:
        :func:`fusepose.capture.outputs.write_outputs`. The set is one transaction
        (:func:`fusepose.io.folders.folder_transaction`): written into a staging folder that then
        replaces ``out_dir``'s previous set, so a failure leaves the folder as it was; files of
        the folder that are not exports are kept.
        """
        fps = fps or float(self.diagnostics.get("fps") or 30.0)
        if not math.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be a positive number of frames per second, got {fps}")
        with folder_transaction(out_dir) as stage:
            written = self._write_exports(stage, formats, fps, stem, trc_markers, bvh_unit)
        return relocate(written, stage, out_dir)

    def _write_exports(
        self,
        out: Path,
        formats: Sequence[str],
        fps: float,
        stem: str,
        trc_markers: str | None,
        bvh_unit: str,
    ) -> dict[str, Path]:
        """The files of :meth:`save`, each written atomically into ``out``."""
        names = self.skeleton.names
        arrays = {
            "joint_names": list(names),
            "parents": list(self.skeleton.parents),
            "frames": self.frames,
            "times": self.times,
            "triangulated": self.triangulated,
            "fused": self.fused,
            "joint_valid": self.joint_valid,
            "valid": self.valid,
            "bone_lengths": self.bone_lengths,
            "rest_pose": self.rest_pose,
            "imu_bones": list(self.imu_bones),
            "imu_joints": list(self.imu_joints),
            **rotation_arrays(self),
        }
        for key in ("imu_rotations", "replaced", "angles", *KINEMATIC_ARRAYS):
            if getattr(self, key) is not None:
                arrays[key] = getattr(self, key)
        written: dict[str, Path] = {}
        unknown = set(formats) - set(EXPORT_FORMATS)
        if unknown:
            raise ValueError(
                f"unknown export formats {sorted(unknown)}; choose {', '.join(EXPORT_FORMATS)}"
            )
        if "csv" in formats:
            written["csv"] = export.write_pose_csv(
                out / f"{stem}_fused.csv", self.fused, names, self.frames
            )
            written["csv_triangulated"] = export.write_pose_csv(
                out / f"{stem}_triangulated.csv", self.triangulated, names, self.frames
            )
        if "npz" in formats:
            written["npz"] = export.write_npz(out / f"{stem}.npz", arrays)
        if "json" in formats:
            meta = {
                "skeleton": list(names),
                "method": self.method,
                "units": "mm",
                "diagnostics": self.diagnostics,
            }
            written["json"] = export.write_json(out / f"{stem}.json", {**meta, **arrays})
        if "trc" in formats:
            written["trc"] = export.write_trc(
                out / f"{stem}_fused.trc",
                self.fused,
                names,
                self.frames,
                rate=fps,
                markers=trc_markers,
            )
        if "c3d" in formats:
            keep, labels = export.marker_names(names, trc_markers)
            written["c3d"] = write_c3d(
                out / f"{stem}_fused.c3d", self.fused[:, keep], labels, self.frames, fps
            )
        written.update(self._save_imu_calibration(out, stem))
        written.update(write_outputs(self, out, formats, fps, stem, bvh_unit))
        return written

    def _save_imu_calibration(self, out: Path, stem: str) -> dict[str, Path]:
        """A calibration found from the capture (``"auto"``) is written for reuse as
        ``<stem>_imu_calibration.toml`` (``--imu-calibration`` reads it)."""
        if self.imu_calibration is None or self.diagnostics.get("imu_calibration_source") != "auto":
            return {}
        return {"imu_calibration": self.imu_calibration.write(out / f"{stem}_imu_calibration.toml")}
