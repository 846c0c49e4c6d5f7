import io
import time

from ktrl.progress import LearningLog, Progress


def test_log_file_gets_whole_lines_with_rate_and_time_left():
    out = io.StringIO()
    p = Progress(40, "batch", "train_env_model", interval=0.0, file=out)
    for _ in range(4):
        p.update(10, loss=0.5)
    p.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 4 and text.endswith("\n")
    assert lines[0].startswith("train_env_model: 10/40 batch (25%), ")
    assert " batch/s, " in lines[0] and " left, loss=0.5" in lines[0]
    assert lines[-1].startswith("train_env_model: 40/40 batch (100%), ") and "0m00s left" in lines[-1]


def test_lines_are_spaced_by_the_interval_and_the_last_one_is_always_written():
    out = io.StringIO()
    p = Progress(1000, "step", interval=3600.0, file=out)
    for _ in range(999):
        p.update(1)
    assert out.getvalue() == ""
    p.update(1)
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("1000/1000 step (100%), ")
    p.close()
    assert len(out.getvalue().splitlines()) == 1  # closing twice adds nothing


def test_resumed_progress_counts_its_rate_from_the_resume():
    out = io.StringIO()
    p = Progress(100, "step", initial=60, interval=0.0, file=out)
    p.update(20)
    assert out.getvalue().startswith("80/100 step (80%), ")


def test_learning_log_reports_reward_and_extras_in_its_lines(capsys):
    log = LearningLog(total_steps=50, curve_every=25)
    log.start_bar("stage")
    log.add_games([1.0, 3.0])
    log.advance(50, loss=0.25)
    log.close()
    err = capsys.readouterr().err
    assert "\r" not in err
    assert err.splitlines()[-1].startswith("stage: 50/50 step (100%)")
    assert "reward=2.0" in err and "games=2" in err and "loss=0.25" in err


def test_held_counts_games_in_a_row_with_a_full_window_at_the_score_and_survives_a_checkpoint():
    log = LearningLog(100, 10, window=3, hold=5.0)
    log.add_games([9, 9])  # no full window yet
    assert log.held == 0
    log.add_games([9, 0])  # means 9, then 6: held twice
    assert log.held == 2
    log.add_games([0])  # mean 3: the run is broken
    assert log.held == 0
    log.add_games([20, 20])  # means 6.7, 13.3
    back = LearningLog(100, 10, window=3, hold=5.0)
    back.restore(log.state())
    assert back.held == log.held == 2
    assert LearningLog(100, 10).held == 0  # without hold nothing is counted


def test_phases_add_up_the_wall_time_of_their_blocks_and_survive_a_checkpoint():
    log = LearningLog(100, 10)
    for _ in range(2):
        with log.phase("env"):
            time.sleep(0.02)
    try:
        with log.phase("learn"):
            time.sleep(0.01)
            raise RuntimeError("a block that fails still counts")
    except RuntimeError:
        pass
    assert 0.04 <= log.phase_seconds["env"] < 1.0 and 0.01 <= log.phase_seconds["learn"] < 1.0
    back = LearningLog(100, 10)
    back.restore(log.state())
    with back.phase("env"):
        time.sleep(0.01)
    assert back.phase_seconds["env"] >= log.phase_seconds["env"] + 0.01
    assert back.phase_seconds["learn"] == log.phase_seconds["learn"]
    assert "act" not in back.phase_seconds
