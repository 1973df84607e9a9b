"""Exports: atomic writes keep the old file when writing fails; TRC axes and units; CSV errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.capture.export import read_pose_csv, write_pose_csv, write_trc
from fusepose.io.atomic import atomic_write
from fusepose.io.errors import FormatError
from fusepose.io.trc import read_trc
from helpers import assert_close

NAMES = ("root", "a", "b")


def poses() -> torch.Tensor:
    p = torch.arange(4 * 3 * 3, dtype=torch.float64).reshape(4, 3, 3) * 10.5
    p[1, 2] = torch.nan
    return p


def test_a_failed_write_keeps_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = write_pose_csv(tmp_path / "p.csv", poses(), NAMES, torch.arange(4))
    before = path.read_text()

    def broken(f) -> None:
        f.write("half a file")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, broken)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["p.csv"]


def test_trc_world_and_pose2sim_axes(tmp_path: Path) -> None:
    p = poses()
    frames = torch.arange(10, 14)
    for y_up, order in ((True, [2, 0, 1]), (False, [0, 1, 2])):
        trc = read_trc(write_trc(tmp_path / f"{y_up}.trc", p, NAMES, frames, rate=50.0, y_up=y_up))
        assert trc.names == list(NAMES) and trc.units == "m" and trc.rate == 50.0
        assert trc.frames.tolist() == frames.tolist()
        assert_close(trc.times, torch.arange(4, dtype=torch.float64) / 50.0, 1e-15, "times")
        back = trc.positions[..., order] * 1000.0
        assert torch.equal(torch.isnan(back), torch.isnan(p))
        assert_close(back.nan_to_num(), p.nan_to_num(), 1e-9, "positions")
    with pytest.raises(ValueError, match="rate must be > 0"):
        write_trc(tmp_path / "x.trc", p, NAMES, frames, rate=0.0)
    with pytest.raises(ValueError, match="poses must have shape"):
        write_trc(tmp_path / "x.trc", p[..., :2], NAMES, frames, rate=1.0)


def test_pose_csv_round_trip_and_errors(tmp_path: Path) -> None:
    path = write_pose_csv(tmp_path / "p.csv", poses(), NAMES, torch.arange(4) * 2)
    back, names, frames = read_pose_csv(path)
    assert names == NAMES and frames.tolist() == [0, 2, 4, 6]
    assert_close(back.nan_to_num(), poses().nan_to_num(), 0.0, "csv")
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n")  # a frame with a joint short
    with pytest.raises(FormatError, match="same 3 joints"):
        read_pose_csv(path)
    path.write_text("frame,joint,x,y,z\n0,root,1,2\n")
    with pytest.raises(FormatError, match=r"p\.csv:2:5: expected 5 columns"):
        read_pose_csv(path)
