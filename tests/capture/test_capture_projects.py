"""``fusepose fuse PROJECT``: the rig and the detections of a Pose2Sim or EasyMocap project folder
found inside it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from synthetic_capture import FPS, SKEL, make_capture
from typer.testing import CliRunner

from fusepose.capture.project_rates import pose2sim_frame_rate
from fusepose.capture.projects import discover_project
from fusepose.cli import app
from fusepose.io.errors import FormatError
from fusepose.io.openpose import read_openpose_json
from fusepose.io.rigs import read_toml_rig
from rig_files import write_easymocap


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("projects")
    (root / "c").mkdir()
    return make_capture(root / "c")["root"]


def _fuse(project: Path, out: Path):
    args = ["fuse", str(project), "--fps", str(FPS), "--method", "none"]
    return CliRunner().invoke(app, [*args, "--layout", ",".join(SKEL.names), "--out", str(out)])


def test_a_pose2sim_project(capture: Path, tmp_path: Path) -> None:
    project = tmp_path / "Session"
    (project / "calibration").mkdir(parents=True)
    shutil.copy(capture / "rig.toml", project / "calibration" / "Calib_scene.toml")
    (project / "calibration" / "Calib.qca.txt").write_text("not a rig\n")  # other files stay
    shutil.copytree(capture / "pose", project / "pose")
    rig, sources = discover_project(project)
    assert rig.name == "Calib_scene.toml" and [s.name for s in sources][:2] == [
        "cam1_json",
        "cam2_json",
    ]
    run = _fuse(project, tmp_path / "out")
    assert run.exit_code == 0, run.output
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["camera_order"].startswith("verified") and report["frames"] > 0
    (project / "calibration" / "board_settings.toml").write_text("[board]\nsquare = 40\n")
    assert discover_project(project)[0].name == "Calib_scene.toml"  # Pose2Sim's Calib*.toml
    shutil.copy(capture / "rig.toml", project / "calibration" / "Calib_other.toml")
    run = _fuse(project, tmp_path / "out2")
    assert run.exit_code == 2 and "3 calibration .toml files" in run.output, run.output


def test_an_easymocap_project(capture: Path, tmp_path: Path) -> None:
    project = write_easymocap(tmp_path / "easymocap", read_toml_rig(capture / "rig.toml"))
    for v, d in enumerate(sorted((capture / "pose").iterdir())):
        cam = project / "annots" / f"{v + 1:02d}"
        cam.mkdir(parents=True)
        for f in sorted(d.glob("*.json")):
            annots = [
                {"personID": i, "keypoints": p.tolist()}
                for i, p in enumerate(read_openpose_json(f))
            ]
            (cam / f"{f.stem.split('.')[-1]}.json").write_text(json.dumps({"annots": annots}))
    run = _fuse(project, tmp_path / "out")
    assert run.exit_code == 0, run.output
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["camera_order"] == "verified by names"  # 01 ~ annots/01
    assert discover_project(tmp_path) is None  # no project: the usual error
    run = _fuse(tmp_path, tmp_path / "out3")
    assert run.exit_code == 2, run.output
    assert "Pose2Sim, EasyMocap or FreeMoCap project folder" in run.output, run.output


def test_a_trial_of_a_pose2sim_batch_session(capture: Path, tmp_path: Path) -> None:
    """Pose2Sim's batch layout: the calibration folder (``Calibration``) beside the trials, the
    trial's synchronised detections (``pose-sync``) taken before its raw ones, as Pose2Sim's
    triangulation takes them."""
    session = tmp_path / "BatchSession"
    (session / "Calibration").mkdir(parents=True)
    shutil.copy(capture / "rig.toml", session / "Calibration" / "Calib_board.toml")
    trial = session / "Trial_1"
    shutil.copytree(capture / "pose", trial / "pose-sync")
    (trial / "pose" / "cam1_json").mkdir(parents=True)  # the raw detections: not these
    (trial / "pose-sync" / "cam1_img").mkdir()  # a folder without 'json' in its name: no camera
    rig, sources = discover_project(trial)
    assert rig == session / "Calibration" / "Calib_board.toml"
    assert [s.parent.name for s in sources] == ["pose-sync"] * 4
    assert [s.name for s in sources] == ["cam1_json", "cam2_json", "cam3_json", "cam4_json"]
    run = _fuse(trial, tmp_path / "out")
    assert run.exit_code == 0, run.output
    assert f"rig {session / 'Calibration' / 'Calib_board.toml'};" in run.output.replace("\n", "")
    assert "detections in pose-sync: cam1_json, cam2_json, cam3_json, cam4_json" in run.output
    (session / "calibration").mkdir()  # two in the session: which is meant is unclear
    with pytest.raises(ValueError, match=r"2 calibration folders \(\['Calibration', 'calib"):
        discover_project(trial)
    (trial / "calibration").mkdir()  # the trial's own comes first, and it holds no rig
    with pytest.raises(ValueError, match=r"Trial_1/calibration: 0 calibration \.toml files"):
        discover_project(trial)


def test_camera_folders_in_their_numbers_order(tmp_path: Path) -> None:
    from fusepose.io.people import camera_folders

    for n in (10, 2, 1, 11):
        (tmp_path / "pose" / f"cam{n}_json").mkdir(parents=True)
    assert [p.name for p in camera_folders(tmp_path / "pose")] == [
        "cam1_json",
        "cam2_json",
        "cam10_json",
        "cam11_json",
    ]
    (tmp_path / "pose" / "extra").mkdir()  # one without a number: by name
    assert camera_folders(tmp_path / "pose")[0].name == "cam10_json"


def _video(path: Path, fps: int) -> None:
    """A 4-frame MPEG-4 video at ``fps`` (PyAV)."""
    av = pytest.importorskip("av")
    import numpy as np

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=fps)
        stream.width, stream.height, stream.pix_fmt = 32, 32, "yuv420p"
        for k in range(4):
            frame = av.VideoFrame.from_ndarray(np.full((32, 32, 3), 40 * k, np.uint8), "rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def test_a_pose2sim_project_states_its_frame_rate(capture: Path, tmp_path: Path) -> None:
    """``[project] frame_rate`` of Pose2Sim's ``Config.toml`` (the trial's over the session's),
    or the videos' rate for ``'auto'``: no ``--fps`` needed, and said on stderr."""
    session = tmp_path / "Session"
    (session / "calibration").mkdir(parents=True)
    shutil.copy(capture / "rig.toml", session / "calibration" / "Calib_board.toml")
    trial = session / "Trial_1"
    shutil.copytree(capture / "pose", trial / "pose")
    (session / "Config.toml").write_text(
        f"[project]\nmulti_person = false\nframe_rate = {FPS}  # fps\nframe_range = []\n"
    )
    assert pose2sim_frame_rate(trial) == (FPS, f"frame_rate {FPS:g} of {session / 'Config.toml'}")
    args = ["fuse", str(trial), "--method", "none", "--layout", ",".join(SKEL.names)]
    run = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert run.exit_code == 0, run.output
    assert f"fps {FPS:g} from frame_rate {FPS:g} of" in run.output
    report = json.loads((tmp_path / "out" / "capture.json").read_text())["diagnostics"]
    assert report["fps"] == FPS
    # --fps against the project's: said, and --fps used
    run = CliRunner().invoke(app, [*args, "--fps", str(2 * FPS), "--out", str(tmp_path / "out2")])
    assert run.exit_code == 0 and f"--fps {2 * FPS:g} given, the project says {FPS:g}" in run.output
    # the trial's own Config.toml first; 'auto': the rate of its videos
    (trial / "Config.toml").write_text("[project]\nframe_rate = 'auto'\n")
    rate, note = pose2sim_frame_rate(trial)
    assert rate is None and "no video in" in note
    run = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out_auto")])
    assert run.exit_code == 2 and "frame_rate 'auto'" in run.output and "--fps" in run.output
    for cam in (1, 2):
        _video(trial / "videos" / f"cam{cam:02d}.mp4", 50)
    rate, note = pose2sim_frame_rate(trial)
    assert rate == 50.0 and "cam01.mp4, cam02.mp4" in note
    _video(trial / "videos" / "cam03.mp4", 30)
    with pytest.raises(ValueError, match=r"videos: the cameras run at different rates"):
        pose2sim_frame_rate(trial)
    (trial / "Config.toml").write_text("[project]\nframe_rate = -60\n")
    with pytest.raises(FormatError, match=r"Trial_1/Config\.toml:2: frame_rate must be a positive"):
        pose2sim_frame_rate(trial)
