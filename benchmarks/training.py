"""Training throughput: fusion-only AdaDeepFuse on the CPU, end-to-end images/s on a GPU.

    .venv/bin/python benchmarks/training.py [--batch 256] [--steps 20] [--threads 0]
                                            [--e2e-samples 4] [--e2e-steps 10]

1. Fusion-only (CPU): samples/s of one full training step of the engine (IK, AdaFuse, FK, Eq. 8
   loss, backward, clipping, Adam) on a batch of ``--batch`` samples, against the plain
   reference: the same model and optimiser fed one sample at a time (per-sample forward and
   backward, gradients accumulated over the same batch, one Adam step). Both see the same data.
2. End-to-end (CUDA only; skipped with a message otherwise): images/s of a training step of
   :class:`~fusepose.models.FusePoseNet` with ResNet-50 and ResNet-152 at 320 x 320, 4 views,
   with and without mixed precision (float16 autocast on the encoder + GradScaler).
"""

from __future__ import annotations

import argparse
import time

import torch

from fusepose.data.samples import CropSamples
from fusepose.data.synthetic.random_poses import corrupt, synthetic_poses
from fusepose.data.synthetic.rig import studio_rig
from fusepose.models import AdaDeepFuse, FusePoseNet
from fusepose.models.losses import adadeepfuse_loss
from fusepose.skeleton import Skeleton


def _fusion_step(model, opt, batch, sk, per_sample: bool) -> None:
    opt.zero_grad(set_to_none=True)
    n = batch["pose_gt"].shape[0]
    chunks = [slice(i, i + 1) for i in range(n)] if per_sample else [slice(0, n)]
    for sl in chunks:
        r = model(
            batch["pose_vis"][sl],
            batch["imu_rotations"][sl],
            batch["imu_valid"][sl],
            batch["rest_pose"][sl],
        )
        loss = adadeepfuse_loss(
            r.pose, r.local_rotations, batch["pose_gt"][sl], batch["rest_pose"][sl], sk
        ).total
        (loss * (1.0 / len(chunks))).backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()


def bench_fusion(batch_size: int, steps: int) -> None:
    sk = Skeleton.preset("totalcapture16")
    g = torch.Generator().manual_seed(0)
    data = corrupt(synthetic_poses(batch_size, sk, g), sk, g)
    rates = {}
    for name, per_sample, n_steps in (
        ("batched (engine)", False, steps),
        ("per-sample loop (reference)", True, max(1, steps // 10)),
    ):
        torch.manual_seed(0)
        model = AdaDeepFuse(sk, sk.rest_pose())
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        _fusion_step(model, opt, data, sk, per_sample)  # warm-up
        t0 = time.perf_counter()
        for _ in range(n_steps):
            _fusion_step(model, opt, data, sk, per_sample)
        rates[name] = batch_size * n_steps / (time.perf_counter() - t0)
    ref = rates["per-sample loop (reference)"]
    print(f"\nFusion-only training, CPU, {torch.get_num_threads()} threads, batch {batch_size}")
    print(f"{'method':30s} {'samples/s':>12} {'ratio':>8}")
    for name, rate in rates.items():
        print(f"{name:30s} {rate:12.0f} {rate / ref:8.1f}")


def _e2e_rate(depth: int, amp: bool, images, P, batch, sk, steps: int) -> float:
    """Images/s of training steps of FusePoseNet (ResNet-``depth``) on one fixed batch."""
    torch.manual_seed(0)
    net = FusePoseNet(sk, sk.rest_pose(), depth=depth, pretrained=None, amp=amp).to(images.device)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    scaler = torch.amp.GradScaler("cuda", enabled=amp)

    def step() -> None:
        out = net(images, P, batch["imu_rotations"], batch["imu_valid"], batch["rest_pose"])
        loss = adadeepfuse_loss(
            out.pose, out.local_rotations, batch["pose_gt"], batch["rest_pose"], sk
        ).total
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()

    for _ in range(3):
        step()
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    torch.cuda.synchronize()
    return images.shape[0] * images.shape[1] * steps / (time.perf_counter() - t0)


def bench_end_to_end(samples: int, steps: int) -> None:
    if not torch.cuda.is_available():
        print("\nEnd-to-end images/s: skipped (needs CUDA; this machine has none)")
        return
    device = torch.device("cuda")
    sk = Skeleton.preset("totalcapture16")
    g = torch.Generator().manual_seed(0)
    d = corrupt(synthetic_poses(samples, sk, g), sk, g)
    crops = CropSamples(d, studio_rig(), 320, sk).__getitems__(list(range(samples)))
    batch = {k: v.to(device) for k, v in d.items()}
    images, P = crops["images"].to(device), crops["projections"].to(device)
    print(
        f"\nEnd-to-end training, {torch.cuda.get_device_name()}, {samples} samples x 4 views, "
        "320 x 320"
    )
    print(f"{'backbone':10s} {'precision':>10} {'images/s':>10} {'ratio':>7}")
    for depth in (50, 152):
        base = None
        for amp in (False, True):
            rate = _e2e_rate(depth, amp, images, P, batch, sk, steps)
            base = base or rate
            print(
                f"ResNet-{depth:<3d} {'fp16 AMP' if amp else 'fp32':>10} {rate:10.1f} "
                f"{rate / base:7.2f}"
            )
            torch.cuda.empty_cache()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    ap.add_argument("--e2e-samples", type=int, default=4)
    ap.add_argument("--e2e-steps", type=int, default=10)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    bench_fusion(args.batch, args.steps)
    bench_end_to_end(args.e2e_samples, args.e2e_steps)


if __name__ == "__main__":
    main()
