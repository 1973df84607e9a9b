"""ImuCalibration files (read with tomllib): the fit's figures round-trip, malformed files name the
line and column, selection keeps every per-sensor field."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fusepose.imu import ImuCalibration
from fusepose.io.errors import FormatError
from helpers import assert_close, random_quats

BONES = ("left_thigh", "right calf")  # a name TOML must quote


def fitted() -> ImuCalibration:
    return ImuCalibration(
        BONES,
        random_quats((2,), 1),
        random_quats((2,), 2),
        random_quats((2,), 3),
        torch.tensor([1.25, 3.5], dtype=torch.float64),
        torch.tensor([900, 12]),
        ("child", "convention"),
    )


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_round_trip_keeps_the_fit(tmp_path: Path, suffix: str) -> None:
    cal = fitted()
    back = ImuCalibration.read(cal.write(tmp_path / f"c{suffix}"))
    assert back.bones == BONES and back.twist == cal.twist
    assert torch.equal(back.frames_used, cal.frames_used)
    for k in ("q_ref", "q_bone", "q_rest", "residual_deg"):
        assert_close(getattr(back, k), getattr(cal, k), 1e-15, k)
    sub = back.select(["right calf"])
    assert sub.twist == ("convention",) and sub.frames_used.tolist() == [12]
    assert sub.summary()["right calf"]["residual_deg"] == 3.5


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("[a]\nq_ref = [0, 0, 0, 1\n", ":2:20:", "not valid TOML"),
        ("[a]\nq_ref = [0, 0, 0, 1] x\n", ":2:22:", "not valid TOML"),
        (
            '[a]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\ntwist = "guess"\n',
            ":4:1:",
            "a.twist must be one of",
        ),
        (
            "[a]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\nframes_used = 1.5\n",
            ":4:1:",
            "a.frames_used must be a number",
        ),
        (
            "[a]\nq_ref = [0, 0, 0, 1]\n\n[b]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\n",
            ":1:1:",
            "sensor 'a' has no 'q_bone'",
        ),
        (
            "[b]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\n[a]\nq_bone = [0, 0, 0, 1]\n"
            "q_ref = [1, 1, 0, 0]\n",
            ":6:1:",
            "a.q_ref has norm 1.41",
        ),
    ],
)
def test_malformed_file_names_line_and_column(tmp_path: Path, text, where, what) -> None:
    p = tmp_path / "cal.toml"
    p.write_text(text)
    with pytest.raises(FormatError, match=what) as e:
        ImuCalibration.read(p)
    assert str(e.value).startswith(f"{p}{where}"), str(e.value)


def test_apply_needs_rest_frames() -> None:
    cal = ImuCalibration(BONES, random_quats((2,), 1), random_quats((2,), 2))
    with pytest.raises(ValueError, match="with_rest"):
        cal.apply(random_quats((3, 2), 4))
