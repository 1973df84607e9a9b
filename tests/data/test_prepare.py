"""``fusepose prepare``: the compact cache, its verification and resumption, crops with their
cameras, and training from it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

import fusepose.data.prepare as prep
from benchmark_fixtures import write_h36m_images, write_h36m_tree, write_tc_tree, write_video
from fusepose.data.crops import cut_crop, gt_box, video_frames
from fusepose.data.prepare import MANIFEST, load_cache, prepare_dataset
from fusepose.engine.cli import evaluate, prepare, train
from fusepose.geometry.cameras import Camera
from helpers import assert_close

app = typer.Typer()
app.command("train")(train)
app.command("prepare")(prepare)
app.command("eval")(evaluate)


def test_video_frames_and_crop_cameras(tmp_path):
    write_video(tmp_path / "v.mp4", 6)
    frames = list(video_frames(tmp_path / "v.mp4"))
    assert len(frames) == 6 and tuple(frames[0].shape) == (3, 54, 96)
    assert abs(float(frames[5].float().mean()) - 40.0) < 4.0  # frame order kept
    K = torch.tensor([[100.0, 0, 47.5], [0, 100.0, 26.5], [0, 0, 1]], dtype=torch.float64)
    cam = Camera(K=K, R=torch.eye(3, dtype=torch.float64), t=torch.tensor([0, 0, 3000.0]).double())
    pose = torch.tensor([[-200.0, -300, 0], [250, 400, 100], [0, 0, 0]], dtype=torch.float64)
    box = gt_box(cam, pose)
    crop, crop_cam = cut_crop(frames[2], cam, box, 32)
    assert tuple(crop.shape) == (3, 32, 32)
    uv = crop_cam.project(pose)
    assert bool(((uv > 0) & (uv < 32)).all())  # the joints lie in the crop, with a margin
    left, top, side = box
    expected = (cam.project(pose) - torch.tensor([left - 0.5, top - 0.5])) * 32 / side - 0.5
    assert_close(uv, expected.double(), 1e-9, "crop pixels")


E2E = [
    *("--set", "progress=false", "--set", "mode=end2end", "--set", "optim.steps=1"),
    *("--set", "optim.batch_size=2", "--set", "model.depth=18", "--set", "model.pretrained=none"),
    *("--set", "model.deconv_layers=1", "--set", "model.deconv_channels=16"),
    *(
        "--set",
        "model.fuse_hidden=16",
        "--set",
        "data.image_size=32",
        "--set",
        "checkpoint_every=1",
    ),
]


def test_human36m_cache_with_crops_and_end2end_step(tmp_path):
    truth = write_h36m_tree(tmp_path / "h36m", frames=9)
    write_h36m_images(tmp_path / "h36m", truth)
    out = tmp_path / "cache"
    r = CliRunner().invoke(
        app,
        [
            "prepare",
            "human36m",
            "--root",
            str(tmp_path / "h36m"),
            "--out",
            str(out),
            "--stride",
            "4",
            "--crops",
            "--image-size",
            "32",
        ],
    )
    assert r.exit_code == 0, r.output
    cache = load_cache(out)
    train_, test = cache["train"], cache["test"]
    assert train_["frame"].tolist()[:3] == [0, 4, 8] and set(train_["subject"]) == {
        "S1",
        "S5",
        "S6",
        "S7",
        "S8",
    }
    assert test["crops"].shape == (len(test["frame"]), 4)
    # The crops' cameras see the ground truth inside the crop.
    P = torch.from_numpy(test["projections"]).double()
    X = torch.cat([torch.from_numpy(test["pose_gt"]).double(), torch.ones(len(P), 17, 1)], -1)
    x = torch.einsum("nvij,nkj->nvki", P, X)
    uv = x[..., :2] / x[..., 2:]
    assert bool(((uv > -1) & (uv < 33)).all())
    # The labels' boxes were used (a tight box: the joints fill the crop), except where a view's
    # box is all zero (frame 0 of camera 0: the margin-1.25 box around the projected joints).
    span = (uv.amax(2) - uv.amin(2)).amax(-1)  # (N, V) longer side of the joints in the crop
    first = torch.from_numpy(test["frame"]) == 0
    assert float(span[~first].min()) > 32 / 1.25 and float(span[first, 0].max()) < 32 / 1.2
    sets = [*E2E, "--set", f"data.root={out}"]
    r = CliRunner().invoke(app, ["train", "-p", "human36m", *sets, "-o", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    # The end-to-end checkpoint evaluated on the cache's crops: its own vision is the baseline.
    ckpt = next((tmp_path / "run" / "checkpoints").glob("ckpt-*.pt"))
    args = ["--dataset", "human36m", "--root", str(out), "--checkpoint", str(ckpt)]
    r = CliRunner().invoke(app, ["eval", *args, "--out", str(tmp_path / "rep"), "--device", "cpu"])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["methods"] == ["baseline", "naivefuse", "kinefuse", "adadeepfuse"]
    assert m["info"]["test_frames"] == len(test["frame"])


def test_human36m_end2end_from_the_raw_images(tmp_path):
    from fusepose.data.human36m import training_splits
    from fusepose.engine.config import override, preset
    from fusepose.skeleton import Skeleton

    root = tmp_path / "h36m"
    truth = write_h36m_tree(root, frames=5)
    write_h36m_images(root, truth)
    cfg = override(preset("human36m"), ["data.image_size=32", f"data.root={root}"]).data
    _, test = training_splits(cfg, "end2end", Skeleton.preset("human36m17"))
    batch = test.__getitems__([0, len(test) - 1])
    assert tuple(batch["images"].shape) == (2, 4, 3, 32, 32)
    X = torch.cat([batch["pose_gt"].double(), torch.ones(2, 17, 1, dtype=torch.float64)], -1)
    x = torch.einsum("bvij,bkj->bvki", batch["projections"].double(), X)
    uv = x[..., :2] / x[..., 2:]
    assert bool(((uv > -1) & (uv < 33)).all())  # the crop cameras see the joints in the crop
    args = ["train", "-p", "human36m", *E2E, "--set", f"data.root={root}"]
    r = CliRunner().invoke(app, [*args, "-o", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output


def test_interrupted_prepare_resumes(tmp_path, monkeypatch):
    write_tc_tree(tmp_path / "tc", train=True, gt_frames=10)
    out = tmp_path / "cache"
    calls = {"n": 0}
    real = prep._npz_bytes

    def failing(arrays):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(arrays)

    monkeypatch.setattr(prep, "_npz_bytes", failing)
    with pytest.raises(KeyboardInterrupt):
        prepare_dataset("totalcapture", tmp_path / "tc", out)
    manifest = json.loads((out / MANIFEST).read_text())
    assert len(manifest["parts"]) == 3 and not manifest["complete"]
    assert not (out / "annotations.npz").exists()
    assert not list(out.rglob("*.tmp"))
    done = {p: p.stat().st_mtime_ns for p in (out / "parts").rglob("*.npz")}
    monkeypatch.setattr(prep, "_npz_bytes", real)
    prepare_dataset("totalcapture", tmp_path / "tc", out)
    assert all(p.stat().st_mtime_ns == t for p, t in done.items())  # not redone
    cache = load_cache(out)
    assert len(cache["train"]["frame"]) == 30 * 10 and len(cache["test"]["frame"]) == 15 * 2
    # A damaged part is detected and redone; a damaged annotations file is refused.
    part = next(iter(done))
    part.write_bytes(b"junk")
    prepare_dataset("totalcapture", tmp_path / "tc", out)
    assert np.load(part, allow_pickle=False)["pose_gt"].shape[1:] == (16, 3)
    (out / "annotations.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="checksum differs"):
        load_cache(out)
    with pytest.raises(ValueError, match="other options"):
        prepare_dataset("totalcapture", tmp_path / "tc", out, stride=2)


def test_eval_from_a_cache_equals_eval_from_the_raw_tree(tmp_path):
    from benchmark_fixtures import tc_predictions

    tree = write_tc_tree(tmp_path / "tc", gt_frames=17)
    pred = tc_predictions(tree, tmp_path / "p.npz")
    prepare_dataset("totalcapture", tmp_path / "tc", tmp_path / "cache", splits=("test",))
    metrics = []
    for root in ("tc", "cache"):
        args = ["--dataset", "totalcapture", "--root", str(tmp_path / root), "--predictions"]
        r = CliRunner().invoke(app, ["eval", *args, str(pred), "--out", str(tmp_path / f"o{root}")])
        assert r.exit_code == 0, r.output
        metrics.append(json.loads((tmp_path / f"o{root}" / "metrics.json").read_text()))
    for method in ("baseline", "naivefuse", "kinefuse"):
        assert abs(metrics[0][method]["mpjpe_mm"] - metrics[1][method]["mpjpe_mm"]) < 1e-3
    r = CliRunner().invoke(
        app,
        [
            "eval",
            "--dataset",
            "totalcapture",
            "--root",
            str(tmp_path / "cache"),
            "--predictions",
            str(pred),
            "--align",
            "end",
            "--out",
            str(tmp_path / "x"),
        ],
    )
    assert r.exit_code == 2 and "prepared with --align start" in r.output


def test_totalcapture_cache_with_video_crops(tmp_path):
    tree = write_tc_tree(tmp_path / "tc", gt_frames=9, imu_extra=0)
    for s, q in tree.truth:
        for cam in (1, 3, 5, 7):
            write_video(tmp_path / "tc" / "video" / f"TC_S{s}_{q}_cam{cam}.mp4", 10)
    out = tmp_path / "cache"
    prepare_dataset(
        "totalcapture", tmp_path / "tc", out, crops=True, image_size=16, splits=("test",)
    )
    cache = load_cache(out)
    test = cache["test"]
    assert not cache["train"]
    assert test["crops"].shape == (15 * 2, 4) and test["projections"].shape == (30, 4, 3, 4)
    assert test["crops"][0, 1].endswith("_cam3.jpg") and (out / test["crops"][0, 1]).is_file()
