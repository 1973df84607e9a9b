"""A capture through a rig in another tool's format triangulates exactly as through the same rig
in TOML (EasyMocap's intri.yml/extri.yml)."""

from __future__ import annotations

from pathlib import Path

import pytest
from synthetic_capture import FPS, SKEL, make_capture

from fusepose.capture import fuse_capture
from fusepose.io.rigs import read_toml_rig
from rig_files import write_easymocap


def test_a_capture_through_the_easymocap_rig(tmp_path: Path) -> None:
    (tmp_path / "c").mkdir()
    root = make_capture(tmp_path / "c")["root"]
    folder = write_easymocap(tmp_path / "calib", read_toml_rig(root / "rig.toml"))
    dirs = sorted((root / "pose").iterdir())
    kw = {"method": "none", "fps": FPS, "layout": SKEL.names}
    with pytest.warns(UserWarning):
        ref = fuse_capture(root / "rig.toml", dirs, **kw)
    with pytest.warns(UserWarning):
        got = fuse_capture(folder, dirs, **kw)
    assert got.diagnostics["camera_order"].startswith(
        "verified"
    )  # '01' ~ cam1_json: by reprojection
    both = ref.valid
    assert float((got.triangulated[both] - ref.triangulated[both]).abs().max()) < 1e-6
