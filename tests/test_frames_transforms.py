import numpy as np
import pytest

from ktrl.errors import KtError
from ktrl.formats.frames.envs import TRANSFORMS, apply_transform, check_game, inverse_transform

RNG = np.random.default_rng(0)
FRAMES = RNG.integers(0, 256, size=(3, 4, 84, 84), dtype=np.uint8)


@pytest.mark.parametrize(("name", "expected"), [
    ("identity", FRAMES),
    ("rot90", np.rot90(FRAMES, 1, axes=(2, 3))),
    ("rot180", np.rot90(FRAMES, 2, axes=(2, 3))),
    ("rot270", np.rot90(FRAMES, 3, axes=(2, 3))),
    ("hflip", np.flip(FRAMES, axis=3)),
    ("vflip", np.flip(FRAMES, axis=2)),
])
def test_transform_matches_numpy(name, expected):
    out = apply_transform(FRAMES, name)
    np.testing.assert_array_equal(out, expected)
    assert out.flags["C_CONTIGUOUS"] and out.dtype == np.uint8


@pytest.mark.parametrize("name", TRANSFORMS)
def test_inverse_undoes_transform(name):
    back = apply_transform(apply_transform(FRAMES, name), inverse_transform(name))
    np.testing.assert_array_equal(back, FRAMES)


@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_acts_alike_on_every_frame_and_keeps_order(name):
    out = apply_transform(FRAMES, name)
    for k in range(4):
        np.testing.assert_array_equal(out[:, k], apply_transform(FRAMES[:, k], name))


def test_rot90_is_counter_clockwise():
    frame = np.zeros((3, 3), np.uint8)
    frame[0, 2] = 1  # top right
    assert apply_transform(frame, "rot90")[0, 0] == 1  # goes to top left


def test_unknown_transform_and_game_are_refused_by_name():
    with pytest.raises(KtError, match="'rot45'"):
        apply_transform(FRAMES, "rot45")
    with pytest.raises(KtError, match=r"env.game: unknown ALE game 'pongg'.*pong"):
        check_game("pongg")
