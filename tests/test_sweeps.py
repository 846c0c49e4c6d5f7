"""A sweep's points, its summary statistics and the files of its record (no cluster here: see
test_cluster.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ktrl.errors import KtError
from ktrl.sweep import main
from ktrl.sweeps import (
    check_keys,
    grid_figure,
    interval,
    paper_note,
    parse_assignment,
    points,
    read,
    summarize,
    table,
    task_of,
    with_metrics,
    write,
)

ROOT = Path(__file__).resolve().parents[1]


def test_points_are_the_grid_times_the_seeds_named_by_each_key_s_last_part():
    pts = points("g", [("lambda_q", ["0", "1"]), ("correspondence.steps", ["600"])], [3, 4],
                 [("target.transform", "hflip")])
    assert [p.name for p in pts] == ["g-lambda_q0-steps600-seed3", "g-lambda_q0-steps600-seed4",
                                     "g-lambda_q1-steps600-seed3", "g-lambda_q1-steps600-seed4"]
    assert pts[1].flags() == ["-S", "target.transform=hflip", "-S", "lambda_q=0",
                              "-S", "correspondence.steps=600", "-S", "seed=4"]
    assert [p.name for p in points("s", [], [0, 1])] == ["s-seed0", "s-seed1"]
    (offset,) = points("s", [], [2], seed_key="correspondence.seed_offset")
    assert offset.name == "s-seed_offset2" and offset.flags() == ["-S", "correspondence.seed_offset=2"]
    # A value that a git ref cannot hold is made safe in the name, kept as it is in the flag.
    (odd,) = points("t", [("target.transform", ["rot90 invert"])], [])
    assert odd.name == "t-transformrot90_invert" and odd.flags() == ["-S", "target.transform=rot90 invert"]


@pytest.mark.parametrize("args, message", [
    (("bad name", [], [0]), "sweep name 'bad name'"),
    (("s", [], []), "a sweep needs --grid"),
    (("s", [("a.x", ["1"]), ("b.x", ["1"])], []), None),
    (("s", [("a.x", ["1", "1"])], []), "two points of the sweep would have one name"),
])
def test_a_sweep_that_cannot_be_named_is_refused(args, message):
    if message is None:
        assert [p.name for p in points(*args)] == ["s-x1-x1"]
        return
    with pytest.raises(KtError, match=message):
        points(*args)


def test_assignments_and_keys_are_checked_before_anything_runs():
    assert parse_assignment("lambda_q=0,1,10", "--grid") == ("lambda_q", ["0", "1", "10"])
    with pytest.raises(KtError, match="--grid 'lambda_q': expected KEY=VALUE"):
        parse_assignment("lambda_q", "--grid")
    check_keys(points("s", [("correspondence.steps", ["5"])], [1]), ROOT / "params.yaml")
    with pytest.raises(KtError, match="correspondence.stepz: not a key of"):
        check_keys(points("s", [("correspondence.stepz", ["5"])], []), ROOT / "params.yaml")


def test_interval_is_the_mean_and_student_s_95_percent_interval():
    s = interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.776 * math.sqrt(2.5) / math.sqrt(5)
    assert s["n"] == 5 and s["mean"] == 3.0 and s["min"] == 1.0 and s["max"] == 5.0
    assert s["ci95_low"] == pytest.approx(3 - half) and s["ci95_high"] == pytest.approx(3 + half)
    one = interval([2.5])
    assert one["ci95_low"] == one["ci95_high"] == 2.5


def _record() -> dict:
    def point(name, status, transfer):
        metrics = {"evaluate": {"transfer_mean_reward": transfer, "transfer_ci95": 1.0},
                   "correspondence": {"best_eval_reward": transfer, "wall_seconds": 10.0}}
        return {"name": name, "sets": [["seed", name[-1]]], "status": status, "attempts": 1,
                "metrics": metrics if status == "done" else None,
                **({"log": "$ dvc exp run\nerror: boom\n"} if status == "failed" else {})}
    record = {"name": "s", "base": "0123456789abcdef", "targets": ["evaluate"],
              "points": [point("s-seed0", "done", 18.0), point("s-seed1", "done", 20.0),
                         point("s-seed2", "failed", None)]}
    record["summary"] = summarize(record)
    return record


def test_the_summary_leaves_failed_points_out_and_the_record_keeps_their_logs(tmp_path: Path):
    record = _record()
    assert record["summary"]["transfer (30 games)"]["n"] == 2
    assert record["summary"]["transfer (30 games)"]["mean"] == 19.0
    text = table(record)
    assert "2 of 3 points done" in text and "| s-seed2 | seed=2 | failed | 1 |" in text
    assert "| transfer (30 games) | 2 | 19.00 |" in text
    paths = write(record, tmp_path)
    assert (tmp_path / "s" / "s-seed2.log").read_text() == "$ dvc exp run\nerror: boom\n"
    saved = json.loads((tmp_path / "s.json").read_text())
    assert "log" not in saved["points"][2]
    assert saved["points"][2]["log_file"] == str(tmp_path / "s/s-seed2.log")
    assert read("s", tmp_path)["summary"] == record["summary"]
    assert (tmp_path / "s.png") in paths and (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(KtError, match="no such sweep"):
        read("other", tmp_path)


def test_the_lambda_grid_figure_has_a_panel_per_lambda_m_and_the_paper_s_cells(tmp_path: Path):
    task = task_of([("correspondence.steps", "600")], ROOT / "params.yaml")
    assert task == {"env.game": "pong", "target.transform": "rot90", "correspondence.generator": "rotation"}
    assert paper_note(task, {"lambda_cyc": "0", "lambda_q": "0", "lambda_m": "0"}) == "paper: -21 (GAN)"
    assert paper_note(task, {"lambda_cyc": "10", "lambda_q": "0", "lambda_m": "0"}) == "paper: -21 (CycleGAN)"
    assert paper_note(task, {"lambda_cyc": "0", "lambda_q": "0", "lambda_m": "10"}) == "paper: about +20"
    assert paper_note(task, {"lambda_cyc": "1", "lambda_q": "1", "lambda_m": "1"}) is None
    assert paper_note({**task, "target.transform": "hflip"}, {"lambda_cyc": "0", "lambda_q": "0",
                                                              "lambda_m": "0"}) is None
    grid = [["lambda_cyc", ["0", "1", "10"]], ["lambda_q", ["0", "1"]], ["lambda_m", ["0", "1", "10"]]]
    pts = points("grid", [(k, v) for k, v in grid], [])
    assert len(pts) == 18
    def transfer(p):  # lambda_m carries the rotation
        return {"evaluate": {"transfer_mean_reward": 20.0 if p.sets[2][1] == "10" else -21.0}}

    record = {"name": "grid", "base": "0" * 40, "targets": ["evaluate"], "grid": grid, "task": task,
              "points": [{"name": p.name, "sets": [list(s) for s in p.sets], "attempts": 1,
                          "status": "done" if i else "failed",
                          "metrics": transfer(p)}
                         for i, p in enumerate(pts)]}
    assert grid_figure(record, tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
    assert grid_figure({**record, "grid": grid[:1]}, tmp_path / "h.png") is None


def test_a_point_that_learnt_its_own_source_agent_shows_it_and_a_grid_point_does_not(tmp_path: Path):
    exps = tmp_path / "experiments"
    exps.mkdir()
    source = {"eval_mean_reward": 19.3, "env_steps": 1441792, "train_seconds": 1323.6}
    corr, ev = {"best_eval_reward": 21.0, "wall_seconds": 600.0}, {"transfer_mean_reward": 18.7}
    for name, ran in (("seeds-seed1", True), ("seeds-seed2", True), ("grid-a", False)):
        (exps / f"{name}.json").write_text(json.dumps(
            {"name": name, "source": source, "source_ran": ran, "correspondence": corr, "evaluate": ev}))

    def record(name, names):
        return {"name": name, "base": "0" * 40, "targets": ["evaluate"],
                "points": [{"name": n, "sets": [["seed", n[-1]]], "status": "done", "attempts": 1}
                           for n in names]}

    seeds = with_metrics(record("seeds", ["seeds-seed1", "seeds-seed2"]), exps)
    assert seeds["summary"]["source eval (20 games)"]["mean"] == 19.3
    text = table(seeds)
    assert "source eval (20 games) | source steps | source train s |" in text.splitlines()[2]
    assert "| 19.30 | 1441792 | 1323.60 |" in text
    # a point that used the baseline's Q_S: the baseline's source metrics are not its own
    grid = with_metrics(record("grid", ["grid-a"]), exps)
    assert "source eval (20 games)" not in grid["summary"] and "source" not in table(grid)
    assert "transfer (30 games)" in table(grid)
    # a sweep of train_source alone: only the source agent's columns
    (exps / "src-seed0.json").write_text(json.dumps(
        {"name": "src-seed0", "source": source, "source_ran": True, "correspondence": None,
         "evaluate": None}))
    alone = table(with_metrics(record("src", ["src-seed0"]), exps)).splitlines()[2]
    assert "source eval" in alone and "transfer" not in alone and "best eval" not in alone


def test_show_write_takes_the_metrics_again_from_the_snapshots(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "metrics/experiments").mkdir(parents=True)
    record = {"name": "s", "base": "0" * 40, "targets": ["train_source"],
              "points": [{"name": "s-seed0", "sets": [["seed", "0"]], "status": "done", "attempts": 1}]}
    write(record, tmp_path / "metrics/sweeps")
    (tmp_path / "metrics/experiments/s-seed0.json").write_text(json.dumps(
        {"name": "s-seed0", "source": {"eval_mean_reward": 19.5}, "source_ran": True}))
    main(["show", "s"])
    assert "19.50" not in capsys.readouterr().out  # show alone reads the record as it was
    main(["show", "s", "--write"])
    assert "| 19.50 |" in capsys.readouterr().out
    saved = read("s", tmp_path / "metrics/sweeps")["points"][0]
    assert saved["metrics"]["source"]["eval_mean_reward"] == 19.5
