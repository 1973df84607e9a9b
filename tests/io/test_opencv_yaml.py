"""EasyMocap's intri.yml/extri.yml (OpenCV YAML) read as a rig: the cameras back, errors naming
file and line (a capture through it: tests/capture/test_capture_rig_formats.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.capture.vision_inputs import read_rig
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.errors import FormatError
from rig_files import write_easymocap


@pytest.mark.parametrize("rodrigues_only", [False, True])
def test_the_cameras_come_back(tmp_path: Path, rodrigues_only: bool) -> None:
    cams = ring_rig(RingRigConfig(num_cameras=3, dist_k1=-0.05), seed=4)
    folder = write_easymocap(tmp_path / "calib", cams, rodrigues_only)
    for given in (folder, folder / "intri.yml", folder / "extri.yml"):
        got = read_rig(given)
        assert [c.name for c in got] == ["01", "02", "03"]
        for a, b in zip(got, cams, strict=True):
            assert torch.allclose(a.K, b.K.double()) and torch.allclose(a.dist, b.dist.double())
            assert torch.allclose(a.R, b.R.double(), atol=1e-12)
            assert torch.allclose(a.t, b.t.double(), atol=1e-9)  # mm, from metres
            assert a.image_size == b.image_size


@pytest.mark.parametrize(
    "edit, name, where, what",
    [
        (
            lambda s: s.replace("   cols: 3", "   cols: 4", 1),
            "intri.yml",
            ":6:",
            "'K_01' is 3x4 but has 9 values",
        ),  # fmt: skip
        (lambda s: s.replace("T_02", "X_02"), "extri.yml", ":1:", "no matrix 'T_02'"),
        (lambda s: s.replace("data: [ ", "data: [ x", 1), "intri.yml", ":6:", "'K_01'"),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path: Path, edit, name, where, what) -> None:
    folder = write_easymocap(tmp_path / "c", ring_rig(RingRigConfig(num_cameras=2), seed=1))
    p = folder / name
    p.write_text(edit(p.read_text()))
    with pytest.raises(FormatError, match=what) as e:
        read_rig(folder)
    assert str(e.value).startswith(f"{p}{where}"), str(e.value)


def test_no_camera_names_and_one_file_of_the_pair_alone(tmp_path: Path) -> None:
    folder = write_easymocap(tmp_path / "c", ring_rig(RingRigConfig(num_cameras=2), seed=1))
    for name in ("intri.yml", "extri.yml"):  # the names are read from either file
        f = folder / name
        f.write_text(f.read_text().replace("names:", "cameras:"))
    with pytest.raises(FormatError, match=r"intri\.yml:1: no 'names' list"):
        read_rig(folder)
    (folder / "extri.yml").unlink()
    with pytest.raises(FormatError, match=r"extri\.yml: no such file"):
        read_rig(folder / "intri.yml")
