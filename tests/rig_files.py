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
