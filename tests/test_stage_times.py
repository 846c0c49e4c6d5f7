"""The stage timer of `make repro`: each stage's seconds from DVC's own lines."""

import io
import itertools
import json
import subprocess
import sys

from ktrl.stage_times import stage_times, write


def test_stage_times_from_dvc_lines_with_a_skipped_stage(tmp_path):
    lines = ["Stage 'train_source' didn't change, skipping\n",
             "Running stage 'learn_correspondence':\n",
             "> python stages/learn_correspondence.py --q-source models/q_source.pt\n",
             "Running stage 'evaluate':\n",
             "Updating lock file 'dvc.lock'\n"]
    clock = itertools.count(0.0, 10.0).__next__  # 10 s between lines, and to the end
    copied = io.StringIO()
    stages = stage_times(lines, copied, clock)
    assert copied.getvalue() == "".join(lines)
    assert stages == [{"stage": "train_source", "seconds": None, "skipped": True},
                      {"stage": "learn_correspondence", "seconds": 20.0},
                      {"stage": "evaluate", "seconds": 20.0}]
    json_path, md_path = write(stages, tmp_path / "repro_times", "a test machine", (64, 5387.4))
    record, text = json.loads(json_path.read_text()), md_path.read_text()
    assert record["total_seconds"] == 40.0 and record["env_ceiling_steps_per_second"] == 5387
    assert record["env_ceiling_envs"] == 64 and record["exit_status"] == 0
    assert "failed" not in text
    _, md_failed = write(stages, tmp_path / "failed", "a test machine", None, 2)
    assert "It stopped with exit status 2" in md_failed.read_text() and "ceiling" not in md_failed.read_text()
    assert "a test machine; benchmark 64-env ceiling (random actions) 5,387 agent steps/s" in text
    assert "| train_source | skipped | – |" in text and "| **total** | **40.0** | **0.7** |" in text


def test_a_stage_from_the_run_cache_is_timed_as_its_checkout():
    lines = ["Stage 'evaluate' is cached - skipping run, checking out outputs\n",
             "Running stage 'report':\n"]
    stages = stage_times(lines, None, itertools.count(0.0, 5.0).__next__)
    assert stages == [{"stage": "evaluate", "seconds": 5.0, "cached": True},
                      {"stage": "report", "seconds": 5.0}]


def test_the_timer_keeps_the_commands_status_and_writes_nothing_when_nothing_ran(tmp_path):
    def timer(script: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "ktrl.stage_times", str(tmp_path / "t"),
                               "--ceiling-seconds", "0", "--", sys.executable, "-c", script],
                              capture_output=True, text=True, timeout=60)

    up_to_date = timer("print(\"Stage 'a' didn't change, skipping\")")
    assert up_to_date.returncode == 0 and not (tmp_path / "t.json").exists()
    failed = timer("print(\"Running stage 'a':\"); raise SystemExit(3)")
    assert failed.returncode == 3 and "Running stage 'a':" in failed.stdout
    record = json.loads((tmp_path / "t.json").read_text())
    assert record["exit_status"] == 3 and [s["stage"] for s in record["stages"]] == ["a"]
    assert "exit status 3" in (tmp_path / "t.md").read_text()
    missing = subprocess.run([sys.executable, "-m", "ktrl.stage_times", str(tmp_path / "u"), "--",
                              "no-such-command-here"], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1 and missing.stderr.strip().startswith("error: no-such-command-here")
