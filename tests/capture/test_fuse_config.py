"""fuse.toml: read, overridden by flags, written back; CLI warnings as one line; --version."""

from __future__ import annotations

from pathlib import Path

import pytest
from synthetic_capture import FPS, SKEL, make_capture
from typer.testing import CliRunner

from fusepose._version import __version__
from fusepose.capture.config import read_config, resolve_options
from fusepose.cli import app
from fusepose.io.errors import FormatError


def test_config_read_resolve_and_errors(tmp_path: Path) -> None:
    (tmp_path / "fuse.toml").write_text('rig = "rig.toml"\nfps = 60\nfilter = "kalman"\n')
    cfg = read_config(tmp_path / "fuse.toml")
    assert cfg["rig"] == str(tmp_path / "rig.toml") and cfg["fps"] == 60.0
    opts = resolve_options(cfg, {"filter": "butterworth", "cutoff": None})
    assert opts["filter"] == "butterworth" and opts["cutoff"] == 6.0 and opts["fps"] == 60.0
    (tmp_path / "bad.toml").write_text('fps = 60\n\nfilterr = "kalman"\n')
    with pytest.raises(FormatError, match=r"bad.toml:3: unknown option 'filterr'"):
        read_config(tmp_path / "bad.toml")
    (tmp_path / "bad2.toml").write_text('[fuse]\nfps = "sixty"\n')
    with pytest.raises(FormatError, match=r"bad2.toml:2: fps: expected a number"):
        read_config(tmp_path / "bad2.toml")


def test_version() -> None:
    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"fusepose {__version__}"


def test_cli_config_flags_and_one_line_warnings(tmp_path: Path) -> None:
    (tmp_path / "cap").mkdir()
    c = make_capture(tmp_path / "cap")
    root = c["root"]
    dirs = [str(p) for p in sorted((root / "pose").iterdir())]
    cfg = tmp_path / "fuse.toml"
    text = (
        f'rig = "{root / "rig.toml"}"\nkeypoints = [{", ".join(repr(d) for d in dirs)}]\n'
        f'layout = "{",".join(SKEL.names)}"\nfps = {FPS}\nmethod = "none"\nfilter = "kalman"\n'
    )
    cfg.write_text(text.replace("'", '"'))
    out = tmp_path / "out"
    res = CliRunner().invoke(
        app,
        [
            "fuse",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--filter",
            "butterworth",
            "--cutoff",
            "3",
        ],
    )
    assert res.exit_code == 0, res.output
    back = read_config(out / "fuse.toml")
    assert back["filter"] == "butterworth" and back["cutoff"] == 3.0 and back["fps"] == FPS
    lines = [ln for ln in res.output.splitlines() if "warning" in ln.lower()]
    assert lines and all(ln.startswith("warning: ") for ln in lines)  # the missing detections
    assert "warnings.warn" not in res.output and "Traceback" not in res.output
    # IMU flags on the CLI: a time offset with no overlap is a warning line, exit 0
    res = CliRunner().invoke(
        app,
        [
            "fuse",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--method",
            "kinefuse",
            "--imu",
            str(root / "imu.csv"),
            "--calibration",
            str(root / "imu_calibration.toml"),
            "--imu-time-offset",
            "50",
            "--imus",
            "left_forearm,right_forearm",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "warning: the IMU recording" in res.output
    res = CliRunner().invoke(
        app,
        [
            "fuse",
            "--config",
            str(cfg),
            "--out",
            str(out),
            "--method",
            "kinefuse",
            "--imu",
            str(root / "imu.csv"),
            "--calibration",
            str(root / "imu_calibration.toml"),
            "--imus",
            "limbs8",
        ],
    )
    assert res.exit_code == 0, res.output  # an IMU set by name
    res = CliRunner().invoke(
        app,
        ["fuse", "--config", str(cfg), "--out", str(out), "--fps", "25", "--bone-lengths", "1,2,3"],
    )
    assert res.exit_code == 2 and "bone_lengths must hold one length per joint" in res.output
