"""The HTML viewer: one offline file, drawn by headless Chromium with no script error.

The browser test needs Debian's ``chromium`` (``apt-get install -y chromium``); it skips without.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch

from fusepose.kinematics import forward_kinematics
from fusepose.rotations import quat_identity
from fusepose.skeleton import Skeleton
from fusepose.viz.viewer import viewer_html, write_viewer

T = 40


def capture() -> tuple[Skeleton, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A walking-ish capture: the left elbow and right knee bend; the left forearm is taken from
    the IMU in frames 0-9."""
    skel = Skeleton.preset("totalcapture16")
    rest = skel.rest_pose(torch.tensor(skel.default_lengths, dtype=torch.float64))
    t = torch.arange(T, dtype=torch.float64)
    L = quat_identity((T, 16), dtype=torch.float64).clone()
    half = 0.3 * torch.sin(t / 6)
    L[:, skel.index("lelb"), 2], L[:, skel.index("lelb"), 3] = torch.sin(half), torch.cos(half)
    L[:, skel.index("rkne"), 0], L[:, skel.index("rkne"), 3] = torch.sin(half), torch.cos(half)
    fused = forward_kinematics(L, rest, skel, torch.stack([8 * t, 0 * t, 950 + 0 * t], -1))
    tri = (
        fused
        + torch.randn(fused.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
        * 20.0
    )
    tri[5:8, skel.index("nose")] = torch.nan
    replaced = torch.zeros(T, 16, dtype=torch.bool)
    replaced[:10, skel.index("lwri")] = True
    return skel, tri, fused, replaced


def test_the_page_embeds_the_capture_and_fetches_nothing(tmp_path: Path) -> None:
    skel, tri, fused, replaced = capture()
    path = write_viewer(
        tmp_path / "v.html",
        tri,
        fused,
        skel,
        torch.arange(T) + 100,
        30.0,
        replaced,
        title="walk </script> test",
    )
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"https?://|<link|@import|\bsrc\s*=|\bfetch\(|XMLHttpRequest", text)
    raw = re.search(
        r'<script id="capture-data" type="application/json">(.*?)</script>', text, re.S
    ).group(1)
    data = json.loads(raw)
    assert data["title"] == "walk </script> test" and data["frames"][0] == 100
    assert data["imu_frames"] == [1] * 10 + [0] * (T - 10)
    assert data["triangulated"][5][skel.index("nose")] is None
    assert np.allclose(np.array(data["fused"]), fused.numpy(), atol=0.051)
    with pytest.raises(ValueError, match="imu_replaced must be"):
        viewer_html(tri, fused, skel, torch.arange(T), 30.0, replaced[:, :3])
    with pytest.raises(ValueError, match="fps must be > 0"):
        viewer_html(tri, fused, skel, torch.arange(T), 0.0)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-logging=stderr",
    "--v=0",
    "--window-size=1200,800",
]


def run_chromium(page: Path, *args: str, hash: str = "") -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *args, page.resolve().as_uri() + hash],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )


def check_page(page: Path) -> list[str]:
    """Problems headless Chromium finds with a viewer page: console messages, a title that is
    not the drawn one, no ``data-status="ok"``."""
    r = run_chromium(page, "--dump-dom")
    problems = [line for line in r.stderr.splitlines() if ":CONSOLE" in line]
    title = re.search(r"<title>(.*?)</title>", r.stdout, re.S)
    if title is None or not title.group(1).startswith("fusepose viewer:"):
        problems.append(f"title {title.group(1) if title else None!r}")
    if 'data-status="ok"' not in r.stdout:
        problems.append("not drawn (data-status is not ok)")
    return problems


@pytest.mark.skipif(CHROMIUM is None, reason="needs chromium (apt-get install -y chromium)")
def test_headless_chromium_draws_both_skeletons_without_errors(tmp_path: Path) -> None:
    from PIL import Image

    skel, tri, fused, replaced = capture()
    page = write_viewer(tmp_path / "viewer.html", tri, fused, skel, torch.arange(T), 30.0, replaced)
    assert check_page(page) == []
    shot = tmp_path / "shot.png"
    r = run_chromium(page, f"--screenshot={shot}")
    assert shot.is_file(), r.stderr[-2000:]
    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert rgb.shape == (800, 1200, 3)

    def count(colour: tuple[int, int, int]) -> int:
        return int((np.abs(rgb[:700] - np.array(colour)).sum(-1) < 40).sum())  # above the bar

    # fused (blue), triangulated (orange) and the IMU forearm (red) are all on the canvas
    assert count((74, 168, 255)) > 1500
    assert count((240, 160, 48)) > 200
    assert count((255, 59, 107)) > 100
    # viewer.html#frame=N opens at frame N (the label says so, and that it is an IMU frame)
    dom = run_chromium(page, "--dump-dom", hash="#frame=7").stdout
    label = re.search(r'<span id="label">(.*?)</span>', dom)
    assert label is not None and label.group(1) == "frame 7  (0.233 s)  8 / 40  IMU", dom[-3000:]
    # a broken script is caught: the same page with a typo reports an error
    broken = tmp_path / "broken.html"
    broken.write_text(page.read_text().replace("drawGrid(W, H);", "drawGrd(W, H);"))
    problems = check_page(broken)
    assert any("drawGrd" in p for p in problems), problems
