"""The report renders figures and the results table from metrics files alone."""

import json
import os
from pathlib import Path

from PIL import Image

from ktrl import report, report_collect, report_tables

ROOT = Path(__file__).resolve().parents[1]


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _commit_lock(repo, text):
    """Commit `text` as repo's dvc.lock; the commit's hash."""
    import subprocess

    _write(repo / "dvc.lock", text)
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(git + ["add", "dvc.lock"], check=True)
    subprocess.run(git + ["commit", "-qm", "x"], check=True)
    return subprocess.run(git + ["rev-parse", "HEAD"], check=True, capture_output=True,
                          text=True).stdout.strip()


def test_report_renders_figures_and_the_results_page_table(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "params.yaml", "lambda_cyc: 0.0\nlambda_q: 0.0\nlambda_m: 10.0\n"
           "target: {transform: rot90}\ncorrespondence: {generator: rotation, steps: 1200}\n")
    _write(tmp_path / "docs/results.md", f"# x\n\n{report.START}\nSTALE\n{report.END}\n\ntail\n")
    m = tmp_path / "metrics"
    _write(m / "correspondence.json", json.dumps({"best_eval_reward": 20.6, "best_step": 200,
                                                 "angle_degrees": -89.8, "wall_seconds": 283.0}))
    _write(m / "evaluate.json", json.dumps({"transfer_mean_reward": 19.5, "transfer_ci95": 0.4,
                                            "transfer_ratio": 0.98}))
    _write(m / "plots/correspondence_eval.csv", "step,eval_reward\n200,20.6\n400,20.0\n")
    _write(m / "plots/source_curve.csv", "step,games,reward\n1000,1,-21\n2000,3,-15\n")
    for arm, r in (("transfer", 20), ("naive", -21), ("scratch", -20)):
        _write(m / f"plots/finetune_{arm}.csv", f"step,games,reward\n100,20,{r}\n200,40,{r + 1}\n")
    _write(m / "finetune.json", json.dumps({
        "threshold": 10.0, "window_games": 20, "budget_steps": 200, "scratch_censored": True,
        "training_time_reduction": 0.5, "steps_to_threshold_transfer": 100,
        "steps_to_threshold_naive": None, "steps_to_threshold_scratch": None,
        "last_step_transfer": 120, "last_step_naive": 200, "last_step_scratch": 200}))
    _write(m / "experiments/exp1.json", json.dumps({
        "name": "exp1", "params": {"lambda_cyc": 1, "lambda_q": 1, "lambda_m": 1,
                                   "target.transform": "identity", "correspondence.generator": "resnet"},
        "correspondence": {"best_eval_reward": 19.0, "best_step": 800}, "evaluate": None,
        "eval_curve": [{"step": "400", "eval_reward": "5.0"}, {"step": "800", "eval_reward": "19.0"}]}))
    _write(m / "experiments/affine+intensity.json", json.dumps({
        "name": "affine+intensity", "params": {"lambda_cyc": 0, "lambda_q": 0, "lambda_m": 10,
                                               "target.transform": "rot90+invert",
                                               "correspondence.generator": "affine+intensity"},
        "correspondence": {"best_eval_reward": 19.0, "best_step": 200,
                           "affine_theta": [[0.0, -1.0, 0.01], [1.0, 0.0, 0.0]],
                           "affine_pixel_map_error": 0.2,
                           "intensity_levels": {"87": 168.0, "236": 19.0}},
        "evaluate": None, "eval_curve": [{"step": "200", "eval_reward": "19.0"}]}))
    _write(m / "experiments/cartpole.json", json.dumps({
        "name": "cartpole", "params": {"env.game": "CartPole-v1", "lambda_cyc": 0, "lambda_q": 0,
                                       "lambda_m": 100, "target.transform": "signed_permutation",
                                       "correspondence.generator": "linear"},
        "correspondence": {"best_eval_reward": 500.0, "best_step": 500},
        "evaluate": {"transfer_mean_reward": 500.0, "transfer_ci95": 0.0, "transfer_ratio": 1.0},
        "finetune": {"threshold": 475.0, "window_games": 20, "budget_steps": 400000,
                     "scratch_censored": False, "training_time_reduction": 0.75,
                     "steps_to_threshold_transfer": 20000, "steps_to_threshold_naive": None,
                     "steps_to_threshold_scratch": 80000},
        "eval_curve": [{"step": "250", "eval_reward": "40.0"}, {"step": "500", "eval_reward": "500.0"}],
        "finetune_curves": {arm: [{"step": "5000", "games": "20", "reward": r}] for arm, r in
                            (("transfer", "500"), ("naive", "30"), ("scratch", "25"))}}))
    _write(m / "source.json", json.dumps({"eval_mean_reward": 19.5, "eval_std_reward": 1.3,
                                          "env_steps": 2000896, "train_seconds": 1204.2,
                                          "steps_per_second": 1661.6}))
    _write(m / "experiments/src-fast.json", json.dumps({
        "name": "src-fast", "params": {"lambda_cyc": 0, "lambda_q": 0, "lambda_m": 10,
                                       "target.transform": "rot90", "source.stop_every": 50000},
        "source": {"eval_mean_reward": 18.4, "eval_std_reward": 2.0, "env_steps": 1200128,
                   "stopped_early": True, "train_seconds": 800.0, "steps_per_second": 1500.2,
                   "env_seconds": 300.0, "act_seconds": 100.0, "learn_seconds": 390.0},
        "source_ran": True,
        "source_curve": [{"step": "1000", "reward": "-20"}, {"step": "2000", "reward": "-5"}],
        "correspondence": None, "evaluate": None, "eval_curve": []}))
    report.main([])
    results = (m / "results.md").read_text()
    assert ("| default (dvc repro) | – | 2,000,896 | no | 1204 | 1662 | – | -15 at 0.00M | -15 "
            "| **19.50** ± 1.30 |") in results
    assert ("| src-fast | source.stop_every=50000 | 1,200,128 | yes | 800 | 1500 | 300 / 100 / 390 "
            "| -5 at 0.00M | -5 | **18.40** ± 2.00 |") in results
    assert "| src-fast | pong |" not in results  # a run of train_source alone has no correspondence row
    for name in ("finetune_curves.png", "correspondence_eval.png", "source_curve.png",
                 "cartpole_correspondence_eval.png", "cartpole_finetune_curves.png",
                 "affine_intensity_structured.png", "source_runs.png"):
        with Image.open(m / "figures" / "report" / name) as im:
            assert im.size[0] > 400 and im.size[1] > 200
    ablation = (m / "ablation.md").read_text().splitlines()
    assert len(ablation) == 4 and ablation[3].startswith("| exp1 | identity | resnet | 1, 1, 1 | ")
    page = (tmp_path / "docs/results.md").read_text()
    assert "STALE" not in page and page.endswith("tail\n")
    table = page.split(report.START)[1].split(report.END)[0]
    row = ("| default (dvc repro) | pong | rot90 | rotation | 0, 0, 10 | 20.6 | 200 | -89.8 | 19.5 ± 0.4 "
           "| 0.98 |")
    assert row in table
    assert "| exp1 | pong | identity | resnet | 1, 1, 1 | 19.0 | 800 |" in table
    # Only the headline experiments go into the page; metrics/results.md has them all.
    assert "| affine+intensity |" not in table
    assert ("Every experiment (1 more) and every sweep's table: [metrics/results.md](../metrics/results.md)"
            in table)
    assert "| affine+intensity |" in (m / "results.md").read_text()
    assert "| cartpole | CartPole-v1 | signed_permutation | linear | 0, 0, 100 | 500.0 | 500 | – |" in table
    assert "Fine-tuning on CartPole-v1 through a signed_permutation (experiment cartpole)" in table
    assert "| from scratch | – | – | 80,000 | – |" in table  # no last_step_*: made before they were
    assert "| 100 | 120 |" in table and "| not reached | 200 |" in table  # stopped, and at the budget
    assert "about +19 within about 8k steps" in table  # the paper's figure beside Experiment 1
    assert "not reached" in table and "lower bound" in table
    assert os.path.isfile(m / "results.md")


def test_fine_tuning_and_evaluate_metrics_count_only_when_made_from_the_commits_own_g_t(tmp_path):
    import subprocess

    def lock(made, used, evaluated="aaa"):
        return ("schema: '2.0'\nstages:\n  learn_correspondence:\n    outs:\n"
                f"    - path: models/g_target.pt\n      md5: {made}\n"
                "  finetune_transfer:\n    deps:\n"
                f"    - path: models/g_target.pt\n      md5: {used}\n"
                "  evaluate:\n    deps:\n"
                f"    - path: models/g_target.pt\n      md5: {evaluated}\n")

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    own = _commit_lock(tmp_path, lock("aaa", "aaa"))
    stale = _commit_lock(tmp_path, lock("bbb", "aaa"))  # G_T learned again, fine-tuning not rerun
    to_finetune = _commit_lock(tmp_path, lock("bbb", "bbb"))  # run to compare_finetune: evaluate not rerun
    no_finetune = _commit_lock(tmp_path, "schema: '2.0'\nstages: {}\n")
    for consumer in ("finetune_transfer", "evaluate"):
        assert report_collect.uses_its_own_g_t(tmp_path, own, consumer)
        assert not report_collect.uses_its_own_g_t(tmp_path, no_finetune, consumer)
    assert not report_collect.uses_its_own_g_t(tmp_path, stale, "finetune_transfer")
    assert report_collect.uses_its_own_g_t(tmp_path, to_finetune, "finetune_transfer")
    assert not report_collect.uses_its_own_g_t(tmp_path, to_finetune, "evaluate")


def test_an_experiment_that_learnt_its_own_q_s_is_told_apart_from_one_that_used_its_baselines(tmp_path):
    import subprocess

    def lock(q_made, q_used):
        return ("schema: '2.0'\nstages:\n  train_source:\n    outs:\n"
                f"    - path: models/q_source.pt\n      md5: {q_made}\n"
                "  learn_correspondence:\n    deps:\n"
                f"    - path: models/q_source.pt\n      md5: {q_used}\n")

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    base = _commit_lock(tmp_path, lock("aaa", "aaa"))
    source_alone = _commit_lock(tmp_path, lock("bbb", "aaa"))  # train_source reran, nothing after it
    subprocess.run(["git", "-C", str(tmp_path), "checkout", "-q", base], check=True)
    whole = _commit_lock(tmp_path, lock("ccc", "ccc"))  # every stage reran on the new Q_S
    subprocess.run(["git", "-C", str(tmp_path), "checkout", "-q", base], check=True)
    downstream = _commit_lock(tmp_path, lock("aaa", "aaa") + "  evaluate: {}\n")  # the baseline Q_S again
    assert report_collect.source_ran(tmp_path, source_alone) and report_collect.source_ran(tmp_path, whole)
    assert not report_collect.source_ran(tmp_path, downstream)
    corr = ("train_source", report_collect.Q_SOURCE, "learn_correspondence")
    assert not report_collect.made_from_its_own(tmp_path, source_alone, *corr)
    assert report_collect.made_from_its_own(tmp_path, whole, *corr)
    assert report_collect.made_from_its_own(tmp_path, downstream, *corr)


def test_an_experiment_that_finished_no_stage_is_told_apart(tmp_path):
    import subprocess

    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    lock = ("schema: '2.0'\nstages:\n  train_source:\n    outs:\n"
            "    - path: models/q_source.pt\n      md5: aaa\n")
    base = _commit_lock(tmp_path, lock)
    _write(tmp_path / "params.yaml", "seed: 1\n")  # the experiment's params, stopped in its first stage
    subprocess.run(git + ["add", "params.yaml"], check=True)
    subprocess.run(git + ["commit", "-qm", "stopped"], check=True)
    stopped = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
    subprocess.run(git + ["checkout", "-q", base], check=True)
    finished = _commit_lock(tmp_path, lock.replace("aaa", "bbb"))
    assert report_collect.ran_nothing(tmp_path, stopped)
    assert not report_collect.ran_nothing(tmp_path, finished)


def test_ablation_table_names_every_other_param_and_keeps_failures():
    rows = [{"name": "default (dvc repro)", "params": {"target.transform": "rot90"}},
            {"name": "exp1-fw", "params": {
                "lambda_cyc": 1, "lambda_q": 1, "lambda_m": 1, "target.transform": "identity",
                "correspondence.generator": "resnet", "correspondence.steps": 1500,
                "correspondence.framewise": True, "memory.source_epsilon": 1.0},
             "correspondence": {"best_eval_reward": -21.0, "best_step": 250, "steps": 1500,
                                "wall_seconds": 1800.0},
             "evaluate": {"transfer_mean_reward": -21.0, "transfer_ci95": 0.0}},
            {"name": "cartpole", "params": {"env.game": "CartPole-v1"}}]
    lines = report_tables.ablation_table(rows).splitlines()
    assert len(lines) == 3
    assert lines[2] == ("| exp1-fw | identity | resnet | 1, 1, 1 | framewise, memory.source_epsilon=1.0 "
                        "| 1500 | 1800 | -21.0 at 250 | -21.0 ± 0.0 |")


def test_the_results_page_without_results_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    import pytest

    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "docs/results.md", f"# x\n{report.START}\nold\n{report.END}\n")
    with pytest.raises(SystemExit) as e:
        report.main(["results"])
    assert e.value.code == 2
    assert capsys.readouterr().err.startswith("error: metrics/results.md: not found")
    assert "old" in (tmp_path / "docs/results.md").read_text()


def test_an_experiment_s_metrics_are_read_whole_from_its_commit(tmp_path):
    """`dvc exp show` leaves list metrics out; collect reads each metrics file from the commit."""
    import subprocess

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    learned = {"affine_theta": [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], "intensity_levels": {"87": 168.0}}
    _write(tmp_path / "metrics/correspondence.json", json.dumps(learned))
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "m")
    got = report_collect._git_json(tmp_path, "HEAD", "metrics/correspondence.json")
    assert got["affine_theta"][1][0] == -1.0 and got["intensity_levels"] == {"87": 168.0}
    assert report_collect._git_json(tmp_path, "HEAD", "metrics/finetune.json") is None


def test_an_experiment_s_cached_output_is_read_from_the_dvc_cache(tmp_path):
    """A metrics file that is a cached DVC output is in no commit: collect reads it through the
    commit's dvc.lock from the DVC cache."""
    import subprocess

    def sh(*args):
        subprocess.run(list(args), cwd=tmp_path, check=True, capture_output=True)

    sh("git", "init", "-q")
    sh("dvc", "init", "-q")
    (tmp_path / "make.py").write_text("import json\njson.dump({'best_step': 200}, open('m.json', 'w'))\n")
    (tmp_path / "dvc.yaml").write_text("stages:\n  s:\n    cmd: python make.py\n    deps: [make.py]\n"
                                       "    metrics:\n      - m.json\n")
    sh("dvc", "repro", "-q")
    sh("git", "add", "-A")
    sh("git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "m")
    assert report_collect._git_json(tmp_path, "HEAD", "m.json") == {"best_step": 200}
    assert report_collect._git_json(tmp_path, "HEAD", "absent.json") is None


def test_the_docs_blocks_are_what_the_committed_metrics_render(monkeypatch):
    """Every block of ktrl.report_pages.BLOCKS holds what its metrics give (a DVC output read as
    dvc.lock records it); `python -m ktrl.report pages` rewrites them."""
    from ktrl.report_pages import BLOCKS, read_block

    monkeypatch.chdir(ROOT)
    stale = [f"{page}: {name}" for name, (page, render) in BLOCKS.items()
             if read_block(page, name) != render()]
    assert stale == [], "run `python -m ktrl.report pages`"


def test_a_page_without_its_markers_is_one_line(tmp_path):
    import pytest

    from ktrl.errors import KtError
    from ktrl.report_pages import write_block

    page = tmp_path / "p.md"
    page.write_text("# p\n")
    with pytest.raises(KtError, match=r"p.md: no <!-- evaluate:start --> \.\.\. <!-- evaluate:end -->"):
        write_block(page, "evaluate", "x")
    assert page.read_text() == "# p\n"
    page.write_text("a\n<!-- evaluate:start -->\nold\n<!-- evaluate:end -->\nb\n")
    write_block(page, "evaluate", "new")
    assert page.read_text() == "a\n<!-- evaluate:start -->\nnew\n<!-- evaluate:end -->\nb\n"


def _seed_run(name, offset, transfer, steps=200):
    return {"name": name, "params": {}, "full_params": {"correspondence.seed_offset": offset},
            "correspondence": {"steps": steps}, "evaluate": {"transfer_mean_reward": transfer}}


def test_ablation_over_seeds_has_one_row_per_part_that_ran_at_several_seeds():
    rows = [_seed_run("r", 0, 19.0), _seed_run("r-seed1", 1, 17.0, 400), _seed_run("r-seed2", 2, 18.0),
            _seed_run("r-no-a", 0, 10.0), _seed_run("r-no-a-seed1", 1, 12.0),
            _seed_run("r-no-b", 0, 5.0)]  # one seed only: no row
    assert report_tables._ablation_names(rows, "r") == ["r-no-a", "r-no-b"]
    lines = report_tables.ablation_seeds_table(rows, "r").splitlines()
    assert lines[2:] == ["| `r` | 0: 19.00 (200), 1: 17.00 (400), 2: 18.00 (200) | **18.00** [15.52, 20.48] "
                         "| 17.00 |",
                         "| `r-no-a` | 0: 10.00 (200), 1: 12.00 (200) | **11.00** [-1.71, 23.71] | 10.00 |"]


def test_source_tables_read_the_learning_curve_and_the_stop_evaluations():
    curve = [{"step": "20000", "reward": "nan"}, {"step": "40000", "reward": "18.5"},
             {"step": "60000", "reward": "17.0"}]
    assert report_tables._learning(curve) == ("18.5 at 0.04M", "17")
    assert report_tables._learning([]) == ("–", "–")
    source = {"env_steps": 1_000_000, "stopped_early": True, "train_seconds": 600.0,
              "steps_per_second": 1500.0, "test_seed": 20_000_000, "eval_mean_reward": 19.0,
              "eval_std_reward": 1.0, "stop_evaluations": [{"step": 900_000, "score": 16.5, "games": 10},
                                                           {"step": 1_000_000, "score": 18.2, "games": 10}]}
    rows = [{"name": n, "full_params": {"seed": s}, "source": {**source, "eval_mean_reward": v}}
            for n, s, v in (("a", 0, 19.0), ("b", 1, 18.0))]
    lines = report_tables.source_seeds_table(rows, ("a", "b", "absent")).splitlines()
    assert lines[2] == ("| `a` | 0 | 1,000,000 | yes | 16.5 at 0.90M (10); 18.2 at 1.00M (10) | 10.0 | 1500 "
                        "| 20,000,000 | **19.00** ± 1.00 |")
    assert len(lines) == 6 and lines[5].startswith("Over 2 seeds: mean **18.50**")


def test_a_recipe_s_seed_runs_are_its_name_and_a_seed_suffix_only():
    assert report_tables.at_a_seed("seeds-seed_offset3", "seeds")
    assert report_tables.at_a_seed("exp1-fw-seed2", "exp1-fw")
    assert report_tables.at_a_seed("exp1-fw", "exp1-fw")
    for other in ("seeds120-seed_offset0", "stop-seeds-seed_offset0", "exp1-fw-800-seed1",
                  "exp1-fw-no-feature"):
        assert not report_tables.at_a_seed(other, "seeds") and not report_tables.at_a_seed(other, "exp1-fw")


def test_a_grid_table_orders_its_points_by_the_lambdas_and_marks_the_default_and_the_paper():
    def point(lc, lq, lm, best):
        return {"name": f"g-lambda_cyc{lc}-lambda_q{lq}-lambda_m{lm}", "params": {
                    "lambda_cyc": float(lc), "lambda_q": float(lq), "lambda_m": float(lm),
                    "target.transform": "rot90"},
                "correspondence": {"best_eval_reward": best, "best_step": 200, "final_eval_reward": best,
                                   "angle_degrees": -90.0, "wall_seconds": 500.0},
                "evaluate": {"transfer_mean_reward": best, "transfer_ci95": 0.5}}

    rows = [point(0, 0, 10, 20.0), point(0, 0, 0, -21.0), {**point(1, 0, 0, -21.0), "name": "g2-lambda_cyc1"}]
    lines = report_tables.grid_table(rows, "g", default=(0.0, 0.0, 10.0)).splitlines()
    assert len(lines) == 4  # g2-* is another sweep
    assert lines[2] == "| 0, 0, 0 (GAN) | -21.0 at 200 | -21.0 | -90.00 | -21.00 ± 0.50 | 500 | -21 |"
    assert lines[3].startswith("| 0, 0, 10 (the default) | 20.0 at 200 |")
    assert lines[3].endswith("| about +20 at about 39k steps |")


def test_the_stop_rule_read_from_a_curve_waits_for_a_full_window_and_20_games_held():
    from ktrl.report_records import stop_point

    def point(step, games, reward):
        return {"step": step, "games": games, "reward": reward, "seconds": step / 100}

    # the first point's window is not full; the third falls below -5, which restarts the count
    curve = [point(10, 18, 0.0), point(20, 30, 1.0), point(30, 45, -6.0), point(40, 50, -4.0),
             point(50, 65, -3.0), point(60, 70, -2.0), point(70, 90, 0.0)]
    assert stop_point(curve, -5.0)["step"] == 60
    assert stop_point(curve, 5.0) is None
    assert stop_point(curve[:6], -5.0, games=25) is None


def test_the_selection_cell_says_how_many_games_or_starts_chose_g_t():
    run = {"correspondence": {"best_eval_reward": 19.8, "best_step": 200},
           "full_params": {"correspondence.eval_games": 10, "env.noop_max": 30}}
    assert report_tables.selection_cell(run) == "19.8 (10 games) at 200"
    run["full_params"]["correspondence.eval_starts"] = True
    assert report_tables.selection_cell(run) == "19.8 (29 starts) at 200"


def test_the_variants_table_puts_each_arm_beside_the_transfer_and_its_share_of_q_s():
    from ktrl.report_records import variants_table

    evaluate = {"transfer_mean_reward": 24.0, "transfer_ci95": 2.0, "source_mean_reward": 30.0,
                "source_ci95": 3.0, "random_mean_reward": 1.5, "random_ci95": 0.5,
                "no_correspondence_mean_reward": 1.0, "no_correspondence_ci95": 0.4, "transfer_ratio": 0.79,
                "games": 30}
    run = {"name": "breakout-green-lines", "evaluate": evaluate,
           "correspondence": {"best_eval_reward": 27.1, "best_step": 400, "steps": 400,
                              "wall_seconds": 812.4},
           "full_params": {"target.transform": "green_lines", "env.noop_max": 30, "env.game": "breakout",
                           "correspondence.eval_starts": True}}
    unfinished = {"name": "breakout-moving-square", "evaluate": None, "full_params": {"env.game": "breakout"}}
    source_alone = {"name": "breakout-sched", "evaluate": None, "full_params": {"env.game": "breakout"}}
    pong = {**run, "name": "exp1-fw", "full_params": {**run["full_params"], "env.game": "pong"}}
    table = variants_table([unfinished, run, source_alone, pong])
    row = table.splitlines()[2]
    assert row == ("| `breakout-green-lines` | green_lines | 400 | 812 | 27.1 (29 starts) at 400 "
                   "| 30.0 ± 3.0 | 1.5 ± 0.5 | 1.0 ± 0.4 | **24.00** ± 2.00 | 0.80 |"), table
    assert len(table.splitlines()) == 3  # one row: a run without evaluate, or of Pong, has none
    assert variants_table([unfinished, source_alone]) == "(No variant has run yet.)"


def test_readme_shows_each_variants_best_run_through_g_t_the_first_name_of_equal_scores():
    from ktrl.report_records import breakout_rows

    def run(name, variant, score):
        evaluate = {"transfer_mean_reward": score, "transfer_ci95": 1.0, "source_mean_reward": 30.0,
                    "source_ci95": 3.0, "no_correspondence_mean_reward": 1.0, "no_correspondence_ci95": 0.4}
        return {"name": name, "evaluate": evaluate,
                "full_params": {"target.transform": variant, "env.game": "breakout"}}

    runs = [run("breakout-lines", "green_lines", 20.0), run("breakout-lines-more", "green_lines", 25.0),
            run("breakout-lines-more-again", "green_lines", 25.0),
            run("breakout-rect", "constant_rectangle", 10.0)]
    rows = breakout_rows({r["name"]: r for r in runs})
    names = [r[0].split("`")[3] for r in rows]
    assert names == ["breakout-lines-more", "breakout-rect"]
    assert rows[0][1].startswith("**25.00 ± 1.00**")


def test_the_variant_fine_tuning_block_has_a_table_and_a_figure_for_each_breakout_run_that_fine_tuned():
    from ktrl.report_records import breakout_rows, variant_finetune_tables

    finetune = {"threshold": 30.0, "window_games": 20, "budget_steps": 600_000,
                "steps_to_threshold_transfer": None, "steps_to_threshold_naive": None,
                "steps_to_threshold_scratch": 550_000, "training_time_reduction": None,
                "first_window_reward_transfer": 8.0, "final_window_reward_transfer": 20.5,
                "last_step_transfer": 600_064}
    run = {"name": "breakout-green-lines-finetune", "finetune": finetune,
           "full_params": {"target.transform": "green_lines", "env.game": "breakout"}}
    pong = {**run, "name": "exp1-fw", "full_params": {"env.game": "pong"}}
    evaluated = {"name": "breakout-green-lines", "finetune": None, "full_params": run["full_params"]}
    text = variant_finetune_tables([pong, evaluated, run])
    assert text.startswith("Fine-tuning on Breakout with green_lines (`breakout-green-lines-finetune`), "
                           "at most 600,000 agent steps per arm, threshold 30"), text
    assert "| Q_S∘C, C fixed (transfer) | 8.0 | 20.5 | not reached | 600,064 |" in text
    assert "| from scratch | – | – | 550,000 | – |" in text
    assert "training_time_reduction: none, the transfer arm did not reach the threshold" in text
    assert text.endswith("(../metrics/figures/report/breakout-green-lines-finetune_finetune_curves.png)")
    assert "exp1-fw" not in text and text.count("Fine-tuning on") == 1
    assert variant_finetune_tables([pong, evaluated]) == "(No variant has been fine-tuned yet.)"
    readme_rows = breakout_rows({r["name"]: r for r in (pong, run)})
    assert readme_rows == [["Breakout's `green_lines` variant, `breakout-green-lines-finetune`: the last 20 "
                            "games of fine-tuning (600,000 agent steps at most) through G_T; naive; "
                            "from scratch",
                            "20.5; –; –", "[targets](docs/targets.md#fine-tuning-on-a-variant)"]]


def test_the_source_table_names_only_the_params_train_source_reads():
    source = {"env_steps": 2_000_000, "train_seconds": 600.0, "steps_per_second": 1500.0,
              "eval_mean_reward": 30.0, "eval_std_reward": 5.0}
    row = {"name": "v", "source_ran": True, "source": source, "source_curve": [],
           "params": {"source.total_steps": 2_000_000, "memory.source_epsilon": 1.0, "seed": 3,
                      "correspondence.filters": 8, "lambda_m": 0.0}}
    line = report_tables.source_table([row]).splitlines()[2]
    assert "| seed=3, source.total_steps=2000000 |" in line, line


def test_breakout_runs_that_restored_one_q_s_share_its_row_of_the_source_table(monkeypatch):
    from ktrl import report_pages

    source = {"env_steps": 2_500_608, "train_seconds": 2687.0, "steps_per_second": 930.0,
              "eval_mean_reward": 37.05, "eval_std_reward": 10.77}

    def run(name, score, ran=True, game="breakout"):
        return {"name": name, "source_ran": ran, "source": {**source, "eval_mean_reward": score},
                "source_curve": [], "params": {}, "full_params": {"env.game": game}}

    rows = [run("breakout-v-finetune", 37.05), run("breakout-v", 37.05), run("breakout-sched", 32.2),
            run("breakout-w", 32.2, ran=False), run("exp1-fw", 37.05, game="pong")]
    monkeypatch.setattr(report_pages, "load_rows", lambda: rows)
    lines = report_pages.breakout_source_block().splitlines()[2:]
    names = [line.split(" | ")[0] for line in lines]
    assert names == ["| breakout-sched", "| breakout-v, breakout-v-finetune"]
