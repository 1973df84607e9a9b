"""Rig files written the way other tools write them, for the readers' tests."""

from __future__ import annotations

from pathlib import Path

import roma
import torch


def _matrix(key: str, m: torch.Tensor) -> list[str]:
    """One ``!!opencv-matrix`` block, data wrapped over lines as OpenCV writes it."""
    rows, cols = (m.shape[0], m.shape[1]) if m.ndim == 2 else (m.shape[0], 1)
    values = [f"{float(v)!r}" for v in m.reshape(-1)]
    data = [", ".join(values[i : i + 4]) for i in range(0, len(values), 4)]
    return [f"{key}: !!opencv-matrix", f"   rows: {rows}", f"   cols: {cols}", "   dt: d",
            "   data: [ " + ",\n       ".join(data) + " ]"]  # fmt: skip


def write_easymocap(folder: Path, cams, rodrigues_only: bool = False) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    names = [f"{i + 1:02d}" for i in range(len(cams))]
    head = ["%YAML:1.0", "---", "names:", *(f'   - "{n}"' for n in names)]
    intri, extri = list(head), list(head)
    for n, c in zip(names, cams, strict=True):
        intri += _matrix(f"K_{n}", c.K) + _matrix(f"dist_{n}", c.dist[None, :])
        intri += [f"H_{n}: {c.image_size[1]}", f"W_{n}: {c.image_size[0]}"]
        extri += _matrix(f"R_{n}", roma.rotmat_to_rotvec(c.R)[:, None])
        if not rodrigues_only:
            extri += _matrix(f"Rot_{n}", c.R)
        extri += _matrix(f"T_{n}", c.t[:, None] / 1000.0)
    (folder / "intri.yml").write_text("\n".join(intri) + "\n")
    (folder / "extri.yml").write_text("\n".join(extri) + "\n")
    return folder
