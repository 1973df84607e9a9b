"""A run folder belongs to one run: a used folder is refused unless resumed (same config but the
step budget) or overwritten, a lock refuses a concurrent run, ``--resume auto`` falls back past a
corrupt newest checkpoint, and the end of a run is always checkpointed."""

from __future__ import annotations

import csv

import pytest

from fusepose.engine import preset, run_training
from fusepose.engine.checkpoint import list_checkpoints, load_checkpoint
from fusepose.engine.config import override
from fusepose.engine.run_folder import RunFolderError, config_differences, lock_run_folder

TINY = [
    "progress=false",
    "data.source=synthetic",
    "optim.steps=4",
    "data.num_train=128",
    "data.num_test=32",
    "optim.batch_size=32",
    "checkpoint_every=2",
    "model.fuse_hidden=16",
    "log_every=1",
]


def _cfg(folder, extra=()):
    return override(preset("studio-quick"), [*TINY, f"output_dir={folder}", *extra])


def _steps(folder):
    with open(folder / "metrics.csv", newline="") as fh:
        return [int(r["step"]) for r in csv.DictReader(fh)]


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_second_run_in_a_used_folder_is_refused_and_changes_nothing(tmp_path):
    run_training(_cfg(tmp_path, ["optim.steps=6"]))
    before = _snapshot(tmp_path)
    with pytest.raises(RunFolderError, match=r"holds an earlier run.*--resume.*--overwrite"):
        run_training(_cfg(tmp_path))
    assert _snapshot(tmp_path) == before


def test_a_folder_of_other_files_is_refused_too(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError, match="notes.txt"):
        run_training(_cfg(tmp_path))
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_overwrite_replaces_the_earlier_run_entirely(tmp_path):
    run_training(_cfg(tmp_path, ["optim.steps=6"]))  # checkpoints 4 and 6, rows 1..6
    result = run_training(_cfg(tmp_path), overwrite=True)
    assert result.step == 4
    assert [p.name for p in list_checkpoints(tmp_path / "checkpoints")] == [
        "ckpt-00000002.pt",
        "ckpt-00000004.pt",
    ]
    assert _steps(tmp_path) == [1, 2, 3, 4]


def test_resume_refuses_a_changed_config_naming_the_fields(tmp_path):
    run_training(_cfg(tmp_path), stop_after=2)
    with pytest.raises(RunFolderError, match=r"optim\.lr.*seed|seed.*optim\.lr"):
        run_training(_cfg(tmp_path, ["optim.lr=0.5", "seed=3"]), resume="auto")
    result = run_training(_cfg(tmp_path, ["optim.steps=6"]), resume="auto")  # a longer budget
    assert result.step == 6
    assert _steps(tmp_path) == [1, 2, 3, 4, 5, 6]


def test_config_differences_ignore_only_the_step_budget_and_the_folder():
    a = _cfg("runs/a")
    b = _cfg("runs/b", ["optim.steps=99", "data.num_views=2", "model.depth=18"])
    assert config_differences(a, b) == ["data.num_views", "model.depth"]


def test_a_locked_folder_is_refused_and_a_stale_lock_is_not(tmp_path):
    with lock_run_folder(tmp_path):
        with pytest.raises(RunFolderError, match="in use by another run"):
            run_training(_cfg(tmp_path))
    # the lock left by a killed run (file present, nobody holding it) does not block
    (tmp_path / ".fusepose-train.lock").write_text("pid 999999\n")
    assert run_training(_cfg(tmp_path)).step == 4
    assert not (tmp_path / ".fusepose-train.lock").exists()


def test_resume_auto_skips_a_corrupt_newest_checkpoint_and_says_so(tmp_path):
    run_training(_cfg(tmp_path, ["optim.steps=6"]), stop_after=4)
    previous, latest = list_checkpoints(tmp_path / "checkpoints")
    latest.write_bytes(latest.read_bytes()[:-100])
    with pytest.warns(UserWarning, match=r"skipped .*ckpt-00000004\.pt.*truncated"):
        resumed = run_training(_cfg(tmp_path, ["optim.steps=6"]), resume="auto")
    assert resumed.step == 6
    assert load_checkpoint(tmp_path / "checkpoints" / "ckpt-00000006.pt")["step"] == 6
    assert _steps(tmp_path) == [1, 2, 3, 4, 5, 6]


def test_checkpoint_every_beyond_the_budget_still_saves_the_end(tmp_path):
    run_training(_cfg(tmp_path, ["checkpoint_every=1000"]))
    assert [p.name for p in list_checkpoints(tmp_path / "checkpoints")] == ["ckpt-00000004.pt"]


def test_a_killed_checkpoint_write_leaves_no_tmp_after_the_resume(tmp_path):
    run_training(_cfg(tmp_path), stop_after=2)
    stale = tmp_path / "checkpoints" / ".ckpt-00000004.pt.x1y2.tmp"  # SIGKILL during the write
    stale.write_bytes(b"half")
    run_training(_cfg(tmp_path), resume="auto")
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "ckpt-00000002.pt",
        "ckpt-00000004.pt",
    ]


# ------------------------------------------------------------------ the train command's errors
def _train_cli(*args: str):
    import typer
    from typer.testing import CliRunner

    from fusepose.engine.cli import train

    app = typer.Typer()
    app.command("train")(train)
    app.command("noop")(lambda: None)
    sets = [a for s in TINY for a in ("--set", s)]
    return CliRunner().invoke(app, ["train", *sets, *args])


def _one_line_error(r, *names: str) -> str:
    assert r.exit_code == 2, r.output
    errors = [x for x in r.output.splitlines() if x.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in r.output, r.output
    for name in names:
        assert name in errors[0], errors[0]
    return errors[0]


def test_train_cli_refuses_a_used_folder_and_overwrites_on_request(tmp_path):
    assert _train_cli("-o", str(tmp_path)).exit_code == 0
    _one_line_error(_train_cli("-o", str(tmp_path)), str(tmp_path), "--overwrite")
    r = _train_cli("-o", str(tmp_path), "--overwrite")
    assert r.exit_code == 0, r.output
    _one_line_error(_train_cli("-o", str(tmp_path), "--resume", "auto", "--set", "seed=5"), "seed")


@pytest.mark.parametrize(
    "bad, named",
    [
        (["--set", "optim.steps=abc"], "optim.steps"),
        (["--set", "optim.lr=fast"], "optim.lr"),
        (["--set", "nonsense=1"], "nonsense"),
    ],
)
def test_train_cli_bad_overrides_are_one_line(tmp_path, bad, named):
    _one_line_error(_train_cli("-o", str(tmp_path / "r"), *bad), named)
    assert not (tmp_path / "r").exists()


def test_train_cli_bad_config_files_are_named(tmp_path):
    binary = tmp_path / "config.json"
    binary.write_bytes(b"\x00\xff\xfe binary")
    _one_line_error(_train_cli("-c", str(binary), "-o", str(tmp_path / "r")), str(binary))
    _one_line_error(_train_cli("-c", str(tmp_path / "nope.json")), "nope.json")
    folder = tmp_path / "dir.json"
    folder.mkdir()
    _one_line_error(_train_cli("-c", str(folder)), str(folder))
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    _one_line_error(_train_cli("-c", str(listed)), str(listed))


def test_train_cli_output_pointing_at_a_file(tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("x")
    _one_line_error(_train_cli("-o", str(target)), str(target))
    assert target.read_text() == "x"
