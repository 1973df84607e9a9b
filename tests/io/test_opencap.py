"""OpenCap's calibration pickles (one a camera, a dict of numpy arrays, mm, world to camera)
read as the cameras they were written from, in their numbers' order; a pickle that would run
code, a missing key and a lone camera are errors naming the file."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch

from fusepose.capture.vision_inputs import read_rig
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.errors import FormatError
from fusepose.io.opencap import read_opencap_rig
from fusepose.io.safe_pickle import UnsafePickleError
from rig_files import write_opencap


def _rig(n: int = 3):
    return ring_rig(RingRigConfig(num_cameras=n, dist_k1=-0.08), seed=3)


@pytest.mark.parametrize("nested", [True, False])
def test_the_cameras_read_back(tmp_path: Path, nested: bool) -> None:
    cams = _rig(12)  # Cam10 and Cam11 after Cam2
    got = read_opencap_rig(write_opencap(tmp_path / "Videos", cams, nested))
    names = [f"Cam{i}" for i in range(12)] if nested else [f"cam{i + 1:02d}" for i in range(12)]
    assert [c.name for c in got] == names
    X = torch.randn(50, 3, dtype=torch.float64) * 300 + torch.tensor([0.0, 0.0, 900.0]).double()
    for a, b in zip(got, cams, strict=True):
        assert a.image_size == b.image_size
        assert torch.allclose(a.project(X), b.to(torch.float64).project(X), atol=1e-6)
    assert [c.name for c in read_rig(tmp_path / "Videos", units="mm")] == names
    with pytest.raises(ValueError, match="an OpenCap calibration holds mm by its format"):
        read_rig(tmp_path / "Videos", units="m")


def test_bad_pickles_are_named(tmp_path: Path) -> None:
    folder = write_opencap(tmp_path / "Videos", _rig())
    first = folder / "Cam0" / "cameraIntrinsicsExtrinsics.pickle"
    data = pickle.loads(first.read_bytes())
    del data["rotation"]
    first.write_bytes(pickle.dumps(data))
    with pytest.raises(FormatError, match=r"Cam0/cameraIntrinsicsExtrinsics\.pickle: no 'rotati"):
        read_opencap_rig(folder)
    data["rotation"] = 2 * torch.eye(3).numpy()
    first.write_bytes(pickle.dumps(data))
    with pytest.raises(FormatError, match=r"\.pickle: 'rotation' not a rotation"):
        read_opencap_rig(folder)

    class Runs:
        def __reduce__(self):
            import os

            return (os.getcwd, ())

    first.write_bytes(pickle.dumps({"intrinsicMat": Runs()}))
    with pytest.raises(UnsafePickleError, match=r"\.pickle: .*getcwd.*could run code"):
        read_opencap_rig(folder)
    lone = write_opencap(tmp_path / "one", _rig()[:1])
    with pytest.raises(FormatError, match=r"one: 1 OpenCap camera calibration\(s\)"):
        read_opencap_rig(lone)
