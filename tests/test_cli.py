"""run_stage: the one-line error, exit status 2, and the log beside the metrics."""

import sys

import pytest

from ktrl.cli import run_stage, stage_name
from ktrl.errors import KtError


def _progress_then_lines(argv):
    print("starting")
    sys.stderr.write("bar  10%\rbar  50%\rbar 100%\n")
    sys.stderr.write("no newline at the end")


def test_the_log_holds_whole_lines_as_a_terminal_shows_them(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DVC_STAGE", "collect_memory@source")
    run_stage(_progress_then_lines, [], log_dir=tmp_path)
    raw = (tmp_path / "collect_memory-source.log").read_bytes()
    assert b"\r" not in raw
    log = raw.decode().splitlines()
    assert log[0].startswith("== ")
    assert log[1:] == ["starting", "bar 100%", "no newline at the end"]
    assert "bar  10%\rbar  50%" in capsys.readouterr().err  # the terminal still gets every redraw
    assert sys.stdout is not None and not hasattr(sys.stdout, "log")  # the real streams are back


def test_an_error_is_one_line_exit_2_and_logged(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DVC_STAGE", "evaluate")

    def bad(argv):
        raise KtError("params.yaml: evaluate.games: must be >= 1, got 0")

    with pytest.raises(SystemExit) as e:
        run_stage(bad, [], log_dir=tmp_path)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err == "error: params.yaml: evaluate.games: must be >= 1, got 0\n"
    assert (tmp_path / "evaluate.log").read_text().splitlines()[-1] == err.strip()


def test_a_crash_leaves_its_traceback_in_the_log(tmp_path, monkeypatch):
    monkeypatch.setenv("DVC_STAGE", "train_source")

    def crash(argv):
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        run_stage(crash, [], log_dir=tmp_path)
    text = (tmp_path / "train_source.log").read_text()
    assert "Traceback" in text and "RuntimeError: boom" in text


def test_runs_append_and_the_name_falls_back_to_the_script(tmp_path, monkeypatch):
    monkeypatch.delenv("DVC_STAGE", raising=False)
    monkeypatch.setattr(sys, "argv", ["stages/finetune.py"])
    assert stage_name() == "finetune"
    run_stage(lambda argv: print("one"), [], log_dir=tmp_path)
    run_stage(lambda argv: print("two"), [], log_dir=tmp_path)
    lines = (tmp_path / "finetune.log").read_text().splitlines()
    assert [x for x in lines if not x.startswith("== ")] == ["one", "two"]
    assert sum(x.startswith("== ") for x in lines) == 2
