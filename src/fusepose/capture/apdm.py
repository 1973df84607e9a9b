"""APDM Opal recordings (Mobility Lab, Motion Studio): one HDF5 file (``.h5``) holding every
sensor's samples and, where APDM's software computed them, its orientations.

Read: APDM's file format version 5 (root attribute ``FileFormatVersion = 5``)::

    /Sensors/<sensor id>/Time           (N,)   microseconds since the Unix epoch
    /Sensors/<sensor id>/Accelerometer  (N, 3) m/s^2
    /Sensors/<sensor id>/Gyroscope      (N, 3) rad/s (its ``Units`` attribute, when present)
    /Sensors/<sensor id>/Magnetometer   (N, 3) uT (optional)
    /Sensors/<sensor id>/Configuration  attributes ``Label 0`` (where the sensor is worn:
                                        ``Right Upper Leg``, ``Lumbar``), ``Sample Rate`` ...
    /Processed/<sensor id>/Orientation  (N, 4) sensor to APDM's earth frame, scalar first

``Barometer``, ``Temperature``, ``/Annotations`` and the other attributes are not read.

- Orientations: ``/Processed/<id>/Orientation``, ``(w, x, y, z)`` converted to fusepose's
  ``(x, y, z, w)`` (a reading whose norm is more than 10 % off 1 is an error). A sensor without
  one, and every sensor with ``ahrs=True`` (``--imu-ahrs``), gets its orientations from its raw
  samples through x-io's Fusion (:func:`~fusepose.capture.ahrs.fusion_ahrs`: north-west-up, the
  heading from the magnetometer where the file has one). Either frame, APDM's earth or Fusion's,
  is what the calibration's ``q_ref`` absorbs. A row with a NaN value is a missing reading.
- Times: ``Time`` / 1e6 s from the file's earliest sample (:attr:`ApdmRecording.start_unix_s`
  keeps that sample's time); each sensor's must increase. Sensors of one recording share a
  clock; unequal sample times go onto their union
  (:func:`~fusepose.capture.imu_files.stream_of_sensors`).
- Bones: each sensor's ``Label 0`` through the labels table of
  :func:`~fusepose.capture.sensor_labels.bone_of_label` (``Right Upper Leg`` is ``right_thigh``,
  ``Lumbar`` ``pelvis``; ``Sternum``, ``Left Foot`` keep their label, no bone). With a sensor map
  (``--imu-map map.csv``, ``sensor_id,bone`` rows keyed by the group names under ``/Sensors``,
  :func:`~fusepose.capture.xsens_folder.read_sensor_map`) the map's sensors are read instead,
  onto the map's bones, and the labels are not used.

Refused, with an error naming the version: formats 3 and 4 (root attributes ``MonitorLabelList``
and ``CaseIdList``, one group ``/<case id>`` per sensor with ``Calibrated/Accelerometers`` ...)
and every version but 5; a file without ``FileFormatVersion`` but with ``/Sensors`` (a tool that
rewrote the file may drop root attributes) is read as version 5. Errors raise
:class:`~fusepose.io.errors.FormatError` naming the file and the HDF5 path or attribute at fault.

The layout is taken from published readers of these files (their version 5 and version 3/4
branches, and OpenSim's reader of APDM's CSV export, whose orientation columns are scalar first);
no recording of an Opal has been read here. Hand-written over ``h5py`` (an optional dependency:
``pip install 'fusepose[apdm]'``): no maintained package turns the file into orientations per
bone.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fusepose.capture.ahrs import RawImu, fusion_on_complete_rows
from fusepose.capture.imu_files import ImuStream, first_not_unit, stream_of_sensors
from fusepose.capture.sensor_labels import LabelsNameNoBones, bones_of_labels
from fusepose.capture.xsens_folder import mapped_sensors
from fusepose.io.errors import FormatError

#: The file format versions read (root attribute ``FileFormatVersion``).
VERSIONS = (5,)
#: Standard gravity, m/s^2: the accelerometer in g for :class:`~fusepose.capture.ahrs.RawImu`.
GRAVITY = 9.80665
#: Where to write the map's rows when the labels do not say the bones.
_MAP_HINT = "give a sensor map (--imu-map map.csv, imu_map=...: 'sensor_id,bone' rows)"


@dataclass
class ApdmRecording:
    """An APDM recording read (module docstring): the orientation ``stream`` (times in s from the
    earliest sample), the raw samples per stream name (``RawImu`` on the sensor's own times,
    accelerometer in g; None where the file has no accelerometer and gyroscope), the names whose
    orientations came from the AHRS, the sensor id of each name, and the earliest sample's time
    (s since the Unix epoch)."""

    stream: ImuStream
    raw: dict[str, RawImu | None]
    ahrs_bones: tuple[str, ...]
    sensor_ids: dict[str, str]
    start_unix_s: float


def _h5py(path: Path) -> Any:
    try:
        import h5py
    except ImportError:
        raise ModuleNotFoundError(
            f"{path}: reading an APDM .h5 recording needs h5py: pip install 'fusepose[apdm]'"
        ) from None
    return h5py


def _text(value: Any) -> str:
    """An HDF5 string attribute (bytes, str or a one-element array of either) as text."""
    if isinstance(value, np.ndarray):
        value = value.ravel()[0] if value.size == 1 else b""
    if isinstance(value, bytes | np.bytes_):
        value = bytes(value).decode("utf-8", errors="replace")
    return str(value).strip("\x00 \t\r\n")


def _version(f: Any, path: Path) -> int:
    """``FileFormatVersion``, checked (module docstring); a file without it but with a ``/Sensors``
    group is taken as version 5."""
    attrs = f.attrs
    if "FileFormatVersion" not in attrs:
        if "MonitorLabelList" in attrs or "CaseIdList" in attrs:
            raise FormatError(
                f"{path}: root attributes MonitorLabelList/CaseIdList and no FileFormatVersion: "
                "an APDM file of format 3 or 4, not read (only version 5, /Sensors/<id>/...)"
            )
        if "Sensors" not in f:
            raise FormatError(
                f"{path}: no /Sensors group and no FileFormatVersion attribute: not an APDM "
                "recording"
            )
        return 5
    raw = np.asarray(attrs["FileFormatVersion"]).ravel()
    try:
        version = int(raw[0]) if raw.size == 1 else None
    except (TypeError, ValueError):
        version = None
    if version is None:
        raise FormatError(f"{path}: root attribute FileFormatVersion {raw!r} is not a number")
    if version in (3, 4):
        raise FormatError(
            f"{path}: APDM file format version {version} (root attribute FileFormatVersion; one "
            "/<case id>/Calibrated group per sensor, labels in MonitorLabelList) is not read: "
            "only version 5 (/Sensors/<id>/...) is"
        )
    if version not in VERSIONS:
        raise FormatError(
            f"{path}: APDM file format version {version} (root attribute FileFormatVersion) is "
            f"not read: only version {', '.join(map(str, VERSIONS))} is"
        )
    return version


def _array(f: Any, h5path: str, path: Path, width: int | None) -> np.ndarray | None:
    """Dataset ``h5path`` as float64 ``(N,)`` (``width`` None) or ``(N, width)``; None if absent."""
    node = f.get(h5path)
    if node is None:
        return None
    shape = getattr(node, "shape", None)
    ok = shape is not None and (
        (width is None and (len(shape) == 1 or len(shape) == 2 and shape[1] == 1))
        or (width is not None and len(shape) == 2 and shape[1] == width)
    )
    if not ok:
        want = "(N,)" if width is None else f"(N, {width})"
        got = "a group" if shape is None else str(tuple(shape))
        raise FormatError(f"{path}: /{h5path}: expected a dataset of shape {want}, got {got}")
    try:
        return np.asarray(node[()], dtype=np.float64).reshape(shape[0], -1 if width else 1)
    except (TypeError, ValueError) as e:
        raise FormatError(f"{path}: /{h5path}: not numbers ({e})") from None


def _times_us(f: Any, sid: str, path: Path) -> np.ndarray:
    """``(N,)`` the sensor's ``Time`` in microseconds (int64 where the file stores integers:
    exact, whatever the epoch), checked to increase."""
    h5path = f"Sensors/{sid}/Time"
    if f.get(h5path) is None:
        raise FormatError(f"{path}: /{h5path}: no such dataset")
    t = _array(f, h5path, path, None)[:, 0]
    if np.issubdtype(f[h5path].dtype, np.integer):
        t = np.asarray(f[h5path][()]).reshape(-1).astype(np.int64)
    if t.size < 2:
        raise FormatError(f"{path}: /{h5path}: fewer than two samples")
    bad = ~np.isfinite(t.astype(np.float64))
    if bad.any():
        k = int(bad.nonzero()[0][0])
        raise FormatError(f"{path}: /{h5path}: sample {k} is not a number ({t[k]})")
    step = np.diff(t)
    if (step <= 0).any():
        k = int((step <= 0).nonzero()[0][0]) + 1
        raise FormatError(
            f"{path}: /{h5path} does not increase at sample {k} ({t[k - 1]} -> {t[k]} us)"
        )
    return t


def _label(f: Any, sid: str, path: Path) -> str:
    config = f.get(f"Sensors/{sid}/Configuration")
    where = f"/Sensors/{sid}/Configuration"
    if config is None:
        raise FormatError(
            f"{path}: {where}: no such group, so no 'Label 0' (where the sensor is worn): "
            f"{_MAP_HINT}"
        )
    label = _text(config.attrs["Label 0"]) if "Label 0" in config.attrs else ""
    if not label:
        raise FormatError(
            f"{path}: {where}: no 'Label 0' attribute (where the sensor is worn): {_MAP_HINT}"
        )
    return label


def _names(f: Any, ids: list[str], path: Path, sensor_map: Path | None) -> dict[str, str]:
    """``{sensor id: stream name}``: the map's, else the labels' (module docstring)."""
    if sensor_map is not None:
        return mapped_sensors(sensor_map, ids, path, "sensor")
    labels = {s: _label(f, s, path) for s in ids}
    try:
        return bones_of_labels(labels)
    except LabelsNameNoBones as e:
        if e.both is None:
            said = ", ".join(f"/Sensors/{s}: {labels[s]!r}" for s in ids)
            raise FormatError(
                f"{path}: no sensor's 'Label 0' (its Configuration's attribute) names a bone "
                f"({said}): {_MAP_HINT}"
            ) from None
        a, b, bone = e.both
        raise FormatError(
            f"{path}: /Sensors/{a} and /Sensors/{b} are both {bone!r} ('Label 0' "
            f"{labels[a]!r} and {labels[b]!r}): {_MAP_HINT}"
        ) from None


def _orientation(f: Any, sid: str, path: Path, n: int) -> np.ndarray | None:
    """``(N, 4)`` xyzw of ``/Processed/<id>/Orientation`` (NaN rows: missing), or None."""
    h5path = f"Processed/{sid}/Orientation"
    q = _array(f, h5path, path, 4)
    if q is None:
        return None
    if len(q) != n:
        raise FormatError(
            f"{path}: /{h5path} has {len(q)} samples, /Sensors/{sid}/Time {n}: one "
            "orientation per sample expected"
        )
    q = np.where(np.isfinite(q).all(-1, keepdims=True), q, np.nan)
    norm = np.linalg.norm(q, axis=-1)
    k = first_not_unit(torch.from_numpy(norm))
    if k is not None:
        raise FormatError(
            f"{path}: /{h5path}: sample {k} has norm {norm[k]:.3g}, not a unit quaternion"
        )
    return (q / norm[:, None])[:, [1, 2, 3, 0]]  # scalar first -> xyzw


def _raw(f: Any, sid: str, path: Path, n: int) -> dict[str, np.ndarray] | None:
    """The sensor's ``gyro`` rad/s, ``acc`` m/s^2 and ``mag`` (or None) ``(N, 3)``; None without
    an accelerometer and a gyroscope."""
    out = {}
    for key, name in (("gyro", "Gyroscope"), ("acc", "Accelerometer"), ("mag", "Magnetometer")):
        h5path = f"Sensors/{sid}/{name}"
        x = _array(f, h5path, path, 3)
        if x is not None and len(x) != n:
            raise FormatError(
                f"{path}: /{h5path} has {len(x)} samples, /Sensors/{sid}/Time {n}: one per "
                "sample expected"
            )
        out[key] = x
    if out["gyro"] is None or out["acc"] is None:
        return None
    units = f[f"Sensors/{sid}/Gyroscope"].attrs.get("Units")
    unit = _text(units).lower().replace(" ", "") if units is not None else "rad/s"
    if unit in ("deg/s", "degrees/s", "dps"):
        out["gyro"] = np.radians(out["gyro"])
    elif unit not in ("rad/s", "radians/s"):
        raise FormatError(
            f"{path}: /Sensors/{sid}/Gyroscope: attribute Units {_text(units)!r}: expected "
            "rad/s (or deg/s)"
        )
    return out


def _ahrs(times: torch.Tensor, raw: dict[str, np.ndarray], path: Path, sid: str) -> torch.Tensor:
    """``(N, 4)`` xyzw from the raw samples through Fusion; rows with a NaN value stay NaN."""
    return fusion_on_complete_rows(
        raw["gyro"], raw["acc"], times, raw["mag"], f"{path}: /Sensors/{sid}"
    )


def read_apdm(
    path: str | PathLike[str],
    sensor_map: str | PathLike[str] | None = None,
    ahrs: bool = False,
    dtype: torch.dtype = torch.float64,
) -> ApdmRecording:
    """Read an APDM ``.h5`` recording (module docstring).

    Args:
        path: the file.
        sensor_map: an optional ``sensor_id,bone`` map (``--imu-map``): the sensors to read and
            their bones, instead of the ``Label 0`` labels.
        ahrs: compute every sensor's orientations from its raw samples (``--imu-ahrs``), even
            where the file holds APDM's.
        dtype: of the stream's times and quaternions.

    Raises:
        ModuleNotFoundError: without h5py (``pip install 'fusepose[apdm]'``).
        FormatError: naming the file and the HDF5 path or attribute at fault.
    """
    path = Path(path)
    h5py = _h5py(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise FormatError(f"{path}: not an HDF5 file ({e})") from None
    with f:
        _version(f, path)
        sensors = f.get("Sensors")
        if sensors is None or not isinstance(sensors, h5py.Group):
            raise FormatError(
                f"{path}: /Sensors: no such group (version 5 keeps the sensors there)"
            )
        ids = sorted(k for k in sensors.keys() if isinstance(sensors[k], h5py.Group))
        if not ids:
            raise FormatError(f"{path}: /Sensors: no sensor groups")
        names = _names(f, ids, path, None if sensor_map is None else Path(sensor_map))
        times_us = {sid: _times_us(f, sid, path) for sid in names}
        start = min(t[0] for t in times_us.values())
        times, quats, raws, computed = [], [], {}, []
        for sid, name in names.items():
            t = torch.from_numpy(np.asarray(times_us[sid] - start, dtype=np.float64) * 1e-6)
            n = len(t)
            raw = _raw(f, sid, path, n)
            q = None if ahrs else _orientation(f, sid, path, n)
            if q is None:
                if raw is None:
                    raise FormatError(
                        f"{path}: /Sensors/{sid}: no Accelerometer and Gyroscope to compute "
                        "orientations from"
                        + ("" if ahrs else f", and no /Processed/{sid}/Orientation")
                    )
                q_t = _ahrs(t, raw, path, sid)
                computed.append(name)
            else:
                q_t = torch.from_numpy(q)
            times.append(t)
            quats.append(q_t)
            raws[name] = (
                None
                if raw is None
                else RawImu(
                    t.to(dtype),
                    torch.from_numpy(raw["gyro"]).to(dtype),
                    torch.from_numpy(raw["acc"] / GRAVITY).to(dtype),
                    None if raw["mag"] is None else torch.from_numpy(raw["mag"]).to(dtype),
                )
            )
    stream = stream_of_sensors(tuple(names.values()), times, quats, dtype)
    return ApdmRecording(
        stream,
        raws,
        tuple(computed),
        {name: sid for sid, name in names.items()},
        float(start) / 1e6,
    )
