"""``fusepose demo --out``: a folder of the user's is refused before any work, unless
``--overwrite``; the report is written as one set (the transaction is tested in tests/io)."""

from __future__ import annotations

from typer.testing import CliRunner

from fusepose.cli import app
from fusepose.io.folders import MARKER


def test_a_folder_of_the_users_is_refused_before_any_work(tmp_path, monkeypatch):
    import fusepose.demo

    out = tmp_path / "mine"
    out.mkdir()
    (out / "README.md").write_text("my notes")
    (out / "metrics.json").write_text("{}")
    monkeypatch.setattr(fusepose.demo, "build_studio", lambda *a, **k: 1 / 0)  # never reached
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out)])
    assert r.exit_code == 2, r.output
    errors = [x for x in r.output.splitlines() if x.startswith("error: ")]
    assert len(errors) == 1 and str(out) in errors[0] and "--overwrite" in errors[0], r.output
    assert (out / "README.md").read_text() == "my notes"
    assert (out / "metrics.json").read_text() == "{}"
    target = tmp_path / "file"
    target.write_text("x")
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(target)])
    assert r.exit_code == 2 and "is a file" in r.output, r.output


class _Reached(Exception):
    pass


def _reached(*args, **kwargs):
    raise _Reached


def test_overwrite_and_a_fusepose_folder_pass_the_check(tmp_path, monkeypatch):
    import fusepose.demo

    monkeypatch.setattr(fusepose.demo, "build_studio", _reached)  # the work starts: check passed
    out = tmp_path / "mine"
    out.mkdir()
    (out / "README.md").write_text("my notes")
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out), "--overwrite"])
    assert isinstance(r.exception, _Reached), r.output
    (out / "README.md").unlink()
    (out / MARKER).write_text('{"files": []}')  # a report folder fusepose wrote earlier
    (out / "notes.txt").write_text("mine")
    r = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out)])
    assert isinstance(r.exception, _Reached), r.output
