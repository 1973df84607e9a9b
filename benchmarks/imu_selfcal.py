"""IMU self-calibration on synthetic studio captures: time offset, bone directions, KineFuse.

For each motion kind and seed (:func:`fusepose.data.synthetic.imu_capture.unsynced_capture`: 30 s
at 60 fps, a 120 Hz suit up to 1.5 s early, random straps and headings), clean and with 20 % of
the vision frames left/right swapped:

1. :func:`fusepose.imu.estimate_time_offset` -> error in camera frames;
2. :func:`fusepose.imu.calibrate_from_vision` on the readings at that offset -> per bone, the
   median angle between the self-calibrated IMU bone and the IMU bone through the true offsets
   (worst leg bone, worst arm bone);
3. KineFuse MPJPE with the self-calibrated IMUs minus KineFuse with the true offsets (mm).

    python benchmarks/imu_selfcal.py [--seeds 0 1] [--kinds freestyle walking acting]
"""

from __future__ import annotations

import argparse
import sys
import warnings

import torch

from fusepose.data.synthetic.imu_capture import CAMERA_FPS, swap_left_right, unsynced_capture
from fusepose.evaluation.metrics import mpjpe
from fusepose.fusion import kine_fuse
from fusepose.imu import (
    calibrate,
    calibrate_from_vision,
    estimate_time_offset,
    relative_to_rest,
    resample_orientations,
)
from fusepose.rotations import quat_apply, vector_angle

LEGS = ("right_thigh", "right_calf", "left_thigh", "left_calf")


def evaluate(kind: str, seed: int, swaps: float) -> dict:
    s = unsynced_capture(kind, 30.0, seed)
    skel, joints, rest = s.motion.skeleton, s.imu.joints, s.motion.rest_pose()
    pose = swap_left_right(s.pose_vis, skel, swaps, seed + 1) if swaps else s.pose_vis
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        offset = estimate_time_offset(
            s.imu_times, s.imu.q_sensor, s.frame_times, pose, joints, skel
        )
    q = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + offset)
    cal = calibrate_from_vision(q, pose, joints, rest, skel)
    q_true = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + s.offset)
    G_true = relative_to_rest(
        calibrate(q_true, s.imu.true_q_ref, s.imu.true_q_bone), s.imu.q_rest_world
    )
    G = cal.apply(q)
    r = skel.bone_vectors(rest)[list(joints)]
    a = torch.rad2deg(
        vector_angle(
            quat_apply(G, r.expand(*G.shape[:-1], 3)),
            quat_apply(G_true, r.expand(*G.shape[:-1], 3)),
        )
    )
    med = dict(zip(cal.bones, a.nanmedian(0).values.tolist(), strict=True))
    e = float(mpjpe(kine_fuse(pose, G, joints, rest, skel).pose, s.motion.positions))
    e_true = float(mpjpe(kine_fuse(pose, G_true, joints, rest, skel).pose, s.motion.positions))
    return {
        "kind": kind,
        "seed": seed,
        "swaps": swaps,
        "offset_frames": (offset - s.offset) * CAMERA_FPS,
        "legs": max(v for b, v in med.items() if b in LEGS),
        "arms": max(v for b, v in med.items() if b not in LEGS),
        "mpjpe": e,
        "mpjpe_true": e_true,
        "vision": float(mpjpe(pose, s.motion.positions)),
        "warnings": len(caught),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--kinds", nargs="+", default=["freestyle", "walking", "acting"])
    args = parser.parse_args(argv)
    print(
        "| motion | seed | swapped frames | offset error (frames) | worst leg bone (deg) | "
        "worst arm bone (deg) | KineFuse self-cal. (mm) | KineFuse true offsets (mm) | "
        "difference (mm) | vision (mm) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for kind in args.kinds:
        for seed in args.seeds:
            for swaps in (0.0, 0.2):
                r = evaluate(kind, seed, swaps)
                print(
                    f"| {kind} | {seed} | {swaps:.0%} | {r['offset_frames']:+.2f} | "
                    f"{r['legs']:.2f} | {r['arms']:.2f} | {r['mpjpe']:.2f} | "
                    f"{r['mpjpe_true']:.2f} | {r['mpjpe'] - r['mpjpe_true']:+.2f} | "
                    f"{r['vision']:.2f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main(sys.argv[1:])
