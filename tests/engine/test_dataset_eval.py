"""``fusepose eval --dataset`` and ``fusepose train`` on fixture-sized Total Capture and
Human3.6M trees written in the exact formats."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from benchmark_fixtures import (
    h36m_predictions,
    tc_predictions,
    write_h36m_tree,
    write_tc_tree,
)
from fusepose.engine.cli import evaluate, train

app = typer.Typer()
app.command("train")(train)
app.command("eval")(evaluate)

FILES = {
    "metrics.json",
    "tables.md",
    "summary.csv",
    "table1.csv",
    "table2.csv",
    "table3.csv",
    "table4.csv",
    "table5.csv",
}


@pytest.fixture(scope="module")
def tc(tmp_path_factory):
    base = tmp_path_factory.mktemp("tc")
    tree = write_tc_tree(base / "root")
    return tree, tc_predictions(tree, base / "pred.npz")


@pytest.fixture(scope="module")
def h36m(tmp_path_factory):
    base = tmp_path_factory.mktemp("h36m")
    truth = write_h36m_tree(base / "root")
    return base / "root", h36m_predictions(truth, base / "pred.npz")


def _eval(*args: str):
    return CliRunner().invoke(app, ["eval", *args])


def test_totalcapture_end_to_end(tc, tmp_path):
    tree, pred = tc
    out = tmp_path / "out"
    r = _eval(
        "--dataset",
        "totalcapture",
        "--root",
        str(tree.root),
        "--predictions",
        str(pred),
        "--thresholds",
        "0,0.25",
        "--out",
        str(out),
    )
    assert r.exit_code == 0, r.output
    for title in ("Table I", "Table II", "Table III", "Table IV", "Table V"):
        assert title in r.output
    assert {p.name for p in out.iterdir()} == FILES
    m = json.loads((out / "metrics.json").read_text())
    for method in ("baseline", "naivefuse", "kinefuse"):
        assert {"mpjpe_mm", "per_sequence", "per_joint", "seen", "unseen"} <= set(m[method])
    assert set(m["kinefuse"]["seen"]) == {"W2", "A3", "FS3", "mean"}
    assert "S5/FS3" in m["kinefuse"]["per_sequence"]
    assert m["info"]["align"] == "start" and m["info"]["stride"] == 8
    # Perfect IMUs (the fixture's own), threshold 0: KineFuse gives the ground truth back.
    assert m["threshold_sweep"]["0"]["kinefuse"] < 1e-3
    assert m["kinefuse"]["mpjpe_mm"] < m["baseline"]["mpjpe_mm"]
    assert set(m["imu_sets"]) == {"limbs8", "upper4", "lower4"}
    assert "Seen W2" in (out / "table1.csv").read_text().splitlines()[0]


def test_align_end_differs_where_streams_differ(tc, tmp_path):
    tree, pred = tc
    results = {}
    for align in ("start", "end"):
        r = _eval(
            "--dataset",
            "totalcapture",
            "--root",
            str(tree.root),
            "--predictions",
            str(pred),
            "--thresholds",
            "0",
            "--align",
            align,
            "--out",
            str(tmp_path / align),
        )
        assert r.exit_code == 0, r.output
        results[align] = json.loads((tmp_path / align / "metrics.json").read_text())
    assert results["end"]["info"]["align"] == "end"
    assert results["start"]["kinefuse"]["mpjpe_mm"] < 1e-3
    assert results["end"]["kinefuse"]["mpjpe_mm"] > 1.0  # IMUs 3 frames off the ground truth


def test_human36m_end_to_end(h36m, tmp_path):
    root, pred = h36m
    out = tmp_path / "out"
    r = _eval(
        "--dataset",
        "human36m",
        "--root",
        str(root),
        "--predictions",
        str(pred),
        "--thresholds",
        "0",
        "--out",
        str(out),
    )
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["kinefuse"]["mpjpe_mm"] < 1e-3
    assert set(m["kinefuse"]["unseen"]) == {"Directions", "Greeting", "Walking", "mean"}
    assert "S9/Greeting" not in m["kinefuse"]["per_sequence"]  # Greeting-2 of S9 is skipped
    assert {p.name for p in out.iterdir()} == FILES


def _truncate_sensors(root):
    path = next((root / "imu" / "s3").glob("*freestyle3*.sensors"))
    path.write_text("\n".join(path.read_text().split("\n")[:40]))
    return f"{path}:41: file ends inside frame 3"


def _non_numeric_cell(root):
    path = root / "vicon" / "S4" / "Acting3" / "gt_skel_gbl_ori.txt"
    lines = path.read_text().split("\n")
    cells = lines[7].split("\t")
    cells[16] = "0.1 0.2 nan? 0.9"
    lines[7] = "\t".join(cells)
    path.write_text("\n".join(lines))
    return f"{path}:8: joint RightLeg: 'nan?' is not a number"


@pytest.mark.parametrize("damage", [_truncate_sensors, _non_numeric_cell])
def test_a_malformed_file_leaves_out_as_it_was(tc, tmp_path, damage):
    import shutil

    tree, pred = tc
    root = tmp_path / "root"
    shutil.copytree(tree.root, root)
    message = damage(root)
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("an earlier report")
    args = ["--dataset", "totalcapture", "--root", str(root), "--predictions", str(pred)]
    r = _eval(*args, "--out", str(out))
    assert r.exit_code == 2
    assert message in " ".join(r.output.split())
    assert [p.name for p in out.iterdir()] == ["metrics.json"]
    assert (out / "metrics.json").read_text() == "an earlier report"


def test_pickle_with_an_object_leaves_nothing_in_out(h36m, tmp_path):
    root, pred = h36m
    bad = tmp_path / "root"
    bad.mkdir()

    class Evil:
        def __reduce__(self):
            return (os.getcwd, ())

    np.save(bad / "human36m-multiview-labels-GTbboxes.npy", {"table": Evil()}, allow_pickle=True)
    out = tmp_path / "out"
    r = _eval(
        "--dataset", "human36m", "--root", str(bad), "--predictions", str(pred), "--out", str(out)
    )
    assert r.exit_code == 2 and "refusing to load it" in r.output
    assert not out.exists()


def test_missing_predictions_are_named(tc, tmp_path):
    tree, pred = tc
    data = dict(np.load(pred))
    keep = data["frame"] != 16
    np.savez(tmp_path / "p.npz", **{k: v[keep] for k, v in data.items()})
    r = _eval(
        "--dataset",
        "totalcapture",
        "--root",
        str(tree.root),
        "--predictions",
        str(tmp_path / "p.npz"),
        "--out",
        str(tmp_path / "out"),
    )
    assert r.exit_code == 2 and "first frame 16" in r.output


SETS = [
    "--set",
    "progress=false",
    "--set",
    "mode=fusion",
    "--set",
    "optim.steps=2",
    "--set",
    "optim.batch_size=16",
    "--set",
    "model.fuse_hidden=16",
    "--set",
    "checkpoint_every=2",
]


def test_train_fusion_on_totalcapture_and_human36m_trees(tmp_path):
    tc_root = tmp_path / "tc"
    write_tc_tree(tc_root, train=True, gt_frames=12)
    r = CliRunner().invoke(
        app,
        [
            "train",
            "-p",
            "totalcapture",
            "--set",
            f"data.root={tc_root}",
            *SETS,
            "-o",
            str(tmp_path / "run_tc"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "mpjpe_kinefuse" in r.output
    h_root = tmp_path / "h36m"
    write_h36m_tree(h_root, fmt="npz", frames=16)
    r = CliRunner().invoke(
        app,
        [
            "train",
            "-p",
            "human36m",
            "--set",
            f"data.root={h_root}",
            *SETS,
            "-o",
            str(tmp_path / "run_h36m"),
        ],
    )
    assert r.exit_code == 0, r.output
    ckpt = next((tmp_path / "run_tc" / "checkpoints").glob("ckpt-*.pt"))
    pred = tc_predictions(write_tc_tree(tmp_path / "tc_eval", gt_frames=12), tmp_path / "p.npz")
    r = _eval(
        "--dataset",
        "totalcapture",
        "--root",
        str(tmp_path / "tc_eval"),
        "--predictions",
        str(pred),
        "--checkpoint",
        str(ckpt),
        "--out",
        str(tmp_path / "out"),
        "--device",
        "cpu",
    )
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "adadeepfuse" in m["methods"] and m["adadeepfuse"]["mpjpe_mm"] > 0


def test_paper_sequence_names_in_predictions(tc, tmp_path):
    tree, pred = tc
    data = dict(np.load(pred))
    short = {"walking2": "W2", "acting3": "A3", "freestyle3": "FS3"}
    data["sequence"] = np.array([short[q] for q in data["sequence"]])
    np.savez(tmp_path / "p.npz", **data)
    args = ["--dataset", "totalcapture", "--root", str(tree.root), "--thresholds", "0"]
    r = _eval(*args, "--predictions", str(tmp_path / "p.npz"), "--out", str(tmp_path / "out"))
    assert r.exit_code == 0, r.output
    assert (
        json.loads((tmp_path / "out" / "metrics.json").read_text())["kinefuse"]["mpjpe_mm"] < 1e-3
    )
