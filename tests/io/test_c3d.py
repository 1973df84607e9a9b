"""C3D exports read back by ``ezc3d`` (an independent reader, C++): points in mm at float32
precision, missing markers and missing frames as NaN, labels, rate, units, the screen axes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.io.c3d import write_c3d

ezc3d = pytest.importorskip("ezc3d")


def _read(path: Path) -> tuple[np.ndarray, dict]:
    """``(T, M, 3)`` mm (NaN where invalid) and the POINT parameters."""
    c = ezc3d.c3d(str(path))
    points = c["data"]["points"][:3].transpose(2, 1, 0)
    return points, {k: v["value"] for k, v in c["parameters"]["POINT"].items() if "value" in v}


def test_points_labels_rate_and_missing_read_back(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    points = torch.rand(40, 4, 3, generator=g, dtype=torch.float64) * 4000 - 2000
    points[7, 2] = float("nan")  # a marker lost in one frame
    points[9, :, 1] = float("nan")  # a coordinate alone lost: the whole point is
    frames = torch.arange(40) + 100
    frames[20:] += 5  # five frame numbers the capture does not have
    labels = ["Hip", "RKnee", "LAnkle", "Nose"]
    path = write_c3d(tmp_path / "walk.c3d", points, labels, frames, rate=60.0)
    got, point = _read(path)
    assert got.shape == (45, 4, 3)
    assert list(point["LABELS"]) == labels and float(point["RATE"][0]) == 60.0
    assert point["UNITS"][0].strip() == "mm"
    assert point["X_SCREEN"][0] == "+X" and point["Y_SCREEN"][0] == "+Z"  # a z-up world
    rows = (frames - frames[0]).numpy()
    want = points.numpy()
    seen = np.isfinite(want).all(-1)
    assert np.isnan(got[rows][~seen]).all() and np.isnan(got[20:25]).all()
    assert np.abs(got[rows][seen] - want[seen]).max() < 1e-3  # float32 of a few metres in mm
    assert np.isfinite(got[rows][seen]).all()


def test_bad_arguments_are_named(tmp_path: Path) -> None:
    points = torch.zeros(3, 2, 3)
    with pytest.raises(ValueError, match=r"points must be \(T, 3, 3\) for 3 labels"):
        write_c3d(tmp_path / "a.c3d", points, ["a", "b", "c"], torch.arange(3), 30.0)
    with pytest.raises(ValueError, match="frames must increase"):
        write_c3d(tmp_path / "a.c3d", points, ["a", "b"], torch.tensor([0, 2, 1]), 30.0)
    with pytest.raises(ValueError, match="rate must be > 0"):
        write_c3d(tmp_path / "a.c3d", points, ["a", "b"], torch.arange(3), 0.0)
    assert not (tmp_path / "a.c3d").exists()


def test_frame_numbers_far_apart_give_a_row_a_frame(tmp_path: Path) -> None:
    """Frame numbers that are milliseconds (an image's time in its name) would be a row a
    millisecond: one row a frame given instead, said."""
    points = torch.rand(5, 2, 3, dtype=torch.float64) * 1000
    frames = torch.tensor(
        [
            1_700_000_000_000,
            1_700_000_000_033,
            1_700_000_000_067,
            1_700_000_000_100,
            1_700_000_000_133,
        ]
    )
    with pytest.warns(UserWarning, match="one row a frame given"):
        path = write_c3d(tmp_path / "ms.c3d", points, ["a", "b"], frames, 30.0)
    got, _ = _read(path)
    assert got.shape == (5, 2, 3) and np.abs(got - points.numpy()).max() < 1e-3
