"""A capture through fisheye cameras (aniposelib's ``fisheye = true``): triangulated by the batch
pipeline and the streaming Fuser alike, and far off when read as pinhole cameras."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from synthetic_capture import FPS, SKEL, make_capture

from fusepose.capture import Fuser, fuse_capture
from fusepose.capture.keypoints import read_openpose_folders
from fusepose.io.rigs import read_toml_rig, write_toml_rig

K4 = [0.05, -0.02, 0.004, -0.0005]


def fisheye_capture(root: Path) -> tuple[list[Path], torch.Tensor]:
    (root / "pinhole").mkdir()
    made = make_capture(root / "pinhole")
    # each camera turned 40 deg about its vertical axis: the subject far off the optical axis,
    # where the fisheye and the pinhole models part
    turn = torch.from_numpy(Rotation.from_euler("y", 40, degrees=True).as_matrix())
    cams = [
        replace(c, R=turn @ c.R, t=turn @ c.t, dist=torch.tensor(K4).double(), fisheye=True)
        for c in read_toml_rig(root / "pinhole" / "rig.toml")
    ]
    write_toml_rig(cams, root / "fisheye.toml")
    truth = made["truth"]
    g = torch.Generator().manual_seed(2)
    dirs = []
    for v, cam in enumerate(cams):
        uv = cam.project(truth) + torch.randn(*truth.shape[:2], 2, generator=g).double() * 0.5
        folder = root / f"cam{v + 1}_json"
        folder.mkdir()
        for f in range(len(truth)):
            kp = torch.cat([uv[f], torch.full((len(truth[f]), 1), 0.9).double()], -1)
            data = {"people": [{"pose_keypoints_2d": kp.flatten().tolist()}]}
            (folder / f"cam{v + 1:02d}.{f:04d}.json").write_text(json.dumps(data))
        dirs.append(folder)
    pinhole = [replace(c, fisheye=False) for c in cams]  # the same numbers, the wrong model
    write_toml_rig(pinhole, root / "as_pinhole.toml")
    return dirs, truth


def test_fisheye_rig_triangulates_in_batch_and_streaming(tmp_path: Path) -> None:
    dirs, truth = fisheye_capture(tmp_path)
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names, "check_order": False}
    result = fuse_capture(tmp_path / "fisheye.toml", dirs, **kw)
    err = (result.triangulated - truth).norm(dim=-1)
    print(f"fisheye rig: triangulated {float(err.nanmedian()):.2f} mm median from the truth")
    assert float(err.nanmedian()) < 3.0  # mm, 0.5 px detection noise
    wrong = fuse_capture(tmp_path / "as_pinhole.toml", dirs, max_reprojection_error=None, **kw)
    print(f"read as pinhole: {float((wrong.triangulated - truth).norm(dim=-1).nanmedian()):.1f} mm")
    assert float((wrong.triangulated - truth).norm(dim=-1).nanmedian()) > 10 * float(
        err.nanmedian()
    )
    det = read_openpose_folders(dirs, SKEL.names, warn=False)
    f = Fuser(tmp_path / "fisheye.toml", SKEL, None, result.bone_lengths, FPS,
              layout=SKEL.names, cutoff=None, max_gap=0)  # fmt: skip
    stream = np.stack(
        [
            f.joints(f.triangulate(det.points[t].numpy(), det.confidences[t].numpy()))
            for t in range(len(det.frames))
        ]
    )
    batch = result.triangulated.numpy()
    both = np.isfinite(batch).all(-1) & np.isfinite(stream).all(-1)
    assert both.mean() > 0.95
    assert np.abs(stream[both] - batch[both]).max() < 1e-6  # mm
