"""The BVH in Blender's own importer (default axes: forward -Z, up Y): every bone's head lands on
the fused joint in Blender's z-up world, in metres. Skips without ``blender`` on the PATH
(Debian: ``apt-get install -y --no-install-recommends blender``)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from fusepose.io.bvh_write import write_bvh
from fusepose.kinematics import forward_kinematics
from fusepose.skeleton import Skeleton
from helpers import random_quats

BLENDER = shutil.which("blender")

SCRIPT = """
import builtins, json, sys
import bpy
_open = builtins.open  # Debian's Blender 3.4 importer opens with mode 'rU', gone in Python 3.11
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)
path, scale, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=path, global_scale=float(scale), axis_forward="-Z", axis_up="Y")
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
heads = []
for f in (1, 2, 3):  # Blender's frame 1 is the file's first frame
    bpy.context.scene.frame_set(f)
    heads.append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
json.dump(heads, open(out, "w"))
"""


@pytest.mark.skipif(BLENDER is None, reason="needs blender (apt-get install -y blender)")
@pytest.mark.parametrize("unit, scale", [("cm", 0.01), ("m", 1.0)])
def test_blender_puts_each_bone_on_its_joint(tmp_path: Path, unit: str, scale: float) -> None:
    skel = Skeleton.preset("totalcapture16")
    rest = skel.rest_pose(torch.tensor(skel.default_lengths, dtype=torch.float64))
    root = torch.tensor(
        [[100.0, 200.0, 900.0], [150.0, 250.0, 950.0], [300.0, -400.0, 1000.0]], dtype=torch.float64
    )
    P = forward_kinematics(random_quats((3, 16), seed=3), rest, skel, root_position=root)
    bvh = write_bvh(tmp_path / "a.bvh", P, rest, skel, fps=30.0, unit=unit)
    (tmp_path / "check.py").write_text(SCRIPT)
    run = subprocess.run(
        [
            BLENDER,
            "-b",
            "--factory-startup",
            "--python",
            str(tmp_path / "check.py"),
            "--",
            str(bvh),
            str(scale),
            str(tmp_path / "heads.json"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert (tmp_path / "heads.json").is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    heads = json.loads((tmp_path / "heads.json").read_text())
    got = torch.tensor([[h[n] for n in skel.names] for h in heads], dtype=torch.float64) * 1000.0
    assert float((got - P).norm(dim=-1).max()) < 1e-2  # measured 3e-4 mm
