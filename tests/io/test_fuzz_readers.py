"""Fuzzing the readers: random truncations, byte flips and numeric substitutions of real
recordings (``../shared/data``, skipped when absent) and of files the test writes itself.

Every outcome must be a parse whose result is usable (finite where it claims to be, cameras
that pass :func:`~fusepose.geometry.cameras.camera_problems`, unit quaternions, increasing
times...) or exactly one :class:`~fusepose.io.errors.FormatError` (BVH: its subclass
:class:`~fusepose.data.bvh.BvhFormatError`) whose message names the file; never another
exception, and never a hang (each case runs under an alarm). The seed is fixed and the count
bounded (``FUSEPOSE_FUZZ_CASES`` per file, 30 by default; more for a deeper local hunt), so the
test is reproducible and takes seconds.
"""

from __future__ import annotations

import json
import math
import os
import random
import re
import signal
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from fusepose.capture.ahrs import read_xio_csv
from fusepose.capture.imu_files import (
    ImuCalibration,
    read_imu_calibration,
    read_imu_csv,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.data.bvh import read_bvh
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.geometry.cameras import camera_problems
from fusepose.io.caliscope import read_caliscope_rig
from fusepose.io.deeplabcut import read_deeplabcut_csv
from fusepose.io.errors import FormatError
from fusepose.io.freemocap import read_freemocap_npy
from fusepose.io.openpose import read_openpose_json
from fusepose.io.qualisys import read_qualisys_rig
from fusepose.io.rigs import read_toml_rig, read_totalcapture_rig, write_toml_rig
from fusepose.io.vicon import read_vicon_rig
from helpers import random_quats
from rig_files import (
    qualisys_camera,
    vicon_camera,
    write_caliscope_array,
    write_caliscope_config,
    write_opencap,
    write_qualisys,
    write_vicon,
)

CASES = int(os.environ.get("FUSEPOSE_FUZZ_CASES", 30))  # mutations per seed file (CI: 30)
SECONDS = 10  # a case taking longer is a hang
SUBSTITUTES = (
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e400",
    "0",
    "-0",
    "1e-320",
    "123456789012345678901234567890",
    "-7",
    "0.5",
    "",
    "1.2.3",
    "true",
    "null",
    "0x10",
)
_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


@contextmanager
def _alarm(seconds: int):
    def hang(signum, frame):
        raise TimeoutError(f"the reader ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _mutations(data: bytes, rng: random.Random, count: int) -> list[tuple[str, bytes]]:
    numbers = list(_NUMBER.finditer(data))
    out = []
    for i in range(count):
        kind = ("truncate", "flip", "number")[i % 3]
        if kind == "truncate":
            cut = rng.randrange(len(data))
            out.append((f"truncate at {cut}", data[:cut]))
        elif kind == "flip":
            at, bit = rng.randrange(len(data)), rng.randrange(1, 256)
            out.append(
                (f"flip byte {at} ^ {bit}", data[:at] + bytes([data[at] ^ bit]) + data[at + 1 :])
            )
        elif numbers:
            m = rng.choice(numbers)
            new = rng.choice(SUBSTITUTES).encode()
            out.append(
                (
                    f"number {m.group().decode()!r} at {m.start()} -> {new.decode()!r}",
                    data[: m.start()] + new + data[m.end() :],
                )
            )
    return out


# ------------------------------------------------------------------ what a usable result is
def _finite(t: torch.Tensor) -> bool:
    return bool(torch.isfinite(t).all())


def _check_bvh(m) -> None:
    assert m.num_frames >= 0 and math.isfinite(m.fps) and m.fps > 0
    assert _finite(m.positions) and _finite(m.rotations) and _finite(m.offsets)
    assert math.isfinite(m.scale_to_mm) and m.scale_to_mm > 0


def _check_cameras(cams) -> None:
    assert cams
    for c in cams:
        assert camera_problems(c) == [], (c.name, camera_problems(c))


def _check_openpose(k: torch.Tensor) -> None:
    assert k.ndim == 3 and k.shape[-1] == 3  # NaN/inf values are documented as missing


def _read_yolo_file(path: Path) -> torch.Tensor:
    """One YOLO label file's people (the folder reader's per-file step)."""
    from fusepose.io import yolo

    return yolo._keypoints(path, yolo._read_file(path), None, (17,))[0]


def _read_opencap_file(path: Path) -> list:
    """One OpenCap calibration pickle as a camera (the folder reader's per-file step)."""
    from fusepose.io import opencap

    return [opencap._camera(path, "Cam0", torch.float64)]


def _read_freemocap_times(path: Path) -> tuple:
    """A FreeMoCap timestamps CSV's frame rate (the file put where a recording holds it)."""
    import shutil

    from fusepose.capture.project_rates import freemocap_frame_rate

    where = path.parent / "recording" / "synchronized_videos" / "timestamps"
    shutil.rmtree(where.parent.parent, ignore_errors=True)
    where.mkdir(parents=True)
    shutil.copy(path, where / "unix_synced_timestamps.csv")
    try:
        return freemocap_frame_rate(where.parent.parent) or (30.0, "none")
    except FormatError as e:  # named by the copy: say it of the file given
        copy = str(where / "unix_synced_timestamps.csv")
        raise FormatError(str(e).replace(copy, str(path))) from None


def _read_bids_samples(path: Path):
    """A BIDS motion samples file read beside the channels and sidecar of its recording."""
    import shutil

    from fusepose.capture.bids_motion import read_bids_motion

    where = path.parent if path.parent.name == "bids" else path.parent / "bids"
    target = where / "sub-01_task-walk_tracksys-imu_motion.tsv"
    if path != target:
        shutil.copy(path, target)
    try:
        return read_bids_motion(target)
    except FormatError as e:  # named by the copy: say it of the file given
        raise FormatError(str(e).replace(str(target), str(path))) from None


def _check_rate(r) -> None:
    assert math.isfinite(r[0]) and 1 <= r[0] <= 1000


def _check_views(views) -> None:
    for v in views:
        assert len(v.frames) == len(v.people)
        for p in v.people:
            assert p.ndim == 3 and p.shape[-1] == 3
            c = p[..., 2]
            assert bool(((c == 0) | ((c == 1) & torch.isfinite(p[..., :2]).all(-1))).all())


def _check_deeplabcut(frames) -> None:
    assert len(frames.frames) == len(frames.people)
    for p in frames.people:
        assert p.ndim == 3 and p.shape[-1] == 3 and _finite(p)


def _check_imu(s) -> None:
    assert _finite(s.times) and bool((s.times.diff() > 0).all())
    q = s.quaternions
    ok = torch.isfinite(q).all(-1)
    assert bool((torch.isnan(q).all(-1) | ok).all())  # a reading is all there or all missing
    assert bool(((q[ok].norm(dim=-1) - 1).abs() < 1e-9).all())


def _check_calibration(c) -> None:
    for q in (c.q_ref, c.q_bone) + (() if c.q_rest is None else (c.q_rest,)):
        assert _finite(q) and float((q.norm(dim=-1) - 1).abs().max()) < 1e-9
    assert len(c.bones) == len(c.q_ref) == len(c.q_bone)


def _check_xio(r) -> None:
    assert _finite(r.times) and bool((r.times.diff() > 0).all())
    assert r.gyro.shape == r.accel.shape == (len(r.times), 3)


READERS: dict[str, tuple[Callable, Callable]] = {
    "bvh": (read_bvh, _check_bvh),
    "toml rig": (read_toml_rig, _check_cameras),
    "cal rig": (read_totalcapture_rig, _check_cameras),
    "caliscope rig": (read_caliscope_rig, _check_cameras),
    "qualisys rig": (read_qualisys_rig, _check_cameras),
    "vicon rig": (read_vicon_rig, _check_cameras),
    "openpose": (read_openpose_json, _check_openpose),
    "yolo": (_read_yolo_file, _check_openpose),
    "freemocap": (read_freemocap_npy, _check_views),
    "deeplabcut h5": (read_deeplabcut_csv, _check_deeplabcut),
    "opencap pickle": (_read_opencap_file, _check_cameras),
    "freemocap timestamps": (_read_freemocap_times, _check_rate),
    "bids motion": (_read_bids_samples, _check_imu),
    "imu csv": (read_imu_csv, _check_imu),
    "calibration": (read_imu_calibration, _check_calibration),
    "xio csv": (read_xio_csv, _check_xio),
}


# ------------------------------------------------------------------ seed files
def _own_files(folder: Path) -> list[tuple[str, Path]]:
    """Small files of every format, written by fusepose's writers (or by hand)."""
    cams = ring_rig(RingRigConfig(num_cameras=2, dist_k1=-0.05), seed=1)
    write_toml_rig(cams, folder / "rig.toml")
    write_caliscope_array(folder / "camera_array.toml", cams)
    write_caliscope_config(folder / "config.toml", cams)
    write_qualisys(folder / "rig.qca.txt", [qualisys_camera(c, c.name, (8, 4)) for c in cams])
    lens = (962.0, 538.0, -3e-8, 2e-15, 0.0)
    write_vicon(
        folder / "rig.xcp", [vicon_camera(c, f"21073{i}", lens) for i, c in enumerate(cams)]
    )
    (folder / "rig.cal").write_text(
        "2 1\n0 1079 0 1919\n1080.5 1081.5 960.2 540.3\n-0.21\n1 0 0\n0 1 0\n0 0 1\n0.1 -0.2 4.5\n"
        "0 1079 0 1919\n1000 1000 950 530\n0.05\n0 0 -1\n0 1 0\n1 0 0\n0 0 5\n"
    )
    g = torch.Generator().manual_seed(0)
    people = [
        {"pose_keypoints_2d": (torch.rand(25 * 3, generator=g) * 900).tolist()} for _ in range(2)
    ]
    (folder / "frame.0001.json").write_text(json.dumps({"version": 1.3, "people": people}))
    kp = " ".join(f"{v:.4f}" for v in (torch.rand(51, generator=g) * 0.9).tolist())
    (folder / "walk_1.txt").write_text(f"0 0.5 0.5 0.2 0.6 {kp} 0.87\n0 0.4 0.5 0.2 0.6 {kp}\n")
    holistic = np.random.default_rng(1).uniform(0, 1000, (2, 3, 553, 3))
    holistic[0, 1, :5] = np.nan
    np.save(folder / "mediapipe_2dData.npy", holistic)
    dlc = _deeplabcut_h5s(folder)
    write_opencap(folder / "opencap", cams)
    stamps = 1.7e9 + np.arange(40)[:, None] / 30 + np.random.default_rng(4).normal(0, 1e-3, (40, 2))
    stamps[3, 1] = -1
    (folder / "timestamps.csv").write_text(
        ",timestamp,Cam0,Cam1\n"
        + "\n".join(f"{i},{r.mean():.6f},{r[0]:.6f},{r[1]:.6f}" for i, r in enumerate(stamps))
        + "\n"
    )
    bids = folder / "bids"
    bids.mkdir()
    head = "name\tcomponent\ttype\ttracked_point\tunits\n"
    rows = [
        f"LeftThigh_{c}\t{c}\tORNT\tLeftThigh\tn/a\n"
        for c in ("quat_x", "quat_y", "quat_z", "quat_w")
    ]
    (bids / "sub-01_task-walk_tracksys-imu_channels.tsv").write_text(head + "".join(rows))
    (bids / "sub-01_task-walk_tracksys-imu_motion.json").write_text('{"SamplingFrequency": 100}')
    quats = random_quats((12,), seed=5).tolist()
    (bids / "sub-01_task-walk_tracksys-imu_motion.tsv").write_text(
        "".join("\t".join(f"{v:.6f}" for v in q) + "\n" for q in quats)
    )
    bones = ("left_forearm", "right_shin")
    t = torch.arange(12, dtype=torch.float64) / 100
    write_imu_csv(folder / "imu.csv", t, bones, random_quats((12, 2), seed=1))
    cal = ImuCalibration(
        bones, random_quats((2,), seed=2), random_quats((2,), seed=3), random_quats((2,), seed=4)
    )
    write_imu_calibration(folder / "calib.toml", cal)
    write_imu_calibration(folder / "calib.json", cal)
    rng = np.random.default_rng(0)
    frames = "\n".join(" ".join(f"{v:.4f}" for v in rng.uniform(-30, 30, 12)) for _ in range(5))
    (folder / "walk.bvh").write_text(
        "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n\tJOINT LeftUpLeg\n\t{\n\t\tOFFSET 10 -5 0\n\t\tCHANNELS "
        "3 Zrotation Xrotation Yrotation\n\t\tJOINT LeftLeg\n\t\t{\n\t\t\tOFFSET 0 -40 0\n\t\t\t"
        "CHANNELS 3 Zrotation Xrotation Yrotation\n\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 -40 "
        "0\n\t\t\t}\n\t\t}\n\t}\n}\nMOTION\nFrames: 5\nFrame Time: 0.0333333\n" + frames + "\n"
    )
    return [
        ("toml rig", folder / "rig.toml"),
        ("cal rig", folder / "rig.cal"),
        ("caliscope rig", folder / "camera_array.toml"),
        ("caliscope rig", folder / "config.toml"),
        ("qualisys rig", folder / "rig.qca.txt"),
        ("vicon rig", folder / "rig.xcp"),
        ("openpose", folder / "frame.0001.json"),
        ("yolo", folder / "walk_1.txt"),
        ("freemocap", folder / "mediapipe_2dData.npy"),
        ("imu csv", folder / "imu.csv"),
        ("calibration", folder / "calib.toml"),
        ("calibration", folder / "calib.json"),
        ("bvh", folder / "walk.bvh"),
        *(("deeplabcut h5", path) for path in dlc),
        ("opencap pickle", folder / "opencap" / "Cam0" / "cameraIntrinsicsExtrinsics.pickle"),
        ("freemocap timestamps", folder / "timestamps.csv"),
        ("bids motion", folder / "bids" / "sub-01_task-walk_tracksys-imu_motion.tsv"),
    ]


def _deeplabcut_h5s(folder: Path) -> list[Path]:
    """DeepLabCut's two ``.h5`` layouts, as pandas writes them (none where it cannot)."""
    try:
        import pandas as pd
        import tables  # noqa: F401 - what pandas writes HDF5 with
    except ModuleNotFoundError:
        return []
    columns = pd.MultiIndex.from_product(
        [["DLC_resnet50"], ["ind1", "ind2"], ["nose", "left_knee"], ["x", "y", "likelihood"]],
        names=["scorer", "individuals", "bodyparts", "coords"],
    )
    table = pd.DataFrame(np.random.default_rng(2).uniform(0, 900, (4, 12)), columns=columns)
    out = []
    for layout in ("table", "fixed"):
        out.append(folder / f"cam_{layout}.h5")
        table.to_hdf(out[-1], key="df_with_missing", format=layout, mode="w")
    return out


def _shared_files(shared: Path, folder: Path) -> list[tuple[str, Path]]:
    """The real recordings (long ones cut to their first lines: the mutations stay varied)."""
    demo = shared / "multiview" / "pose2sim_demo"
    xio = (shared / "imu" / "xio_fusion" / "sensor_data.csv").read_bytes().splitlines(True)
    (folder / "sensor_data.csv").write_bytes(b"".join(xio[:200]))
    return [
        ("bvh", shared / "mocap" / "cmu" / "jumping_jacks_30fps.bvh"),
        ("bvh", shared / "mocap" / "cmu" / "131_01.bvh"),
        ("toml rig", demo / "calibration" / "Calib_qualisys.toml"),
        ("openpose", demo / "pose" / "cam1_json" / "cam01.0000.json"),
        ("xio csv", folder / "sensor_data.csv"),
    ]


def _fuzz(kind: str, source: Path, folder: Path, seed: int) -> list[str]:
    read, check = READERS[kind]
    with _alarm(SECONDS):
        check(read(source))  # the original parses and is usable
    failures = []
    rng = random.Random(seed)
    data = source.read_bytes()
    if kind == "bvh" and len(data) > 200_000:  # 131_01: the hierarchy and 40 frames
        data = b"".join(data.splitlines(True)[: _motion_line(data) + 43])
        data = re.sub(rb"Frames:\s*\d+", b"Frames: 40", data)
    target = folder / f"fuzzed{source.suffix}"
    for what, mutated in _mutations(data, rng, CASES):
        target.write_bytes(mutated)
        try:
            with _alarm(SECONDS), warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # a cut last line: left out, warned
                result = read(target)
        except FormatError as err:
            if str(target) not in str(err) or "\n" in str(err):
                failures.append(f"{what}: the error does not name the file on one line: {err}")
            continue
        except Exception as err:  # noqa: BLE001 - the point of the test
            failures.append(f"{what}: {type(err).__name__}: {err}")
            continue
        try:
            check(result)
        except AssertionError as err:
            failures.append(f"{what}: parsed but not usable: {err}")
    return [f"{kind} {source.name}: {f}" for f in failures]


def _motion_line(data: bytes) -> int:
    return next(i for i, line in enumerate(data.splitlines()) if line.strip() == b"MOTION")


def test_fuzzed_own_files_parse_or_fail_with_one_named_error(tmp_path: Path) -> None:
    failures = []
    for i, (kind, path) in enumerate(_own_files(tmp_path)):
        failures += _fuzz(kind, path, tmp_path, seed=i)
    assert not failures, "\n".join(failures)


def test_fuzzed_shared_recordings_parse_or_fail_with_one_named_error(
    tmp_path: Path, shared_data: Path
) -> None:
    failures = []
    for i, (kind, path) in enumerate(_shared_files(shared_data, tmp_path)):
        failures += _fuzz(kind, path, tmp_path, seed=100 + i)
    assert not failures, "\n".join(failures)
