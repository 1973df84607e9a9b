"""Fixture trees in the exact on-disk formats of Total Capture and Human3.6M, written from FK
motion by the tests themselves (never real dataset files).

Total Capture: a 21-joint Vicon skeleton (y up, inches) moved by smooth random rotations of the
hips, neck and limbs (trunk and clavicles held, so that every totalcapture16 bone is rigid and
the BVH's rest lengths are exact); the ground-truth files, the IMU files (each reading the inverse
of Eq. 5 for random offsets) and a BVH of the rest bones, spread over two capitalisations and
trees as the official archives are.

Human3.6M: FK motion on ``human36m17`` per subject, written as the learnable-triangulation labels
``.npy`` (keypoints in MPII order, cameras, boxes from those cameras) or as VideoPose3D's
``data_3d_h36m.npz`` (32 joints, metres), and optionally the ``processed/`` JPEG images.
Predictions files (``--predictions``) of both are the truth with noise on the limb joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from fusepose.data.protocols import TOTALCAPTURE
from fusepose.rotations import quat_apply, quat_canonical, quat_conj, quat_mul, rotvec_to_quat

VICON = [  # name, parent, offset (inches, y up, facing +z: the subject's right is -x)
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("Spine", "Hips", (0.0, 3.5, 0.0)),
    ("Spine1", "Spine", (0.0, 3.0, 0.2)),
    ("Spine2", "Spine1", (0.0, 3.0, 0.0)),
    ("Spine3", "Spine2", (0.0, 3.0, -0.2)),
    ("Neck", "Spine3", (0.0, 3.5, 0.0)),
    ("Head", "Neck", (0.0, 4.0, 0.5)),
    ("RightShoulder", "Spine3", (-1.2, 2.5, 0.0)),
    ("RightArm", "RightShoulder", (-5.5, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (-11.0, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-9.5, 0.0, 0.0)),
    ("LeftShoulder", "Spine3", (1.2, 2.5, 0.0)),
    ("LeftArm", "LeftShoulder", (5.6, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (11.2, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (9.4, 0.0, 0.0)),
    ("RightUpLeg", "Hips", (-3.6, -0.5, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -17.0, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -16.5, 0.0)),
    ("LeftUpLeg", "Hips", (3.6, -0.5, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -17.2, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -16.4, 0.0)),
]
NAMES = [v[0] for v in VICON]
MOVING = {
    "Hips",
    "Neck",
    "RightArm",
    "RightForeArm",
    "LeftArm",
    "LeftForeArm",
    "RightUpLeg",
    "RightLeg",
    "LeftUpLeg",
    "LeftLeg",
    "RightHand",
    "LeftHand",
    "RightFoot",
    "LeftFoot",
}
SENSORS = {  # Xsens sensor -> the Vicon segment it sits on
    "Head": "Head",
    "Sternum": "Spine3",
    "Pelvis": "Hips",
    "L_UpArm": "LeftArm",
    "R_UpArm": "RightArm",
    "L_LowArm": "LeftForeArm",
    "R_LowArm": "RightForeArm",
    "L_UpLeg": "LeftUpLeg",
    "R_UpLeg": "RightUpLeg",
    "L_LowLeg": "LeftLeg",
    "R_LowLeg": "RightLeg",
    "L_Foot": "LeftFoot",
    "R_Foot": "RightFoot",
}


def _unit(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True)


@dataclass
class TcMotion:
    """The fixture's truth for one sequence (Vicon axes, inches; T frames)."""

    positions: torch.Tensor  # (T, 21, 3)
    orientations: torch.Tensor  # (T, 21, 4) xyzw local->world
    q_sensor: torch.Tensor  # (T, 13, 4) xyzw
    q_ref: torch.Tensor  # (13, 4)
    q_bone: torch.Tensor  # (13, 4)
    acc: torch.Tensor  # (T, 13, 3)


def tc_motion(frames: int, seed: int) -> TcMotion:
    """FK of smooth random motion on :data:`VICON` and the IMU readings of its 13 segments."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(frames, dtype=torch.float64) / 60.0
    J = len(VICON)
    freq = 0.3 + 1.2 * torch.rand(J, 3, generator=g, dtype=torch.float64)
    phase = 2 * math.pi * torch.rand(J, 3, generator=g, dtype=torch.float64)
    amp = 0.5 * torch.rand(J, 3, generator=g, dtype=torch.float64)
    rotvec = amp * torch.sin(2 * math.pi * freq * t[:, None, None] + phase)
    moving = torch.tensor([n in MOVING for n in NAMES], dtype=torch.float64)
    rotvec = rotvec * moving[:, None]
    rotvec[:, 0, 1] += 0.8 * t  # the subject turns
    L = rotvec_to_quat(rotvec)
    offsets = torch.tensor([v[2] for v in VICON], dtype=torch.float64)
    root = torch.stack([10 * torch.sin(t), 38.0 + torch.sin(3 * t), 20 * t], dim=-1)
    G, P = [None] * J, [None] * J
    for j, (_, parent, _) in enumerate(VICON):
        if parent is None:
            G[j], P[j] = L[:, j], root
        else:
            p = NAMES.index(parent)
            G[j] = quat_mul(G[p], L[:, j])
            P[j] = P[p] + quat_apply(G[p], offsets[j].expand(frames, 3))
    G = quat_canonical(torch.stack(G, 1))
    P = torch.stack(P, 1)
    K = len(SENSORS)
    q_ref = quat_canonical(_unit(torch.randn(K, 4, generator=g, dtype=torch.float64)))
    q_bone = quat_canonical(_unit(torch.randn(K, 4, generator=g, dtype=torch.float64)))
    seg = G[:, [NAMES.index(s) for s in SENSORS.values()]]
    q_sensor = quat_canonical(quat_mul(quat_mul(quat_conj(q_ref), seg), q_bone))
    acc = torch.randn(frames, K, 3, generator=g, dtype=torch.float64)
    return TcMotion(P, G, q_sensor, q_ref, q_bone, acc)


def _num(v: float, k: int) -> str:
    """Numbers as the real files hold them: plain decimals, some integers and exponents."""
    if k % 7 == 0 and float(v).is_integer():
        return str(int(v))
    if k % 5 == 0:
        return f"{v:.12e}"
    return f"{v:.12f}"


def gt_text(names: list[str], values: np.ndarray) -> str:
    """A ``gt_skel_gbl_*.txt``: tab-separated header with a trailing tab, cells of
    space-separated numbers, each line ending with a tab, a final empty line."""
    lines = ["\t".join(names) + "\t"]
    k = 0
    for row in values:
        cells = []
        for cell in row:
            cells.append(" ".join(_num(float(v), k + i) for i, v in enumerate(cell)))
            k += 1
        lines.append("\t".join(cells) + "\t")
    return "\n".join(lines) + "\n\n"


def sensors_text(motion: TcMotion, aux: bool) -> str:
    T, K = motion.q_sensor.shape[:2]
    out = [f"{K}\t{T}"]
    names = list(SENSORS)
    for f in range(T):
        out.append(str(f + 1))
        for k in range(K):
            x, y, z, w = (float(v) for v in motion.q_sensor[f, k])
            vals = [w, x, y, z, *(float(v) for v in motion.acc[f, k])]
            if aux:
                vals += [0.01 * (f + k), -0.02, 0.03, 0.4, 0.1, -0.3]
            out.append(names[k] + "\t" + "\t".join(f"{v:.12f}" for v in vals))
    return "\n".join(out) + "\n"


def offsets_text(q: torch.Tensor) -> str:
    out = [str(q.shape[0])]
    for name, row in zip(SENSORS, q, strict=True):
        out.append(name + " " + " ".join(f"{float(v):.12f}" for v in row))
    return "\n".join(out) + "\n"


def bvh_rest_text() -> str:
    """A BVH of the Vicon rest skeleton (inches), two frames."""
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(VICON):
        children.setdefault(parent, []).append(i)
    out = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        name, parent, off = VICON[i]
        pad = "\t" * depth
        out.append(pad + ("ROOT " if parent is None else "JOINT ") + name)
        out.append(pad + "{")
        out.append(pad + "\tOFFSET " + " ".join(f"{v:.6f}" for v in off))
        ch = (
            "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
            if parent is None
            else "3 Zrotation Xrotation Yrotation"
        )
        out.append(pad + "\tCHANNELS " + ch)
        kids = children.get(name, [])
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            out.extend(
                [pad + "\tEnd Site", pad + "\t{", pad + "\t\tOFFSET 0.0 1.0 0.0", pad + "\t}"]
            )
        out.append(pad + "}")

    emit(0, 0)
    n = 3 + 3 * len(VICON)
    out += ["MOTION", "Frames: 2", "Frame Time: 0.0166667"]
    out += [" ".join(["0.000000"] * n)] * 2
    return "\n".join(out) + "\n"


def calibration_text(num_cameras: int = 8) -> str:
    """``calibration.cal`` of a ring of cameras around the origin (Vicon axes, metres)."""
    lines = [f"{num_cameras} 1"]
    for i in range(num_cameras):
        a = 2 * math.pi * i / num_cameras
        eye = np.array([4.0 * math.sin(a), 1.8, 4.0 * math.cos(a)])  # y up
        fwd = -eye + np.array([0.0, 1.0, 0.0])
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        R = np.stack([right, down, fwd])
        t = -R @ eye
        lines += [
            "0 1079 0 1919",
            f"{1500 + 10 * i} {1500 + 10 * i} 959.5 539.5",
            f"{-0.01 * (i + 1):.6f}",
        ]
        lines += [" ".join(f"{v:.12f}" for v in row) for row in R]
        lines.append(" ".join(f"{v:.12f}" for v in t))
    return "\n".join(lines) + "\n"


@dataclass
class TcTree:
    root: Path
    truth: dict = field(default_factory=dict)  # (subject, sequence) -> TcMotion
    gt_frames: dict = field(default_factory=dict)


TEST_SEQUENCES = TOTALCAPTURE.test_sequences
TRAIN_SEQUENCES = TOTALCAPTURE.train_sequences


def write_tc_tree(
    root: Path,
    subjects=(1, 2, 3, 4, 5),
    sequences=TEST_SEQUENCES,
    train: bool = False,
    gt_frames: int = 40,
    imu_extra: int = 3,
) -> TcTree:
    """A Total Capture tree: ``S<n>/<Seq>/gt_*.txt`` (Vicon tree, capitalised) and
    ``s<n>/...`` (IMU tree, lower case); the IMU stream is ``imu_extra`` frames longer than
    the ground truth (the two start together)."""
    tree = TcTree(root)
    root.mkdir(parents=True, exist_ok=True)
    (root / "calibration.cal").write_text(calibration_text())
    seqs = list(sequences) + (list(TRAIN_SEQUENCES) if train else [])
    for s in subjects:
        for i, seq in enumerate(seqs):
            if seq in TRAIN_SEQUENCES and s > 3:
                continue
            m = tc_motion(gt_frames + imu_extra, seed=100 * s + i)
            tree.truth[(s, seq)] = m
            tree.gt_frames[(s, seq)] = gt_frames
            cap = seq.capitalize()
            vicon = root / "vicon" / f"S{s}" / cap
            vicon.mkdir(parents=True, exist_ok=True)
            pos = m.positions[:gt_frames].numpy()
            ori = m.orientations[:gt_frames].numpy()
            (vicon / "gt_skel_gbl_pos.txt").write_text(gt_text(NAMES, pos))
            (vicon / "gt_skel_gbl_ori.txt").write_text(gt_text(NAMES, ori))
            (vicon / f"{cap}_BlenderZXY_YmZ.bvh").write_text(bvh_rest_text())
            imu = root / "imu" / f"s{s}"
            imu.mkdir(parents=True, exist_ok=True)
            aux = (s + i) % 2 == 0
            name = f"{seq}_Xsens_AuxFields.sensors" if aux else f"s{s}_{seq}_Xsens.sensors"
            (imu / name).write_text(sensors_text(m, aux))
            (imu / f"s{s}_{seq}_calib_imu_ref.txt").write_text(offsets_text(m.q_ref))
            (imu / f"s{s}_{seq}_calib_imu_bone.txt").write_text(offsets_text(m.q_bone))
    return tree


# ---------------------------------------------------------------------------- Human3.6M
H36M_SUBJECTS = ("S1", "S5", "S6", "S7", "S8", "S9", "S11")
H36M_CAMERAS = ("54138969", "55011271", "58860488", "60457274")
H36M_ACTIONS = ("Directions-1", "Directions-2", "Greeting-2", "Walking-1")


def h36m_motion(frames: int, seed: int, scale: float = 1.0) -> torch.Tensor:
    """``(T, 17, 3)`` mm, z up: FK of smooth random rotations on ``human36m17``, the preset's
    bone lengths times ``scale`` (one subject)."""
    from fusepose.kinematics import forward_kinematics
    from fusepose.skeleton import Skeleton

    sk = Skeleton.preset("human36m17")
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(frames, dtype=torch.float64) / 50.0
    J = sk.num_joints
    freq = 0.3 + torch.rand(J, 3, generator=g, dtype=torch.float64)
    phase = 2 * math.pi * torch.rand(J, 3, generator=g, dtype=torch.float64)
    rotvec = 0.4 * torch.sin(2 * math.pi * freq * t[:, None, None] + phase)
    rotvec[:, sk.root, 2] += 0.5 * t
    lengths = sk.default_bone_lengths(torch.float64) * scale
    root = torch.stack([300 * torch.sin(t), 200 * torch.cos(t), 950 + 0 * t], dim=-1)
    return forward_kinematics(rotvec_to_quat(rotvec), sk.rest_pose(lengths), sk, root)


def _h36m_cameras() -> np.ndarray:
    cams = np.zeros(
        (len(H36M_SUBJECTS), 4),
        dtype=[
            ("R", np.float32, (3, 3)),
            ("t", np.float32, (3, 1)),
            ("K", np.float32, (3, 3)),
            ("dist", np.float32, (5,)),
        ],
    )
    for i in range(len(H36M_SUBJECTS)):
        for k in range(4):
            a = 2 * math.pi * k / 4
            R = np.array(
                [[math.cos(a), -math.sin(a), 0], [0, 0, -1], [math.sin(a), math.cos(a), 0]]
            )
            cams[i, k]["R"] = R
            cams[i, k]["t"] = np.array([[0.0], [1000.0], [5000.0]])
            cams[i, k]["K"] = np.array([[1145.0, 0, 512.0], [0, 1144.0, 515.0], [0, 0, 1]])
            cams[i, k]["dist"] = np.array([-0.2, 0.24, -0.001, -0.0002, -0.002])
    return cams


def h36m_labels(poses: dict, mpii_from_preset) -> dict:
    """The learnable-triangulation labels dict of ``poses`` ((subject, action) -> (T, 17, 3)):
    boxes around the projected joints (margin 1.2), camera 0's box zero (missing) at frame 0."""
    from fusepose.io.rigs import camera_from_h36m

    cams = _h36m_cameras()
    rows = []
    for (s, a), p in poses.items():
        views = [camera_from_h36m(cams[H36M_SUBJECTS.index(s), k]) for k in range(4)]
        for f in range(p.shape[0]):
            boxes = np.zeros((4, 4))
            for k, cam in enumerate(views):
                uv = cam.project(p[f].double()).numpy()
                lo, hi = uv.min(0), uv.max(0)
                c, half = (lo + hi) / 2, (hi - lo) * 0.6
                boxes[k] = [c[1] - half[1], c[0] - half[0], c[1] + half[1], c[0] + half[0]]
            if f == 0:
                boxes[0] = 0
            rows.append(
                (
                    H36M_SUBJECTS.index(s),
                    H36M_ACTIONS.index(a),
                    f,
                    mpii_from_preset(p[f].numpy()),
                    np.round(boxes),
                )
            )
    table = np.array(
        rows,
        dtype=[
            ("subject_idx", np.int8),
            ("action_idx", np.int8),
            ("frame_idx", np.int16),
            ("keypoints", np.float32, (17, 3)),
            ("bbox_by_camera_tlbr", np.int16, (4, 4)),
        ],
    )
    return {
        "subject_names": list(H36M_SUBJECTS),
        "camera_names": list(H36M_CAMERAS),
        "action_names": list(H36M_ACTIONS),
        "cameras": cams,
        "table": table,
    }


def write_h36m_tree(root: Path, frames: int = 24, fmt: str = "labels") -> dict:
    """A Human3.6M root holding the labels ``.npy`` (``fmt="labels"``) or VideoPose3D's
    ``data_3d_h36m.npz`` (``fmt="npz"``); returns (subject, action) -> (T, 17, 3) mm truth."""
    from fusepose.data.human36m import MPII_ORDER, MPII_TO_PRESET, VP3D_TO_PRESET
    from fusepose.skeleton import Skeleton

    names = Skeleton.preset("human36m17").names
    poses = {
        (s, a): h36m_motion(frames, seed=10 * i + k, scale=0.92 + 0.03 * i)
        for i, s in enumerate(H36M_SUBJECTS)
        for k, a in enumerate(H36M_ACTIONS)
    }
    root.mkdir(parents=True, exist_ok=True)
    if fmt == "labels":
        order = [names.index(MPII_TO_PRESET[m]) for m in MPII_ORDER]
        labels = h36m_labels(poses, lambda p: p[order])
        np.save(root / "human36m-multiview-labels-GTbboxes.npy", labels, allow_pickle=True)
    else:
        positions: dict = {}
        for (s, a), p in poses.items():
            full = np.zeros((p.shape[0], 32, 3))
            for j32, name in VP3D_TO_PRESET.items():
                full[:, j32] = p[:, names.index(name)].numpy() / 1000.0
            positions.setdefault(s, {})[a] = full
        np.savez_compressed(root / "data_3d_h36m.npz", positions_3d=positions)
    return poses


LIMB_NOISE_MM = 40.0


def tc_predictions(
    tree: TcTree, path: Path, noise_mm: float = LIMB_NOISE_MM, seed: int = 0
) -> Path:
    """A ``--predictions`` file for every ground-truth frame of ``tree``: the truth (Vicon axes,
    mm, totalcapture16 order) with Gaussian noise on the limb joints the IMUs can correct."""
    from fusepose.data.totalcapture import JOINT_MAP
    from fusepose.skeleton import Skeleton

    sk = Skeleton.preset("totalcapture16")
    idx = [NAMES.index(JOINT_MAP[n]) for n in sk.names]
    limbs = np.isin(
        np.array(sk.names), ["rkne", "rank", "lkne", "lank", "relb", "rwri", "lelb", "lwri"]
    )
    rng = np.random.default_rng(seed)
    subj, seqs, frames, poses = [], [], [], []
    for (s, q), m in tree.truth.items():
        T = tree.gt_frames[(s, q)]
        p = m.positions[:T].numpy()[:, idx] * 25.4
        p = p + rng.normal(0.0, noise_mm, p.shape) * limbs[None, :, None]
        subj += [s] * T
        seqs += [q] * T
        frames += list(range(T))
        poses.append(p)
    np.savez(
        path,
        subject=np.array(subj),
        sequence=np.array(seqs),
        frame=np.array(frames),
        pose3d=np.concatenate(poses),
    )
    return path


def h36m_predictions(
    truth: dict, path: Path, noise_mm: float = LIMB_NOISE_MM, seed: int = 0
) -> Path:
    """A ``--predictions`` file of the Human3.6M fixture (world mm, human36m17 order)."""
    from fusepose.skeleton import Skeleton

    names = Skeleton.preset("human36m17").names
    limbs = np.isin(
        np.array(names), ["RKnee", "RAnk", "LKnee", "LAnk", "RElb", "RWri", "LElb", "LWri"]
    )
    rng = np.random.default_rng(seed)
    subj, seqs, frames, poses = [], [], [], []
    for (s, a), p in truth.items():
        p = p.numpy() + rng.normal(0.0, noise_mm, p.shape) * limbs[None, :, None]
        subj += [int(s[1:])] * len(p)
        seqs += [a] * len(p)
        frames += list(range(len(p)))
        poses.append(p)
    np.savez(
        path,
        subject=np.array(subj),
        sequence=np.array(seqs),
        frame=np.array(frames),
        pose3d=np.concatenate(poses),
    )
    return path


def write_h36m_images(root: Path, truth: dict, size: tuple[int, int] = (80, 60)) -> None:
    """``processed/<S>/<action>/imageSequence/<camera>/img_%06d.jpg`` for every fixture frame
    (frame + 1 in the name), small grey images with a bright band."""
    from fusepose.data.crops import encode_jpeg

    w, h = size
    image = torch.full((3, h, w), 90, dtype=torch.uint8)
    image[:, h // 3 : h // 2] = 230
    data = encode_jpeg(image)
    for (s, a), p in truth.items():
        for cam in H36M_CAMERAS:
            folder = root / "processed" / s / a / "imageSequence" / cam
            folder.mkdir(parents=True, exist_ok=True)
            for f in range(p.shape[0]):
                (folder / f"img_{f + 1:06d}.jpg").write_bytes(data)


def write_video(path: Path, frames: int, size: tuple[int, int] = (96, 54)) -> None:
    """A small MPEG-4 video whose frame ``k`` has brightness ``8 k`` (PyAV)."""
    import av

    w, h = size
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=60)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for k in range(frames):
            img = np.full((h, w, 3), min(8 * k, 255), dtype=np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
