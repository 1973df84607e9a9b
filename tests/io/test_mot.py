"""OpenSim .mot files: the standard header, a round trip, errors that name file and line."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.io.errors import FormatError
from fusepose.io.mot import read_mot, write_mot
from helpers import assert_close


def test_header_and_round_trip(tmp_path: Path) -> None:
    times = torch.arange(5, dtype=torch.float64) / 60.0
    values = torch.randn(5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    values[2, 1] = torch.nan
    path = write_mot(
        tmp_path / "a.mot", times, ["a_x", "a_y", "b"], values, comments=["angles in degrees"]
    )
    lines = path.read_text().splitlines()
    assert lines[:7] == [
        "a",
        "version=1",
        "nRows=5",
        "nColumns=4",
        "inDegrees=yes",
        "angles in degrees",
        "endheader",
    ]
    assert lines[7] == "time\ta_x\ta_y\tb" and lines[10].split("\t")[2] == "NaN"
    back = read_mot(path)
    assert back.columns == ["a_x", "a_y", "b"] and back.in_degrees and back.name == "a"
    assert_close(back.times, times, 1e-8, "times")
    assert torch.equal(torch.isnan(back.values), torch.isnan(values))
    assert_close(back.values.nan_to_num(), values.nan_to_num(), 1e-8, "values")


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="values must be"):
        write_mot(tmp_path / "x.mot", torch.zeros(3), ["a"], torch.zeros(3, 2))
    with pytest.raises(ValueError, match="without spaces"):
        write_mot(tmp_path / "x.mot", torch.zeros(1), ["a b"], torch.zeros(1, 1))
    path = write_mot(tmp_path / "x.mot", torch.zeros(2), ["a"], torch.zeros(2, 1))
    text = path.read_text()
    path.write_text(text.replace("0.00000000\t0.00000000\n", "0.0\tzero\n", 1))
    with pytest.raises(FormatError, match=r"x\.mot:8: non-numeric"):
        read_mot(path)
    path.write_text(text.replace("endheader", "end"))
    with pytest.raises(FormatError, match=r"x\.mot:\d+: no 'endheader'"):
        read_mot(path)
    path.write_text(text.replace("nRows=2", "nRows=3"))
    with pytest.raises(FormatError, match="2 rows for nRows=3"):
        read_mot(path)
