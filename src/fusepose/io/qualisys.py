"""Qualisys QTM calibrations exported as XML (``*.qca.txt``) -> fusepose cameras
(``x_cam = R X + t``, mm).

The file (one ``<camera>`` per camera, under ``<calibration><cameras>``)::

    <camera active="1" calibrated="true" avg-residual="0.41" serial="26580" model="Miqus Video"
            viewrotation="0" video_resolution="1080p">
      <fov_video left="0" top="0" right="1919" bottom="1087"/>
      <transform x="4263.3" y="2283.8" z="1794.3" r11=".." r12=".." ... r33=".."/>
      <intrinsic focalLengthU=".." focalLengthV=".." centerPointU=".." centerPointV=".." skew="0"
                 radialDistortion1=".." radialDistortion2=".." radialDistortion3=".."
                 tangentalDistortion1=".." tangentalDistortion2=".." sensorMinU=".." .../>
    </camera>

Read as follows (each step a fact of the format, the sources below):

- ``transform`` is the camera's pose in the world: ``x, y, z`` its centre ``C`` in **mm** (the
  format's unit), and the matrix ``Q = [[r11, r12, r13], [r21, r22, r23], [r31, r32, r33]]``
  holds QTM's camera axes in world coordinates as its rows, that camera looking along its -z with
  its y up. OpenCV's camera (x right, y down, z forward) is that frame turned half a turn about x,
  so ``R = diag(1, -1, -1) Q`` and ``t = -R C``. A ``Q`` that is no rotation (``|Q Q^T - I| >
  1e-4`` or a reflection) is an error.
- ``intrinsic``: QTM's pixel quantities are in subpixels, 64 to a pixel: ``fx =
  focalLengthU / 64``, ``fy = focalLengthV / 64``, ``skew / 64``, and the principal point
  ``centerPointU / 64 - left``, ``centerPointV / 64 - top`` (relative to the video field of view
  ``fov_video``, given in sensor pixels). The distortion coefficients act on normalised
  coordinates and carry no pixel unit, so they are read unscaled as OpenCV's ``k1 =
  radialDistortion1``, ``k2 = radialDistortion2``, ``p1 = tangentalDistortion1``, ``p2 =
  tangentalDistortion2``, ``k3 = radialDistortion3`` (absent: 0).
- Image size: ``fov_video``'s ``right - left + 1`` by ``bottom - top + 1`` (unknown without it).
  A ``video_resolution`` such as ``"720p"`` below the sensor's grid (the nominal height, 1080 for
  a 1088-row sensor, of ``fov_video_max``, else ``fov_video``) scales the pixels by
  ``720 / 1080`` about the image's top-left corner (pixel centres ``u' = s (u + 0.5) - 0.5``).
- Cameras kept: the video cameras (``model`` naming video, ``"none"`` as Pose2Sim writes it, or
  no ``model``) that are ``active`` and ``calibrated``, in the file's order, named by ``serial``.
  Marker-only cameras, inactive and uncalibrated ones are left out with one warning naming them;
  none left is an error.
- A file in this layout that counts pixels (a sensor span ``sensorMaxU - sensorMinU`` under 320
  pixels in subpixels: Theia3D's calibration files, whose ``transform`` is world to camera) is
  refused, not misread.

Where this was taken from: the converter of Pose2Sim (``calib_qca_to_toml``, ``read_qca`` and
its inverse ``calib_toml_to_qca``, github.com/perfanalytics/pose2sim) for the layout, the
transform's inversion and the half turn, the /64 and the field of view; its issues #31, #200 and
#212 for the video resolution and portrait cameras; QTM's manual, which counts image quantities
in subpixels ("camera units", CU); the 64 to a pixel from Pose2Sim and from the values of exported
files (``sensorMaxU="81919"`` for a 1280-pixel sensor).

Not verified: Pose2Sim also divides the distortion coefficients by 64; that is read here as a
mistake (a coefficient of normalised coordinates has no subpixel unit, and
exported values such as ``radialDistortion1="-0.127"`` are ordinary lens distortions unscaled,
negligible divided by 64), but no Qualisys document confirms it. Also unverified: the order of the
tangential terms (read as OpenCV's), the video-resolution rule (Pose2Sim divides by 1080 always,
wrong for 1440p sensors), the half-pixel convention of QTM's pixel grid, the skew's unit (0 in
every file seen), and cameras with ``viewrotation`` other than 0 (portrait cameras: read as
exported, with a warning).

Parsed with the standard library's :mod:`xml.etree.ElementTree` (a local calibration file, not
untrusted input: ``defusedxml`` is not needed), fed line by line to know each element's line
(:class:`fusepose.io.xml_lines.LinedXml`).
Errors are :class:`~fusepose.io.errors.FormatError` naming the file, the line, the camera's serial
and the attribute.
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from os import PathLike
from pathlib import Path

import torch

from fusepose.geometry.cameras import Camera, camera_problems, rotation_problem
from fusepose.geometry.distortion import opencv_distortion
from fusepose.io.errors import FormatError
from fusepose.io.xml_lines import LinedXml, root_is

__all__ = ["SUBPIXELS", "is_qualisys_calibration", "read_qualisys_rig"]

#: QTM's subpixels to a pixel (its "camera units").
SUBPIXELS = 64.0
_ROTATION = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
_DIST = ("radialDistortion1", "radialDistortion2", "tangentalDistortion1")
_DIST += ("tangentalDistortion2", "radialDistortion3")
_NOMINAL = (480, 540, 720, 1080, 1200, 1440, 2160)
_RESOLUTION = re.compile(r"\s*(\d+)\s*p\s*$", re.IGNORECASE)


def is_qualisys_calibration(path: str | PathLike[str]) -> bool:
    """Whether ``path`` is a QTM calibration export: named ``*.qca.txt``, or XML whose root is
    ``<calibration>`` (read from its first 4 kB)."""
    path = Path(path)
    return path.name.lower().endswith(".qca.txt") or root_is(path, b"<calibration")


def _is_true(value: str | None) -> bool:
    return value is None or value.strip().lower() not in ("0", "false", "no")


def _child(doc: LinedXml, cam: ET.Element, tag: str, serial: str) -> ET.Element:
    elem = cam.find(tag)
    if elem is None:
        raise FormatError(f"{doc.path}:{doc.line_of[cam]}: camera {serial!r} has no <{tag}>")
    return elem


def _box(doc: LinedXml, cam: ET.Element, tag: str, serial: str) -> tuple[float, ...] | None:
    """``(left, top, right, bottom)`` of a field of view, None when absent."""
    elem = cam.find(tag)
    if elem is None:
        return None
    box = tuple(doc.number(elem, k, serial) for k in ("left", "top", "right", "bottom"))
    if box[2] < box[0] or box[3] < box[1]:
        raise FormatError(
            f"{doc.path}:{doc.line_of[elem]}: camera {serial!r}: <{tag}> is empty: "
            f"left {box[0]:g}, top {box[1]:g}, right {box[2]:g}, bottom {box[3]:g}"
        )
    return box


def _scale(doc: LinedXml, cam: ET.Element, serial: str, fov, fov_max) -> float:
    """The video's pixels per sensor pixel (module docstring): 1 unless ``video_resolution``
    is below the sensor grid's nominal height."""
    value = cam.get("video_resolution")
    if value is None or not value.strip() or value.strip().upper() == "N/A" or fov is None:
        return 1.0
    m = _RESOLUTION.match(value)
    if m is None or int(m.group(1)) <= 0:
        raise FormatError(
            f"{doc.path}:{doc.attr_line(cam, 'video_resolution')}: camera {serial!r}: "
            f"'video_resolution' must read like '1080p', got {value!r}"
        )
    grid = fov_max or fov
    rows = grid[3] - grid[1] + 1
    nominal = next((h for h in _NOMINAL if abs(rows - h) <= 0.02 * h), rows)
    return min(int(m.group(1)) / nominal, 1.0)


def _camera(doc: LinedXml, cam: ET.Element, serial: str, dtype: torch.dtype) -> Camera:
    transform = _child(doc, cam, "transform", serial)
    intrinsic = _child(doc, cam, "intrinsic", serial)
    C = [doc.number(transform, k, serial) for k in ("x", "y", "z")]
    Q = torch.tensor([doc.number(transform, k, serial) for k in _ROTATION], dtype=torch.float64)
    Q = Q.reshape(3, 3)
    problem = rotation_problem(Q)  # the numbers are finite (doc.number)
    if problem is not None:
        raise FormatError(
            f"{doc.path}:{doc.attr_line(transform, 'r11')}: camera {serial!r}: <transform> "
            f"'r11'..'r33' {problem}"
        )
    R = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)) @ Q
    t = -(R @ torch.tensor(C, dtype=torch.float64))
    fov = _box(doc, cam, "fov_video", serial)
    s = _scale(doc, cam, serial, fov, _box(doc, cam, "fov_video_max", serial))
    left, top = (fov[0], fov[1]) if fov is not None else (0.0, 0.0)

    def pixels(name: str, default: float | None = None) -> float:
        return doc.number(intrinsic, name, serial, default) / SUBPIXELS

    _check_subpixels(doc, intrinsic, serial)
    fx, fy, skew = s * pixels("focalLengthU"), s * pixels("focalLengthV"), s * pixels("skew", 0.0)
    # the principal point from the field of view's corner, then scaled about the image's corner
    cx = s * (pixels("centerPointU") - left + 0.5) - 0.5
    cy = s * (pixels("centerPointV") - top + 0.5) - 0.5
    for name, f in (("focalLengthU", fx), ("focalLengthV", fy)):
        if f <= 0:
            raise FormatError(
                f"{doc.path}:{doc.attr_line(intrinsic, name)}: camera {serial!r}: <intrinsic> "
                f"'{name}' must be positive, got {intrinsic.get(name)!r}"
            )
    dist = [doc.number(intrinsic, k, serial, 0.0 if k == _DIST[4] else None) for k in _DIST]
    size = None
    if fov is not None:
        size = (round(s * (fov[2] - fov[0] + 1)), round(s * (fov[3] - fov[1] + 1)))
    out = Camera(
        K=torch.tensor([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dtype),
        R=R.to(dtype),
        t=t.to(dtype),
        dist=torch.tensor(opencv_distortion(dist), dtype=dtype),
        image_size=size,
        name=serial,
    )
    problems = camera_problems(out)
    if problems:
        where = f"{doc.path}:{doc.line_of[cam]}: camera {serial!r}"
        raise FormatError(f"{where}: " + "; ".join(problems))
    return out


#: The narrowest sensor span (``sensorMaxU - sensorMinU``) of a QTM export, in subpixels: 320
#: pixels. Spans below it are pixels, as a Theia3D calibration in QTM's layout gives them.
MIN_SENSOR_SUBPIXELS = 320 * SUBPIXELS


def _check_subpixels(doc: LinedXml, intrinsic: ET.Element, serial: str) -> None:
    """A FormatError where the sensor's span says the file counts pixels, not subpixels."""
    if intrinsic.get("sensorMinU") is None or intrinsic.get("sensorMaxU") is None:
        return
    span = doc.number(intrinsic, "sensorMaxU", serial) - doc.number(intrinsic, "sensorMinU", serial)
    if 0 < span < MIN_SENSOR_SUBPIXELS:
        raise FormatError(
            f"{doc.path}:{doc.attr_line(intrinsic, 'sensorMaxU')}: camera {serial!r}: the sensor "
            f"spans {span:g} units (sensorMinU..sensorMaxU): pixels, not QTM's subpixels (64 a "
            "pixel: a 1280-pixel sensor spans 81919), so this is no QTM export (a Theia3D "
            "calibration? its transform and units differ) and is not read"
        )


def read_qualisys_rig(
    path: str | PathLike[str], dtype: torch.dtype = torch.float64
) -> list[Camera]:
    """The video cameras of a QTM calibration export (module docstring), in mm.

    Raises:
        FormatError: not XML, no ``<calibration>``/``<cameras>``, a missing or malformed
            attribute (file, line, camera serial and attribute named), a transform that is no
            rotation, or no calibrated video camera.
    """
    doc = LinedXml(Path(path), "Qualisys calibration")
    cams_elems = [c for group in doc.root.iter("cameras") for c in group.findall("camera")]
    if doc.root.find(".//calibration") is None and doc.root.tag != "calibration":
        raise FormatError(
            f"{doc.path}:{doc.line_of[doc.root]}: root <{doc.root.tag}> holds no <calibration>: "
            "not a Qualisys calibration (QTM: export the calibration as a .qca.txt)"
        )
    if not cams_elems:
        raise FormatError(f"{doc.path}:{doc.line_of[doc.root]}: no <cameras><camera> element")
    cameras, skipped, turned = [], [], []
    for i, cam in enumerate(cams_elems):
        serial = cam.get("serial") or ""
        if not serial.strip():
            raise FormatError(
                f"{doc.path}:{doc.line_of[cam]}: camera {i + 1} has no 'serial' attribute"
            )
        model = cam.get("model")
        if model is not None and "video" not in model.lower() and model.strip().lower() != "none":
            skipped.append(f"{serial} (model {model!r}: a marker camera, no video)")
        elif not _is_true(cam.get("active")):
            skipped.append(f'{serial} (active="{cam.get("active")}")')
        elif not _is_true(cam.get("calibrated")):
            skipped.append(f'{serial} (calibrated="{cam.get("calibrated")}")')
        else:
            cameras.append(_camera(doc, cam, serial, dtype))
            if (cam.get("viewrotation") or "0").strip() not in ("0", "0.0", ""):
                turned.append(f"{serial} ({cam.get('viewrotation')} deg)")
    if not cameras:
        raise FormatError(f"{doc.path}:1: no calibrated video camera: {'; '.join(skipped)}")
    if skipped:
        warnings.warn(
            f"{doc.path}: {len(skipped)} Qualisys camera(s) left out of the rig: "
            f"{'; '.join(skipped)}; the rig holds {', '.join(c.name for c in cameras)}: give one "
            "detection source per camera of these, in this order",
            stacklevel=2,
        )
    if turned:
        warnings.warn(
            f"{doc.path}: camera(s) {', '.join(turned)} have a viewrotation: read as QTM exported "
            "them (image size, principal point and pose unturned), which fusepose has not "
            "verified for turned cameras; check their reprojection errors",
            stacklevel=2,
        )
    return cameras
