"""Targets defined outside the project: import-path transforms, another environment as the target
task, and the visual variants of Breakout (hand-made frames)."""

import sys
import textwrap

import numpy as np
import pytest
from conftest import ROOT

from ktrl.config import EnvConfig, TargetConfig
from ktrl.errors import KtError
from ktrl.formats.frames.envs import AtariEnvs, target_game
from ktrl.formats.frames.transforms import FrameTransform
from ktrl.formats.frames.variants import (
    CONSTANT_RECTANGLE,
    GREEN_LINES,
    MOVE_EVERY,
    coverage,
    draw,
    draw_variant,
    grey,
    moving_square,
)
from ktrl.formats.registry import state_format
from ktrl.formats.vectors.envs import ClassicEnvs

PONG = EnvConfig(game="pong", frame_skip=4, noop_max=30, repeat_action_probability=0.0, num_threads=1)


@pytest.fixture()
def user_module(tmp_path, monkeypatch):
    """A module `mytargets` in a folder outside src/, the working directory of the run."""
    (tmp_path / "mytargets.py").write_text(textwrap.dedent('''
        import numpy as np
        import gymnasium as gym

        def brighter(stack):
            return np.minimum(stack.astype(np.int16) + 50, 255).astype(np.uint8)

        def crop(stack):
            return stack[..., :80, :]

        def as_float(stack):
            return stack.astype(np.float32)

        def swap(state):
            return state[[1, 0, 3, 2]]

        def shorter(state):
            return state[:3]

        gym.register("ShortCartPole-v0", entry_point="gymnasium.envs.classic_control:CartPoleEnv",
                     max_episode_steps=20)
    '''))
    monkeypatch.chdir(tmp_path)
    yield "mytargets"
    sys.modules.pop("mytargets", None)


def test_a_frame_transform_defined_outside_applies_to_every_stack_and_composes(user_module):
    frames = np.random.default_rng(0).integers(0, 256, (3, 4, 84, 84), dtype=np.uint8)
    out = FrameTransform("mytargets:brighter")(frames)
    np.testing.assert_array_equal(out, np.minimum(frames.astype(int) + 50, 255))
    composed = FrameTransform("rot90+mytargets:brighter")(frames)
    np.testing.assert_array_equal(composed, np.minimum(np.rot90(frames, 1, (-2, -1)).astype(int) + 50, 255))


def test_the_repository_example_is_importable_from_the_root(monkeypatch):
    monkeypatch.chdir(ROOT)
    frames = np.full((1, 4, 84, 84), 200, np.uint8)
    out = FrameTransform("targets.example:dim_right_half")(frames)
    assert (out[..., :42] == 200).all() and (out[..., 42:] == 100).all()


@pytest.mark.parametrize(("spec", "message"), [
    ("nosuchmodule:f", "target.transform: cannot import 'nosuchmodule'"),
    ("mytargets:nothing", "target.transform: 'mytargets' has no function 'nothing'"),
    ("mytargets:", "is no import path"),
])
def test_a_bad_import_path_is_named_in_one_line(user_module, spec, message):
    with pytest.raises(KtError, match=message) as e:
        FrameTransform(spec)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(("fn", "got"), [("crop", r"\(4, 80, 84\) uint8"), ("as_float", "float32")])
def test_a_function_of_the_wrong_shape_or_dtype_is_named(user_module, fn, got):
    with pytest.raises(KtError, match=rf"mytargets:{fn} maps a \(4, 84, 84\) uint8 stack to .*{got}"):
        FrameTransform(f"mytargets:{fn}")(np.zeros((2, 4, 84, 84), np.uint8))


def test_real_pong_through_a_transform_defined_outside(user_module):
    target = TargetConfig("mytargets:brighter", 0, 1.0, (0, 0), 1.0)
    with AtariEnvs(PONG, 2, 3) as plain, state_format(PONG).open_envs(PONG, 2, 3, target) as seen:
        a, b = plain.reset(), seen.reset()
        np.testing.assert_array_equal(b, np.minimum(a.astype(int) + 50, 255))
        step_a, step_b = plain.step(np.array([2, 3])), seen.step(np.array([2, 3]))
        np.testing.assert_array_equal(step_b.obs, np.minimum(step_a.obs.astype(int) + 50, 255))


def test_another_ale_game_is_a_target_only_with_the_sources_actions():
    assert target_game("pong", "") == "pong" and target_game("pong", "ALE/Pong-v5") == "pong"
    with pytest.raises(KtError, match="target.env: 'breakout' acts with NOOP, FIRE, RIGHT, LEFT, the source "
                                      "'pong' with NOOP, FIRE, RIGHT, LEFT, RIGHTFIRE, LEFTFIRE"):
        target_game("pong", "breakout")
    with pytest.raises(KtError, match="target.env: 'ALE/Pongg-v5' names no ALE game"):
        target_game("pong", "ALE/Pongg-v5")


def test_a_vector_target_may_be_another_registered_task_or_a_state_map_defined_outside(user_module):
    with ClassicEnvs("CartPole-v1", 1, 0, "identity", 0, "mytargets:ShortCartPole-v0") as envs:
        envs.reset()
        lengths = 0
        for _ in range(200):
            step = envs.step(np.array([0]))
            lengths += 1
            if step.truncated[0] or step.terminated[0]:
                break
        assert lengths <= 20
    with ClassicEnvs("CartPole-v1", 2, 4) as plain, \
            ClassicEnvs("CartPole-v1", 2, 4, "mytargets:swap") as seen:
        np.testing.assert_array_equal(seen.reset(), plain.reset()[:, [1, 0, 3, 2]])
        assert seen.map.attrs() == {"function": "mytargets:swap"}
    with pytest.raises(KtError, match="target.env: 'Acrobot-v1' has Discrete\\(3\\)"):
        ClassicEnvs("CartPole-v1", 1, 0, "identity", 0, "Acrobot-v1")
    with pytest.raises(KtError, match=r"mytargets:shorter maps a state of shape \(4,\) to one of shape \(3"):
        ClassicEnvs("CartPole-v1", 1, 0, "mytargets:shorter").reset()


def test_ale_grey_levels_of_the_variants_colours():
    # round(0.299 R + 0.587 G + 0.114 B), the formula ALE's grey screen follows
    assert grey((0, 191, 255)) == 141 and grey((255, 0, 0)) == 76 and grey((102, 203, 50)) == 155


def test_the_constant_rectangle_on_a_hand_made_frame():
    """The 2x4 block of the 80x80 frame is screen rows 154-157, columns 120-127; an 84x84 pixel
    spans 2.5 screen rows and 160/84 columns: rows 61, 62, 63 are covered 0.4, 1 and 0.2, columns
    63-66 wholly, 67 (screen columns 127.62 to 129.52) in 0.2."""
    out = draw(np.zeros((84, 84), np.uint8), CONSTANT_RECTANGLE)
    assert (out[62, 63:67] == 141).all()
    assert out[61, 63] == round(0.4 * 141) and out[63, 63] == round(0.2 * 141)
    assert out[62, 67] == round((128 - 67 * 160 / 84) / (160 / 84) * 141) == 28 and out[62, 62] == 0
    assert np.count_nonzero(out) == 3 * 5
    cov = coverage(CONSTANT_RECTANGLE[0])
    assert cov.sum() == pytest.approx(4 * 8 * (84 / 210) * (84 / 160))  # the block's screen area in pixels


def test_the_green_lines_and_the_frame_outside_them():
    frame = np.full((84, 84), 10, np.uint8)
    out = draw(frame, GREEN_LINES)
    # the first line: screen rows 98-99 in pixel 39's span 97.5-100, 0.8 of it; columns 8-97
    assert out[39, 10] == round(10 * 0.2 + 155 * 0.8) and out[40, 10] == 10
    lines = [r for r in range(84) if (out[r] != 10).any()]
    # every 8 rows of the 80x80 frame are 16 screen rows, 6.4 pixels here: a line on a pixel's edge
    # is split over two (screen rows 114-115 over pixels 45 and 46, 0.4 each)
    assert lines == [39, 45, 46, 52, 58, 59, 64, 65, 71]
    assert out[45, 10] == out[46, 10] == round(10 * 0.6 + 155 * 0.4)
    assert out[71, 8] != 10 and out[71, 12] == 10  # the last line is 5 wide (screen columns 8-17)


def test_the_moving_square_moves_every_1000_steps_frame_by_frame():
    stacks = np.zeros((1, 4, 84, 84), np.uint8)

    def column_of(frame):
        return int(np.flatnonzero(frame.max(0) == 76)[0])

    first = draw_variant(stacks, "moving_square", 10)
    assert {column_of(f) for f in first[0]} == {column_of(draw(stacks[0, 0], moving_square(0)))}
    at = draw_variant(stacks, "moving_square", MOVE_EVERY + 1)  # frames seen at 998, 999, 1000, 1001
    cols = [column_of(f) for f in at[0]]
    assert cols[0] == cols[1] < cols[2] == cols[3]
    assert column_of(draw(stacks[0, 0], moving_square(3))) == cols[0]  # back at its first place


def test_real_breakout_with_a_variant_differs_only_where_it_is_drawn():
    breakout = EnvConfig(game="breakout", frame_skip=4, noop_max=0, repeat_action_probability=0.0,
                         num_threads=1)
    variant = FrameTransform("constant_rectangle")
    with AtariEnvs(breakout, 1, 0) as plain, AtariEnvs(breakout, 1, 0, variant) as seen:
        a, b = plain.reset(), seen.reset()
        inside = coverage(CONSTANT_RECTANGLE[0]) > 0
        np.testing.assert_array_equal(a[..., ~inside], b[..., ~inside])
        assert (b[..., 62, 63:67] == 141).all()
        for _ in range(3):
            step = seen.step(np.array([1]))
        assert seen.steps == 3 and (step.obs[..., 62, 63:67] == 141).all()


@pytest.mark.parametrize("name", ["constant_rectangle", "moving_square", "green_lines"])
def test_the_frame_by_frame_undoing_of_a_variant_gives_back_all_it_did_not_wholly_cover(name, monkeypatch):
    """targets/undo_variants.py, the ceiling of a frame-wise G_T, on hand-made stacks (one seen as
    the square moves on): every pixel a block covered in part comes back to within the rounding of
    its drawing, a pixel it covered wholly is black, and the rest is left as it was."""
    monkeypatch.chdir(ROOT)
    undo = FrameTransform(f"{name}+targets.undo_variants:{name}")
    base = np.zeros((4, 84, 84), np.uint8)
    base[:, 30:] = np.random.default_rng(0).integers(0, 256, (4, 54, 84))  # the play area, far from black
    drawn, back = draw_variant(base, name, MOVE_EVERY + 1), undo(base[None], MOVE_EVERY + 1)[0]
    np.testing.assert_array_equal(back, undo.functions[f"targets.undo_variants:{name}"](drawn))
    for k in range(4):
        blocks = {"constant_rectangle": CONSTANT_RECTANGLE, "green_lines": GREEN_LINES,
                  "moving_square": moving_square(int(k >= 2))}[name]  # seen at steps 998 to 1001
        cov = sum(coverage(b) for b in blocks)
        whole, part = cov >= 1 - 1e-9, (cov > 0) & (cov < 1 - 1e-9)
        assert part.any() and (back[k][whole] == 0).all()
        assert (back[k][cov == 0] == base[k][cov == 0]).all()
        # The drawing's rounding, worked back through the share left uncovered, then rounded again.
        err = (np.abs(back[k][part].astype(int) - base[k][part]) - 0.5) * (1 - cov[part])
        assert err.max() <= 0.5 + 1e-9
    assert name != "green_lines" or not whole.any()  # a 1-row line covers 0.8 of a pixel's height at most
