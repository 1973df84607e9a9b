"""The clock offset and the clock-rate check on synthetic studio captures whose clocks run at one
rate: how far the offset found is from the truth, and how far apart the first and last thirds'
offsets are (extrapolated to the whole capture: the figure the :class:`ClockDriftWarning` of
:func:`fusepose.imu.estimate_time_offset` compares with one frame). A check of accuracy, not of
speed.

    python benchmarks/imu_clock_rate.py [--seconds 30] [--seeds 0 1 2 3] [--rate-ppm 0]

``--rate-ppm`` runs the IMU clock that much fast instead, to see the warning fire.
"""

from __future__ import annotations

import argparse
import warnings

import torch

from fusepose.data.synthetic.imu_capture import CAMERA_FPS, swap_left_right, unsynced_capture
from fusepose.imu import ClockDriftWarning, estimate_time_offset


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--kinds", nargs="+", default=["freestyle", "walking", "acting"])
    parser.add_argument("--rate-ppm", type=float, default=0.0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(
        "| motion | seed | swapped frames | offset error (frames) "
        "| thirds apart over the capture (frames) | warned |"
    )
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    warned_runs, runs, worst = 0, 0, 0.0
    for kind in args.kinds:
        for seed in args.seeds:
            s = unsynced_capture(kind, args.seconds, seed)
            skel = s.motion.skeleton
            times = s.imu_times * (1.0 + args.rate_ppm * 1e-6)
            for fraction in (0.0, 0.2):
                pose = (
                    swap_left_right(s.pose_vis, skel, fraction, seed + 1)
                    if fraction
                    else s.pose_vis
                )
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    r = estimate_time_offset(
                        times,
                        s.imu.q_sensor,
                        s.frame_times,
                        pose,
                        s.imu.joints,
                        skel,
                        return_details=True,
                    )
                warned = any(issubclass(w.category, ClockDriftWarning) for w in caught)
                span = float(s.frame_times[-1] - s.frame_times[0])
                apart = abs(r.rate_ppm) * 1e-6 * span * CAMERA_FPS
                worst, runs, warned_runs = max(worst, apart), runs + 1, warned_runs + warned
                print(
                    f"| {kind} | {seed} | {fraction:.0%} "
                    f"| {(r.offset_s - s.offset) * CAMERA_FPS:+.2f} | {apart:.2f} "
                    f"| {'yes' if warned else 'no'} |",
                    flush=True,
                )
    print(f"\n{warned_runs} of {runs} runs warned; thirds at most {worst:.2f} frames apart")


if __name__ == "__main__":
    main()
