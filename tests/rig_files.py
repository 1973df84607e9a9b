"""Rig files written the way other tools write them, for the readers' tests."""

from __future__ import annotations

from pathlib import Path

import roma
import torch


def _matrix(key: str, m: torch.Tensor, dt: str = "d", indent: str = "   ") -> list[str]:
    """One ``!!opencv-matrix`` block, data wrapped over lines as OpenCV writes it."""
    rows, cols = (m.shape[0], m.shape[1]) if m.ndim == 2 else (m.shape[0], 1)
    values = [f"{float(v)!r}" for v in m.reshape(-1)]
    data = [", ".join(values[i : i + 4]) for i in range(0, len(values), 4)]
    return [f"{key}: !!opencv-matrix", f"{indent}rows: {rows}", f"{indent}cols: {cols}",
            f"{indent}dt: {dt}", f"{indent}data: [ " + ",\n       ".join(data) + " ]"]  # fmt: skip


def write_easymocap(
    folder: Path,
    cams,
    rodrigues_only: bool = False,
    dist_column: bool = False,
    dt: str = "d",
    header: bool = True,
    sizes: bool = True,
    t_scale: float = 1e-3,
    names: list[str] | None = None,
) -> Path:
    """EasyMocap's ``intri.yml``/``extri.yml`` as its ``write_camera`` (OpenCV's FileStorage)
    writes them: ``%YAML:1.0`` (``header``), ``dist`` as a 1x5 row (or, from a flat array, the
    5x1 column: ``dist_column``), ``R_`` Rodrigues and ``Rot_`` (unless ``rodrigues_only``),
    ``T_`` in metres (mm times ``t_scale``); without a header the 2-space indent of EasyMocap's
    documentation."""
    folder.mkdir(parents=True, exist_ok=True)
    names = names or [f"{i + 1:02d}" for i in range(len(cams))]
    indent = "   " if header else "  "
    head = (["%YAML:1.0", "---"] if header else []) + ["names:"]
    head += [f'{indent}- "{n}"' for n in names]
    intri, extri = list(head), list(head)
    for n, c in zip(names, cams, strict=True):
        d = c.dist[:, None] if dist_column else c.dist[None, :]
        intri += _matrix(f"K_{n}", c.K, dt, indent) + _matrix(f"dist_{n}", d, dt, indent)
        if sizes:
            intri += [f"H_{n}: {c.image_size[1]}", f"W_{n}: {c.image_size[0]}"]
        extri += _matrix(f"R_{n}", roma.rotmat_to_rotvec(c.R)[:, None], dt, indent)
        if not rodrigues_only:
            extri += _matrix(f"Rot_{n}", c.R, dt, indent)
        extri += _matrix(f"T_{n}", c.t[:, None] * t_scale, dt, indent)
    (folder / "intri.yml").write_text("\n".join(intri) + "\n")
    (folder / "extri.yml").write_text("\n".join(extri) + "\n")
    return folder


def _toml_list(values) -> str:
    """A list as the ``toml`` package writes it (aniposelib's ``CameraGroup.dump``): a space
    after ``[``, a trailing comma."""
    if isinstance(values, (list, tuple)):
        return "[ " + " ".join(f"{_toml_list(v)}," for v in values) + "]"
    return repr(values)


def write_anipose_toml(path: Path, cams, metadata: dict | None = None, scale: float = 1.0) -> Path:
    """``calibration.toml`` as aniposelib's ``CameraGroup.dump`` writes it: ``[cam_0]``...,
    integer ``size``, 5 distortions, no ``fisheye`` key, the translation in the board's unit
    (Anipose: mm, ``scale=1``); ``[metadata]`` as Anipose's calibration (``adjusted``,
    ``error``) plus ``metadata``."""
    out = []
    for i, c in enumerate(cams):
        out += [
            f"[cam_{i}]",
            f'name = "{c.name}"',
            f"size = {_toml_list(list(c.image_size))}",
            f"matrix = {_toml_list(c.K.double().tolist())}",
            f"distortions = {_toml_list(c.dist.double().tolist())}",
            f"rotation = {_toml_list(roma.rotmat_to_rotvec(c.R.double()).tolist())}",
            f"translation = {_toml_list((c.t.double() * scale).tolist())}",
            "",
        ]
    meta = {"adjusted": True, "error": 0.412, **(metadata or {})}
    out.append("[metadata]")
    for k, v in meta.items():
        value = ("true" if v else "false") if isinstance(v, bool) else v
        out.append(f'{k} = "{value}"' if isinstance(v, str) else f"{k} = {value}")
    path.write_text("\n".join(out) + "\n")
    return path


def write_pose2sim_toml(path: Path, cams) -> Path:
    """``Calib_*.toml`` as Pose2Sim's calibration writes it: ``[cam_01]`` tables named
    ``int_cam01_img``, float ``size``, 4 distortions, metres, ``fisheye = false``, and
    ``[metadata]`` ``adjusted = false``, ``error = 0.0``."""
    out = []
    for i, c in enumerate(cams, start=1):
        K, d = c.K.double(), c.dist.double()
        t = (c.t.double() / 1000.0).tolist()
        r = roma.rotmat_to_rotvec(c.R.double()).tolist()
        out += [
            f"[cam_{i:02d}]",
            f'name = "int_cam{i:02d}_img"',
            f"size = [ {float(c.image_size[0])}, {float(c.image_size[1])}]",
            f"matrix = [ [ {float(K[0, 0])}, 0.0, {float(K[0, 2])}], "
            f"[ 0.0, {float(K[1, 1])}, {float(K[1, 2])}], [ 0.0, 0.0, 1.0]]",
            f"distortions = [ {float(d[0])}, {float(d[1])}, {float(d[2])}, {float(d[3])}]",
            f"rotation = [ {r[0]}, {r[1]}, {r[2]}]",
            f"translation = [ {t[0]}, {t[1]}, {t[2]}]",
            "fisheye = false",
            "",
        ]
    out += ["[metadata]", "adjusted = false", "error = 0.0"]
    path.write_text("\n".join(out) + "\n")
    return path


def _rtoml_list(values) -> str:
    """A list as rtoml (Caliscope's TOML writer) prints it: ``[a, b]``, nested alike."""
    if isinstance(values, (list, tuple)):
        return "[" + ", ".join(_rtoml_list(v) for v in values) + "]"
    return repr(values)


def write_caliscope_array(
    path: Path,
    cams,
    uncalibrated: dict[int, str] | None = None,
    ignored: tuple[int, ...] = (),
    ids: list[int] | None = None,
    old: bool = False,
) -> Path:
    """Caliscope's ``camera_array.toml`` as its ``CameraArray.to_toml`` writes it (rtoml):
    ``[cameras.<id>]`` with ``cam_id``, ``size``, ``rotation_count``, ``error``, ``matrix``,
    ``distortions``, ``translation`` (metres), ``rotation`` (Rodrigues), ``exposure``,
    ``grid_count``, ``fisheye``; a camera not computed yet has no ``rotation``/``translation``.
    ``uncalibrated``: id -> ``"missing"`` (today's files) or ``"null"`` (the string earlier
    versions wrote); ``ignored``: ids written with ``ignore = true``; ``old``: ``port`` for
    ``cam_id`` and ``ignore`` and ``verified_resolutions`` as earlier versions have them."""
    uncalibrated = uncalibrated or {}
    ids = ids if ids is not None else list(range(len(cams)))
    out = []
    for i, c in zip(ids, cams, strict=True):
        out += [f"[cameras.{i}]", f"{'port' if old else 'cam_id'} = {i}"]
        out += [f"size = {_rtoml_list(list(c.image_size))}", "rotation_count = 0"]
        out += ["error = 0.371", f"matrix = {_rtoml_list(c.K.double().tolist())}"]
        dist = c.dist.double()[: 4 if c.fisheye else 5].tolist()
        out.append(f"distortions = {_rtoml_list(dist)}")
        how = uncalibrated.get(i)
        if how == "null":
            out += ['translation = "null"', 'rotation = "null"']
        elif how is None:
            out.append(f"translation = {_rtoml_list((c.t.double() / 1000.0).tolist())}")
            out.append(f"rotation = {_rtoml_list(roma.rotmat_to_rotvec(c.R.double()).tolist())}")
        out += ["exposure = -7", "grid_count = 59"]
        if old or i in ignored:
            out.append(f"ignore = {'true' if i in ignored else 'false'}")
        if old:
            out.append("verified_resolutions = [[640, 480], [1280, 720], [1920, 1080]]")
        else:
            out.append(f"fisheye = {'true' if c.fisheye else 'false'}")
        out.append("")
    path.write_text("\n".join(out))
    return path


def write_caliscope_config(path: Path, cams) -> Path:
    """An earlier Caliscope project's ``config.toml``: top-level settings (a TOML date among
    them), ``[cam_<port>]`` tables with ``port`` and the rotation as a 3x3 matrix, lists as
    rtoml wrote them then (``[ 1280, 720,]``), ``[capture_volume]`` and ``[charuco]``."""

    def lst(values) -> str:
        if isinstance(values, (list, tuple)):
            return "[ " + " ".join(f"{lst(v)}," for v in values) + "]"
        return repr(values)

    out = ["CreationDate = 2023-05-06T11:12:27.631355", "fps_recording = 24", ""]
    for i, c in enumerate(cams):
        out += [f"[cam_{i}]", f"port = {i}", f"size = {lst(list(c.image_size))}"]
        out += [f"rotation_count = {i % 2}", "error = 0.19"]
        out += [f"matrix = {lst(c.K.double().tolist())}"]
        out += [f"distortions = {lst(c.dist.double()[:5].tolist())}"]
        out += [f"translation = {lst((c.t.double() / 1000.0).tolist())}"]
        out += [f"rotation = {lst(c.R.double().tolist())}"]
        out += ["exposure = -7.0", "grid_count = 24", "ignore = false", ""]
    out += ["[capture_volume]", "stage = 2", "", "[charuco]", "columns = 4", "rows = 5"]
    out += ["board_height = 11.0", "board_width = 8.5", 'dictionary = "DICT_4X4_1000"']
    out += ['units = "inch"', "aruco_scale = 0.75", "square_size_overide_cm = 5.4", ""]
    path.write_text("\n".join(out))
    return path


#: fusepose's camera axes in QTM's camera frame (x right, y up, z backwards): a half turn about x.
QTM_FLIP = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))


def qualisys_camera(
    c,
    serial: str,
    corner: tuple[int, int] = (0, 0),
    model: str = "Miqus Video",
    attrs: str = "",
    one_per_line: bool = False,
) -> str:
    """One ``<camera>`` of a QTM ``.qca.txt`` export for the fusepose camera ``c``: its pose in
    the world (``x, y, z`` the centre in mm, ``r11..r33`` QTM's camera axes as rows), its
    intrinsics in subpixels (64 to a pixel; the principal point in sensor pixels, the video
    field of view starting at ``corner``), the distortion unscaled."""
    c = c.to(torch.float64)
    Q = QTM_FLIP @ c.R
    C = c.center
    W, H = c.image_size
    left, top = corner
    K = c.K
    k1, k2, p1, p2, k3 = c.dist[:5].tolist()
    transform = {"x": C[0], "y": C[1], "z": C[2]}
    transform |= {f"r{i + 1}{j + 1}": Q[i, j] for i in range(3) for j in range(3)}
    sensor = {"sensorMinU": 0.0, "sensorMaxU": (left + W) * 64 - 1.0}
    sensor |= {"sensorMinV": 0.0, "sensorMaxV": (top + H) * 64 - 1.0}
    intrinsic = {"focallength": 9.27, **sensor}
    intrinsic |= {"focalLengthU": K[0, 0] * 64, "focalLengthV": K[1, 1] * 64}
    intrinsic |= {"centerPointU": (K[0, 2] + left) * 64, "centerPointV": (K[1, 2] + top) * 64}
    intrinsic |= {"skew": K[0, 1] * 64, "radialDistortion1": k1, "radialDistortion2": k2}
    intrinsic |= {"radialDistortion3": k3, "tangentalDistortion1": p1}
    intrinsic["tangentalDistortion2"] = p2
    sep = "\n                 " if one_per_line else " "

    def tag(name: str, values: dict) -> str:
        return f"<{name} " + sep.join(f'{k}="{float(v)!r}"' for k, v in values.items()) + "/>"

    fov = f'left="{left}" top="{top}" right="{left + W - 1}" bottom="{top + H - 1}"'
    return "\n".join(
        [
            f'    <camera active="1" calibrated="true" message="" point-count="2241" '
            f'avg-residual="0.41" serial="{serial}" model="{model}" viewrotation="0"{attrs}>',
            f"      <fov_marker {fov}/>",
            f"      <fov_marker_max {fov}/>",
            f"      <fov_video {fov}/>",
            f"      <fov_video_max {fov}/>",
            "      " + tag("transform", transform),
            "      " + tag("intrinsic", intrinsic),
            "    </camera>",
        ]
    )


def write_qualisys(path: Path, cameras: list[str]) -> Path:
    """A QTM calibration export (``*.qca.txt``) holding the ``<camera>`` elements given
    (:func:`qualisys_camera`)."""
    head = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<calibration source="cal.qca" created="2024-03-05 10:12:31" qtm-version="2023.3" '
        'type="regular" wandLength="601.1" maximumFrames="1000" shortArmEnd="200" '
        'longArmEnd="500" longArmMiddle="300">',
        '  <results std-dev="0.51" min-max-diff="1.2"/>',
        "  <cameras>",
    ]
    path.write_text("\n".join([*head, *cameras, "  </cameras>", "</calibration>", ""]))
    return path


def vicon_camera(c, device: str, radial: tuple[float, ...] | None = None, attrs: str = "") -> str:
    """One ``<Camera>`` of a Vicon ``.xcp`` for the pinhole fusepose camera ``c``: ``ORIENTATION``
    the scalar-last quaternion of ``R`` (world to camera), ``POSITION`` its centre in mm, and
    ``VICON_RADIAL2`` ``radial`` (``cx, cy, w0, w1, w2``) when given."""
    c = c.to(torch.float64)
    q = roma.rotmat_to_unitquat(c.R)  # x, y, z, w
    C = c.center
    K = c.K
    W, H = c.image_size
    lens = (
        "" if radial is None else f' VICON_RADIAL2="Vicon3Parameter {" ".join(map(repr, radial))}"'
    )
    return "\n".join(
        [
            f'  <Camera DEVICEID="{device}" DISPLAY_TYPE="VideoInputDevice:Vue" ISDV="1" '
            f'ISHW="1" NAME="" PIXEL_ASPECT_RATIO="1" SENSOR="Vue" SENSOR_SIZE="{W} {H}" '
            f'SKEW="0" SYSTEM="" TYPE="Vue" USERID="{device[-1]}"{attrs}>',
            "    <ControlFrames/>",
            "    <KeyFrames>",
            f'      <KeyFrame FOCAL_LENGTH="{float(K[0, 0])!r}" FRAME="1" IMAGE_ERROR="0.21"'
            f' ORIENTATION="{" ".join(repr(float(v)) for v in q)}"'
            f' POSITION="{" ".join(repr(float(v)) for v in C)}"'
            f' PRINCIPAL_POINT="{float(K[0, 2])!r} {float(K[1, 2])!r}"{lens} WORLD_ERROR="0.3"/>',
            "    </KeyFrames>",
            "  </Camera>",
        ]
    )


def optical_vicon_camera(device: str) -> str:
    """A Vicon optical (marker) camera: no video."""
    return (
        f'  <Camera DEVICEID="{device}" DISPLAY_TYPE="Vantage V5" ISDV="0" PIXEL_ASPECT_RATIO="1" '
        'SENSOR_SIZE="2048 1088">\n    <KeyFrames>\n      <KeyFrame FOCAL_LENGTH="2000" '
        'ORIENTATION="0 0 0 1" POSITION="0 0 3000" PRINCIPAL_POINT="1024 544"/>\n'
        "    </KeyFrames>\n  </Camera>"
    )


def write_vicon(path: Path, cameras: list[str]) -> Path:
    """A Vicon ``.xcp`` holding the ``<Camera>`` elements given (:func:`vicon_camera`)."""
    head = ['<?xml version="1.0" encoding="UTF-8" standalone="no" ?>', '<Cameras VERSION="1.0">']
    path.write_text("\n".join([*head, *cameras, "</Cameras>", ""]))
    return path


def vicon_ideal(p: torch.Tensor, radial: tuple[float, ...]) -> torch.Tensor:
    """``(..., 2)`` distorted pixels -> ideal ones by Vicon's formula for ``radial`` (``cx, cy,
    w0, w1, w2``; pixel aspect 1)."""
    centre = torch.tensor(radial[:2], dtype=torch.float64)
    w0, w1, w2 = radial[2:]
    r2 = ((p - centre) ** 2).sum(-1, keepdim=True)
    return centre + (p - centre) * (1 + w0 * r2 + w1 * r2**2 + w2 * r2**3)


def vicon_project(c, X: torch.Tensor, radial: tuple[float, ...]) -> torch.Tensor:
    """``(..., 3)`` mm -> ``(..., 2)`` pixels of camera ``c`` (pinhole) through Vicon's lens
    ``radial``, the reference: Vicon maps a distorted pixel to the ideal one, inverted here by
    fixed-point steps on the distorted pixel."""
    ideal = c.to(torch.float64).project(X.double(), distort=False)
    centre = torch.tensor(radial[:2], dtype=torch.float64)
    w0, w1, w2 = radial[2:]
    d = ideal - centre
    for _ in range(200):
        r2 = (d * d).sum(-1, keepdim=True)
        d = (ideal - centre) / (1 + w0 * r2 + w1 * r2**2 + w2 * r2**3)
    return centre + d


def write_opencap(folder: Path, cams, nested: bool = True) -> Path:
    """OpenCap's per-camera calibration pickles of fusepose cameras: ``Cam<N>/
    cameraIntrinsicsExtrinsics.pickle`` (or ``cam<NN>.pickle`` files, as Pose2Sim writes them),
    a dict of numpy arrays: ``imageSize`` height then width, ``distortion`` ``(1, 5)``,
    ``translation`` ``(3, 1)`` mm, ``rotation_EulerAngles`` the Rodrigues vector."""
    import pickle

    import numpy as np

    for i, c in enumerate(cams):
        c = c.to(torch.float64)
        W, H = c.image_size
        data = {
            "distortion": np.pad(c.dist.numpy(), (0, 5 - len(c.dist)))[None, :],
            "intrinsicMat": c.K.numpy(),
            "imageSize": np.array([[H], [W]], dtype=np.float64),
            "rotation": c.R.numpy(),
            "translation": c.t.numpy()[:, None],
            "rotation_EulerAngles": roma.rotmat_to_rotvec(c.R).numpy()[:, None],
        }
        path = folder / f"Cam{i}" / "cameraIntrinsicsExtrinsics.pickle"
        if not nested:
            path = folder / f"cam{i + 1:02d}.pickle"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(data, protocol=4))
    return folder
