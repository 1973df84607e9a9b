"""Vicon calibrations (``.xcp``, Nexus and Shōgun) -> fusepose cameras (``x_cam = R X + t``, mm).

The file (one ``<Camera>`` per camera under ``<Cameras>``)::

    <Cameras VERSION="1.0">
      <Camera DEVICEID="2107346" DISPLAY_TYPE="VideoInputDevice:Vue" ISDV="1" USERID="9"
              PIXEL_ASPECT_RATIO="1" SENSOR_SIZE="1920 1080" SKEW="0" ...>
        <KeyFrames>
          <KeyFrame FOCAL_LENGTH="1523.4" PRINCIPAL_POINT="962.1 538.7" ORIENTATION="qx qy qz qw"
                    POSITION="x y z" VICON_RADIAL2="Vicon3Parameter cx cy w0 w1 w2" .../>
        </KeyFrames>
      </Camera>
    </Cameras>

Read as follows (each step a fact of the format, from the public readers named below):

- ``ORIENTATION`` is a unit quaternion, scalar last, whose rotation matrix is the world-to-camera
  ``R``; ``POSITION`` the camera's centre ``C`` in mm, so ``t = -R C``. A quaternion whose norm
  is not 1 (by more than 1e-3) is an error; it is normalised otherwise.
- ``K = [[f, skew, u0], [0, f / a, v0], [0, 0, 1]]``: ``FOCAL_LENGTH`` ``f`` in pixels, the
  ``PRINCIPAL_POINT`` ``(u0, v0)``, the camera's ``PIXEL_ASPECT_RATIO`` ``a`` (1 if absent) and
  ``SKEW`` (0 if absent). Image size: ``SENSOR_SIZE``.
- ``VICON_RADIAL2`` (model name ``Vicon3Parameter``, then ``cx cy w0 w1 w2``) maps a *distorted*
  pixel ``p`` to the undistorted one about the distortion centre ``c``, which is not the principal
  point: ``d = (p - c) * (1, a)``, ``s = 1 + w0 r^2 + w1 r^4 + w2 r^6`` of ``r = |d|`` (pixels),
  ``p_u = c + s d * (1, 1 / a)``. Pinhole projection gives ``p_u``.
- Cameras kept: the video cameras (``ISDV="1"`` or a ``DISPLAY_TYPE`` of ``VideoInputDevice``;
  a camera that states neither is kept), in the file's order, named by ``DEVICEID`` (Nexus names
  their videos ``<trial>.<DEVICEID>...avi``). Optical marker cameras are left out with a warning
  naming them; none left is an error. A camera with several ``<KeyFrame>`` (a moving camera)
  keeps its first, with a warning.

Vicon's lens model is not OpenCV's (the other direction, and about its own centre), and fusepose's
cameras are OpenCV cameras: each camera gets the OpenCV coefficients that reproduce Vicon's
mapping over its sensor, fitted on a 33 x 19 grid of pixels (5 coefficients by linear least
squares, or where those are more than 0.01 px off, the 12 of OpenCV's rational and thin-prism
model by Levenberg-Marquardt from them). :func:`vicon_lens` returns the fit and its largest error
in pixels; a camera fitted worse than :data:`MAX_FIT_PX` is reported in a warning naming it and
the error. On lenses moving pixels 37-92 px at the corners of a 1920 x 1080 sensor, their centre
8-26 px from the principal point, the fit is within 0.004-0.22 px of Vicon's formula, projection
and undistortion through the fitted camera within 0.005-0.26 px (``pytest -s
tests/io/test_vicon.py -k fitted``); the further the centre from the principal point, the worse
(a radial lens about another centre is no OpenCV lens).

Where this was taken from: the public readers of ``.xcp`` files of Pose2Sim
(``calib_vicon_fun``, github.com/perfanalytics/pose2sim: attributes, ``DEVICEID``, the aspect
ratio, ``VICON_RADIAL2``'s fields) and of two research groups' projection scripts (the
quaternion's order and direction and ``POSITION`` as the centre, used to draw Vicon markers on
Vicon video; the distortion's direction and centre, "formula provided by Vicon"). Not verified
against a Vicon system here: a pixel aspect ratio other than 1, the older ``VICON_RADIAL``
attribute (refused, naming it), and videos recorded at another resolution than the sensor's
(scale the detections, or the rig, yourself).

Parsed by :class:`fusepose.io.xml_lines.LinedXml`; errors are
:class:`~fusepose.io.errors.FormatError` naming the file, the line, the camera and the attribute.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.geometry.cameras import Camera, camera_problems
from fusepose.geometry.distortion import distort_normalized, opencv_distortion
from fusepose.io.errors import FormatError
from fusepose.io.xml_lines import LinedXml, root_is
from fusepose.rotations import quat_to_rotmat

__all__ = ["MAX_FIT_PX", "is_vicon_calibration", "read_vicon_rig", "vicon_lens"]

#: A fitted lens further than this from Vicon's (pixels, at worst over the sensor) is reported.
MAX_FIT_PX = 0.1
_ENOUGH_PX = 0.01  # the 5-coefficient fit is kept within this
_GRID = (33, 19)
#: The most evaluations of the 12-coefficient fit (35-72 on the lenses tested; a lens no OpenCV
#: model follows can run to thousands, seconds each camera, for nothing better).
_MAX_FITS = 300


def is_vicon_calibration(path: str | PathLike[str]) -> bool:
    """Whether ``path`` is a Vicon calibration: named ``*.xcp``, or XML whose root is
    ``<Cameras>`` (read from its first 4 kB)."""
    path = Path(path)
    return path.suffix.lower() == ".xcp" or root_is(path, b"<Cameras")


def _vicon_undistort(p: np.ndarray, centre, w, aspect: float) -> np.ndarray:
    """``(N, 2)`` distorted pixels -> undistorted ones by Vicon's model (module docstring)."""
    scale = np.array([1.0, aspect])
    d = (p - centre) * scale
    r2 = (d**2).sum(-1, keepdims=True)
    s = 1.0 + w[0] * r2 + w[1] * r2**2 + w[2] * r2**3
    return centre + s * d / scale


def vicon_lens(
    K: np.ndarray,
    size: tuple[int, int],
    centre: tuple[float, float],
    w: tuple[float, float, float],
    aspect: float = 1.0,
) -> tuple[list[float], float]:
    """OpenCV coefficients reproducing Vicon's lens (module docstring) and their largest error.

    Args:
        K: ``(3, 3)`` the camera's intrinsics.
        size: ``(width, height)`` pixels: the sensor the fit covers.
        centre, w: ``VICON_RADIAL2``'s distortion centre (pixels) and ``w0, w1, w2``.
        aspect: the pixel aspect ratio.

    Returns:
        ``(dist, error_px)``: 5 or 12 coefficients, and the largest distance in pixels between
        where they and Vicon's model put a pixel of the grid.
    """
    if not any(w):
        return [0.0] * 5, 0.0
    u, v = np.meshgrid(np.linspace(0, size[0] - 1, _GRID[0]), np.linspace(0, size[1] - 1, _GRID[1]))
    p_d = np.stack([u.ravel(), v.ravel()], -1)
    p_u = _vicon_undistort(p_d, np.asarray(centre, dtype=float), w, aspect)
    Kinv = np.linalg.inv(K)
    x_u = (p_u @ Kinv[:2, :2].T) + Kinv[:2, 2]
    x_d = (p_d @ Kinv[:2, :2].T) + Kinv[:2, 2]
    f = np.array([K[0, 0], K[1, 1]])

    def pixel_errors(coefficients: np.ndarray) -> np.ndarray:
        xn = torch.from_numpy(x_u)
        got = distort_normalized(xn, torch.from_numpy(coefficients)).numpy()
        return ((got - x_d) * f).ravel()

    x, y = x_u[:, 0], x_u[:, 1]
    r2 = x * x + y * y  # OpenCV's Brown model is linear in k1, k2, p1, p2, k3
    A = np.concatenate(
        [
            np.stack([x * r2, x * r2**2, 2 * x * y, r2 + 2 * x * x, x * r2**3], -1),
            np.stack([y * r2, y * r2**2, r2 + 2 * y * y, 2 * x * y, y * r2**3], -1),
        ]
    )
    b = np.concatenate([x_d[:, 0] - x, x_d[:, 1] - y])
    in_pixels = np.repeat(f, len(x))  # the x rows by fx, the y rows by fy
    five = np.linalg.lstsq(A * in_pixels[:, None], b * in_pixels, rcond=None)[0]

    def worst(coefficients: np.ndarray) -> float:
        return float(np.hypot(*pixel_errors(coefficients).reshape(2, -1)).max())

    if worst(five) <= _ENOUGH_PX:
        return five.tolist(), worst(five)
    from scipy.optimize import least_squares

    start = np.concatenate([five, np.zeros(7)])
    fit = least_squares(
        pixel_errors, start, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=_MAX_FITS
    )
    best = fit.x if worst(fit.x) < worst(start) else start
    return best.tolist(), worst(best)


def _lens_problem(size, centre, w, aspect: float) -> str | None:
    """Why Vicon's lens cannot be a camera's over the sensor (None if it can): the ideal radius
    ``s(r) r`` must grow with the distorted radius ``r`` out to the sensor's farthest corner
    (else two pixels see one ray) and stay finite."""
    corners = np.array([[0.0, 0.0], [size[0], 0.0], [0.0, size[1]], [size[0], size[1]]])
    with np.errstate(all="ignore"):
        far = np.abs((corners - np.asarray(centre)) * [1.0, aspect]).max(0)
        r = np.linspace(0.0, float(np.hypot(*far)), 512)
        ideal = r * (1.0 + w[0] * r**2 + w[1] * r**4 + w[2] * r**6)
        folds = not np.isfinite(ideal).all() or bool((np.diff(ideal) <= 0).any())
    if folds:
        return (
            f"(w0 w1 w2 = {w[0]:g} {w[1]:g} {w[2]:g}) folds or overflows within the sensor: "
            "no lens distorts so"
        )
    return None


def _numbers(doc: LinedXml, elem: ET.Element, name: str, camera: str, count: int) -> list[float]:
    value = elem.get(name)
    where = doc.where(elem, name, camera)
    if value is None:
        raise FormatError(f"{where} has no '{name}'")
    try:
        numbers = [float(v) for v in value.split()]
    except ValueError:
        raise FormatError(f"{where} '{name}' must be {count} numbers, got {value!r}") from None
    if len(numbers) != count or not np.isfinite(numbers).all():
        raise FormatError(f"{where} '{name}' must be {count} finite numbers, got {value!r}")
    return numbers


def _distortion(doc: LinedXml, key: ET.Element, camera: str) -> tuple[list[float], list[float]]:
    """``(centre, w)`` of ``VICON_RADIAL2`` (none: no distortion)."""
    value = key.get("VICON_RADIAL2")
    if value is None:
        if key.get("VICON_RADIAL") is not None:
            raise FormatError(
                f"{doc.where(key, 'VICON_RADIAL', camera)} has 'VICON_RADIAL' (Vicon's older "
                "lens model), which fusepose does not read: recalibrate or export the "
                "calibration from a current Nexus/Shogun (VICON_RADIAL2)"
            )
        return [0.0, 0.0], [0.0, 0.0, 0.0]
    parts = value.split()
    where = doc.where(key, "VICON_RADIAL2", camera)
    if not parts or not parts[0].lower().startswith("vicon3parameter"):
        raise FormatError(
            f"{where} 'VICON_RADIAL2' names the lens model {parts[0] if parts else ''!r}; "
            "fusepose reads 'Vicon3Parameter cx cy w0 w1 w2'"
        )
    try:
        numbers = [float(p) for p in parts[1:]]
    except ValueError:
        numbers = []
    if len(numbers) != 5 or not np.isfinite(numbers).all():
        raise FormatError(f"{where} 'VICON_RADIAL2' must be 'Vicon3Parameter cx cy w0 w1 w2'")
    return numbers[:2], numbers[2:]


def _camera(doc: LinedXml, cam: ET.Element, name: str, dtype: torch.dtype) -> tuple[Camera, float]:
    frames = cam.find("KeyFrames")
    keys = [] if frames is None else frames.findall("KeyFrame")
    if not keys:
        raise FormatError(f"{doc.path}:{doc.line_of[cam]}: camera {name!r} has no <KeyFrame>")
    key = keys[0]
    f = doc.number(key, "FOCAL_LENGTH", name)
    aspect = doc.number(cam, "PIXEL_ASPECT_RATIO", name, 1.0)
    skew = doc.number(cam, "SKEW", name, 0.0)
    for field, value in (("FOCAL_LENGTH", f), ("PIXEL_ASPECT_RATIO", aspect)):
        if value <= 0:
            owner = key if field == "FOCAL_LENGTH" else cam
            raise FormatError(f"{doc.where(owner, field, name)} '{field}' must be positive")
    u0, v0 = _numbers(doc, key, "PRINCIPAL_POINT", name, 2)
    q = np.array(_numbers(doc, key, "ORIENTATION", name, 4))
    with np.errstate(all="ignore"):
        norm = float(np.sqrt((q * q).sum()))
    if not abs(norm - 1.0) <= 1e-3:
        raise FormatError(
            f"{doc.where(key, 'ORIENTATION', name)} 'ORIENTATION' must be a unit quaternion "
            f"(x y z w), its norm is {norm:.4g}"
        )
    C = np.array(_numbers(doc, key, "POSITION", name, 3))
    size = None
    if cam.get("SENSOR_SIZE") is not None:
        w_h = _numbers(doc, cam, "SENSOR_SIZE", name, 2)
        if min(w_h) <= 0:
            raise FormatError(f"{doc.where(cam, 'SENSOR_SIZE', name)} 'SENSOR_SIZE' must be > 0")
        size = (round(w_h[0]), round(w_h[1]))
    R = quat_to_rotmat(torch.from_numpy(q / norm)).numpy()  # xyzw, world to camera
    K = np.array([[f, skew, u0], [0.0, f / aspect, v0], [0.0, 0.0, 1.0]])
    centre, radial = _distortion(doc, key, name)
    fit_size = size or (max(round(2 * u0) + 1, 2), max(round(2 * v0) + 1, 2))
    problem = _lens_problem(fit_size, centre, radial, aspect)
    if problem:
        raise FormatError(f"{doc.where(key, 'VICON_RADIAL2', name)} 'VICON_RADIAL2' {problem}")
    try:
        with np.errstate(all="ignore"):
            dist, error = vicon_lens(K, fit_size, tuple(centre), tuple(radial), aspect)
    except (np.linalg.LinAlgError, ValueError):  # a focal length or centre out of all range
        dist, error = [math.nan], math.nan
    if not np.isfinite(dist).all() or not math.isfinite(error):
        raise FormatError(
            f"{doc.where(key, 'VICON_RADIAL2', name)} no OpenCV lens fits 'VICON_RADIAL2'"
        )
    out = Camera(
        K=torch.tensor(K, dtype=dtype),
        R=torch.tensor(R, dtype=dtype),
        t=torch.tensor(-(R @ C), dtype=dtype),
        dist=torch.tensor(opencv_distortion(dist), dtype=dtype),
        image_size=size,
        name=name,
    )
    problems = camera_problems(out)
    if problems:
        raise FormatError(f"{doc.path}:{doc.line_of[cam]}: camera {name!r}: " + "; ".join(problems))
    return out, error


def _is_video(cam: ET.Element) -> bool:
    isdv, display = cam.get("ISDV"), cam.get("DISPLAY_TYPE")
    if isdv is not None:
        return isdv.strip() == "1"
    return display is None or display.strip().startswith("VideoInputDevice")


def read_vicon_rig(path: str | PathLike[str], dtype: torch.dtype = torch.float64) -> list[Camera]:
    """The video cameras of a Vicon ``.xcp`` calibration (module docstring), in mm.

    Raises:
        FormatError: not XML, no ``<Cameras><Camera>``, a missing or malformed attribute (file,
            line, camera and attribute named), a quaternion that is no rotation, a lens model
            other than ``Vicon3Parameter``, or no video camera.
    """
    doc = LinedXml(Path(path), "Vicon calibration")
    if doc.root.tag != "Cameras":
        raise FormatError(
            f"{doc.path}:{doc.line_of[doc.root]}: root <{doc.root.tag}> is not <Cameras>: not a "
            "Vicon calibration (.xcp)"
        )
    elems = doc.root.findall("Camera")
    if not elems:
        raise FormatError(f"{doc.path}:{doc.line_of[doc.root]}: no <Camera> element")
    cameras, skipped, moving, poor = [], [], [], []
    for i, cam in enumerate(elems):
        name = (cam.get("DEVICEID") or "").strip()
        if not name:
            raise FormatError(f"{doc.path}:{doc.line_of[cam]}: camera {i + 1} has no 'DEVICEID'")
        if not _is_video(cam):
            skipped.append(f"{name} ({cam.get('DISPLAY_TYPE') or 'ISDV=0'}: no video)")
            continue
        camera, error = _camera(doc, cam, name, dtype)
        cameras.append(camera)
        if error > MAX_FIT_PX:
            poor.append(f"{error:.2f} px on camera {name}")
        frames = cam.find("KeyFrames")
        if frames is not None and len(frames.findall("KeyFrame")) > 1:
            moving.append(name)
    if not cameras:
        raise FormatError(f"{doc.path}:1: no video camera: {'; '.join(skipped)}")
    if skipped:
        warnings.warn(
            f"{doc.path}: {len(skipped)} Vicon camera(s) left out of the rig: {'; '.join(skipped)};"
            f" the rig holds {', '.join(c.name for c in cameras)}: give one detection source per "
            "camera of these, in this order",
            stacklevel=2,
        )
    if moving:
        warnings.warn(
            f"{doc.path}: camera(s) {', '.join(moving)} have several <KeyFrame> (moving cameras): "
            "the first is used for the whole capture",
            stacklevel=2,
        )
    if poor:
        warnings.warn(
            f"{doc.path}: the OpenCV lens fitted to Vicon's is off by up to {', '.join(poor)} "
            "over the sensor (a strong distortion far from the principal point): expect that much "
            "extra reprojection error at the image's edges",
            stacklevel=2,
        )
    return cameras
