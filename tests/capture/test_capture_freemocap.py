"""A FreeMoCap recording as it is: ``fusepose fuse RECORDING`` finds its calibration TOML and its
MediaPipe Holistic array (every camera in one ``.npy``), reads BlazePose's body and fuses it; the
array given beside the rig is the same capture; cameras out of the rig's order are caught by
reprojection (the array has no names to compare)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic_capture import FPS, SKEL, keypoints_3d, make_capture
from typer.testing import CliRunner

from fusepose.capture.project_rates import freemocap_frame_rate
from fusepose.capture.projects import discover_project
from fusepose.cli import app
from fusepose.io.errors import FormatError
from fusepose.io.freemocap import BLAZEPOSE_33
from fusepose.io.rigs import read_toml_rig
from rig_files import write_anipose_toml

ARRAY = "mediapipe_2dData_numCams_numFrames_numTrackedPoints_pixelXY.npy"
METADATA = {"charuco_square_size": 58, "charuco_board_object": "CharucoBoardDefinition(7x5)"}


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, torch.Tensor, np.ndarray]:
    """A FreeMoCap recording folder of the synthetic capture: the rig in mm as FreeMoCap's
    aniposelib writes it, and the Holistic array (553 points) with FreeMoCap's NaNs."""
    root = tmp_path_factory.mktemp("freemocap")
    (root / "c").mkdir()
    made = make_capture(root / "c")
    cams = read_toml_rig(root / "c" / "rig.toml")
    rec = root / "recording_15_22_35"
    (rec / "output_data" / "raw_data").mkdir(parents=True)
    write_anipose_toml(rec / "recording_15_22_35_camera_calibration.toml", cams, METADATA)
    truth = made["truth"]
    pts = keypoints_3d(truth, BLAZEPOSE_33)
    g = torch.Generator().manual_seed(8)
    T = truth.shape[0]
    data = np.full((len(cams), T, 553, 3), np.nan)
    for v, cam in enumerate(cams):
        uv = cam.project(pts) + torch.randn(*pts.shape[:2], 2, generator=g).double()
        data[v, :, :33, :2] = uv.numpy()
        data[v, :, :33, 2] = 0.1  # MediaPipe's depth estimate
        data[v, :, 33:75, :2] = 500.0  # the hands, where tracked
    data[2, 5] = np.nan  # nobody in camera 2 at frame 5
    data[0, 9, 15:17] = np.nan  # the wrists under MediaPipe's visibility threshold
    np.save(rec / "output_data" / "raw_data" / ARRAY, data)
    np.save(rec / "output_data" / "raw_data" / ARRAY.replace("mediapipe", "charuco"), data[..., :2])
    return rec, truth, data


def _fuse(*sources: Path, out: Path):
    args = ["fuse", *map(str, sources), "--fps", str(FPS), "--method", "none", "--out", str(out)]
    return CliRunner().invoke(app, args)


def _triangulated(out: Path) -> torch.Tensor:
    lines = (out / "capture_triangulated.csv").read_text().splitlines()[2:]
    got = torch.full((40, SKEL.num_joints, 3), torch.nan, dtype=torch.float64)
    for line in lines:
        f, joint, *xyz = line.split(",")
        got[int(f), SKEL.index(joint)] = torch.tensor([float(x) for x in xyz]).double()
    return got


def test_a_recording_folder_fuses_as_it_is(recording, tmp_path: Path) -> None:
    rec, truth, _ = recording
    rig, sources = discover_project(rec)
    assert rig.name.endswith("_camera_calibration.toml") and [s.name for s in sources] == [ARRAY]
    run = _fuse(rec, out=tmp_path / "out")
    assert run.exit_code == 0, run.output
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["layout"] == "blazepose" and report["camera_order"] == "verified by reprojection"
    got = _triangulated(tmp_path / "out")
    assert got.shape == truth.shape
    err = (got - truth).norm(dim=-1)
    limbs = [SKEL.index(j) for j in ("lelb", "rwri", "lkne", "rank", "root", "neck")]
    assert float(err[:, limbs].nanmedian()) < 10.0  # mm: BlazePose's body read by name
    assert torch.isfinite(got[9, SKEL.index("lwri")]).all()  # three cameras still see it
    # the array given beside the rig: the same capture
    again = _fuse(rig, sources[0], out=tmp_path / "again")
    assert again.exit_code == 0, again.output
    assert torch.equal(_triangulated(tmp_path / "again").nan_to_num(-1), got.nan_to_num(-1))


def test_cameras_out_of_the_rigs_order_are_caught(recording, tmp_path: Path) -> None:
    rec, _, data = recording
    swapped = tmp_path / ARRAY
    np.save(swapped, data[[0, 2, 1, 3]])
    rig = rec / "recording_15_22_35_camera_calibration.toml"
    run = _fuse(rig, swapped, out=tmp_path / "out")
    assert run.exit_code == 2 and "look out of the rig's camera order" in run.output, run.output
    assert f"{ARRAY} camera 2 {ARRAY} camera 1" in run.output.replace("\n", "")


def test_a_recording_without_one_calibration_or_one_array_names_them(
    recording, tmp_path: Path
) -> None:
    rec, _, data = recording
    bare = tmp_path / "bare"
    (bare / "output_data" / "raw_data").mkdir(parents=True)
    assert discover_project(bare) is None  # nothing tracked: not a FreeMoCap recording
    np.save(bare / "output_data" / "raw_data" / ARRAY, data)
    run = _fuse(bare, out=tmp_path / "out")
    assert run.exit_code == 2 and "0 calibration .toml files" in run.output, run.output
    (bare / "output_data" / "yolo" / "raw_data").mkdir(parents=True)
    yolo = bare / "output_data" / "yolo" / "raw_data" / ARRAY.replace("mediapipe", "yolo")
    np.save(yolo, data[..., :17, :2])
    with pytest.raises(ValueError, match=r"2 trackers' 2D arrays \(\['raw_data/mediapipe"):
        discover_project(bare)


def test_fuse_capture_sends_a_file_to_fuse_people(recording) -> None:
    from fusepose.capture import fuse_capture
    from fusepose.capture.sources import fuse_people

    rec, truth, _ = recording
    rig, (array,) = discover_project(rec)
    with pytest.raises(ValueError, match=r"pixelXY\.npy is a file: .*sources\.fuse_people"):
        fuse_capture(rig, [array], fps=FPS, method="none")
    (result,) = fuse_people(rig, [array], fps=FPS, method="none").values()
    assert result.diagnostics["layout"] == "blazepose" and result.triangulated.shape == truth.shape


@pytest.mark.parametrize(
    "name, scale, extra",
    [
        ("timestamps/unix_synced_timestamps.csv", 1.0, ",timestamp"),  # earlier versions: s
        ("recording_15_22_35_timestamps.csv", 1e9, ",timestamp_mean"),  # later ones, in ns
    ],
)
def test_the_frame_rate_from_freemocaps_timestamps(
    recording, tmp_path: Path, name: str, scale: float, extra: str
) -> None:
    """FreeMoCap writes every camera's frame times: the rate follows (no ``--fps``), said on
    stderr; ``-1`` where a camera has no frame; cameras at different rates are an error."""
    rec, truth, _ = recording
    copy = tmp_path / rec.name
    shutil.copytree(rec, copy)
    g = np.random.default_rng(3)
    T = truth.shape[0]
    times = 1.7e9 + np.arange(T)[:, None] / FPS + g.normal(0, 0.002, (T, 4))
    times[7, 2] = -1 / scale  # camera 2 has no frame 7
    path = copy / "synchronized_videos" / name
    path.parent.mkdir(parents=True)
    rows = [f"{i}{',' + repr(float(times[i].mean() * scale)) if extra else ''}," + ",".join(
        repr(float(v * scale)) for v in times[i]) for i in range(T)]  # fmt: skip
    path.write_text(f"{extra},Cam0,Cam1,Cam2,Cam3\n" + "\n".join(rows) + "\n")
    rate = freemocap_frame_rate(copy)
    assert rate is not None and abs(rate[0] - FPS) < 0.01 * FPS and str(path) in rate[1]
    args = ["fuse", str(copy), "--method", "none", "--out", str(tmp_path / "out")]
    run = CliRunner().invoke(app, args)
    assert run.exit_code == 0, run.output
    assert f"fps {rate[0]:g} from the timestamps of {path}" in run.output.replace("\n", "")
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["fps"] == pytest.approx(rate[0])
    text = path.read_text().splitlines()
    text[1:] = [
        ",".join(line.split(",")[:-1] + [str(float(line.split(",")[-1]) * 2)]) for line in text[1:]
    ]
    path.write_text("\n".join(text) + "\n")  # camera 3 at half the rate
    with pytest.raises(ValueError, match=r"timestamps\.csv: the cameras run at different rates"):
        freemocap_frame_rate(copy)


def test_malformed_timestamps_name_file_line_and_column(tmp_path: Path) -> None:
    folder = tmp_path / "rec" / "synchronized_videos" / "timestamps"
    folder.mkdir(parents=True)
    path = folder / "unix_synced_timestamps.csv"
    rows = [f"{i},{1.7e9 + i / 30!r},{1.7e9 + i / 30!r}" for i in range(12)]
    rows[3] = "3,1700000000.1,x"
    path.write_text(",Cam0,Cam1\n" + "\n".join(rows) + "\n")
    with pytest.raises(FormatError, match=r"unix_synced_timestamps\.csv:5:3: not a number: 'x'"):
        freemocap_frame_rate(tmp_path / "rec")
    path.write_text(
        ",Cam0,Cam1\n"
        + "\n".join(r for r in [f"{i},{i / 30!r},{i / 30!r}" for i in range(4)])
        + "\n"
    )
    with pytest.raises(FormatError, match=r"csv:1:2: camera 'Cam0' has 4 timestamps, too few"):
        freemocap_frame_rate(tmp_path / "rec")
