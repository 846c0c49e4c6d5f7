import numpy as np
import pytest

from ktrl.errors import KtError
from ktrl.formats.frames.envs import check_game
from ktrl.formats.frames.transforms import (
    DIHEDRAL,
    DIHEDRAL_MATRIX,
    TRANSFORMS,
    FrameTransform,
    apply_transform,
    background,
    inverse_transform,
    split_transform,
)

RNG = np.random.default_rng(0)
FRAMES = RNG.integers(0, 256, size=(3, 4, 84, 84), dtype=np.uint8)
EXACT = (*DIHEDRAL, "invert")  # the parts with an exact inverse
# A 3x3 frame by hand: 1 2 3 / 4 5 6 / 7 8 9
SMALL = np.arange(1, 10, dtype=np.uint8).reshape(3, 3)


@pytest.mark.parametrize(("name", "expected"), [
    ("identity", [[1, 2, 3], [4, 5, 6], [7, 8, 9]]),
    ("rot90", [[3, 6, 9], [2, 5, 8], [1, 4, 7]]),
    ("rot180", [[9, 8, 7], [6, 5, 4], [3, 2, 1]]),
    ("rot270", [[7, 4, 1], [8, 5, 2], [9, 6, 3]]),
    ("hflip", [[3, 2, 1], [6, 5, 4], [9, 8, 7]]),
    ("vflip", [[7, 8, 9], [4, 5, 6], [1, 2, 3]]),
    ("transpose", [[1, 4, 7], [2, 5, 8], [3, 6, 9]]),
    ("antitranspose", [[9, 6, 3], [8, 5, 2], [7, 4, 1]]),
    ("invert", [[254, 253, 252], [251, 250, 249], [248, 247, 246]]),
])
def test_each_transform_against_a_hand_made_frame(name, expected):
    out = apply_transform(SMALL, name)
    np.testing.assert_array_equal(out, np.array(expected, np.uint8))
    assert out.flags["C_CONTIGUOUS"] and out.dtype == np.uint8


@pytest.mark.parametrize("name", DIHEDRAL)
def test_dihedral_matrix_says_where_each_pixel_comes_from(name):
    m = np.array(DIHEDRAL_MATRIX[name])
    out = apply_transform(SMALL, name)
    for i in range(3):
        for j in range(3):
            r, c = m @ np.array([i - 1, j - 1])  # centred (row, column)
            assert out[i, j] == SMALL[r + 1, c + 1]
    assert FrameTransform(name).dihedral_matrix().tolist() == m.tolist()


def test_the_eight_dihedral_elements_are_distinct_and_a_composition_is_one_of_them():
    images = {apply_transform(SMALL, n).tobytes() for n in DIHEDRAL}
    assert len(images) == 8
    composed, mirror = apply_transform(SMALL, "rot90+hflip"), apply_transform(SMALL, "antitranspose")
    np.testing.assert_array_equal(composed, mirror)
    m = FrameTransform("rot90+hflip").dihedral_matrix()
    assert m.tolist() == list(map(list, DIHEDRAL_MATRIX["antitranspose"]))


def test_gamma_against_hand_computed_levels():
    levels = np.array([0, 64, 128, 255], np.uint8)
    out = apply_transform(levels[None, :], "gamma", gamma=2.0)
    np.testing.assert_array_equal(out[0], [0, 16, 64, 255])  # round(255 (x/255)^2)
    assert FrameTransform("gamma", gamma=0.5).intensity_curve(np.array([64], np.uint8))[0] == 128


def test_zoom_crops_the_centre_and_enlarges_it():
    frame = np.zeros((84, 84), np.uint8)
    frame[42, :] = 200  # a horizontal line just below the centre
    frame[0, :] = 255  # the top row is cropped away by any zoom > 1
    out = apply_transform(frame, "zoom", zoom=1.2)  # the centre 70x70, enlarged 1.2x
    assert out.shape == (84, 84) and (out[0] < 255).all()
    # row 42 of the input sits at 42 - 7 = 35 of the crop; its centre goes to (35.5) * 1.2 - 0.5 = 42.1
    assert out[:, 40].argmax() == 42 and out[42, 40] > 150
    np.testing.assert_array_equal(apply_transform(frame, "zoom", zoom=1.0), frame)


def test_shift_moves_right_and_down_and_fills_with_the_background():
    frame = np.full((84, 84), 87, np.uint8)
    frame[10, 20] = 236  # a ball
    frame[:, 0] = 0  # a dark left edge that the shift pushes out
    out = apply_transform(frame, "shift", shift=(6, -4))
    assert out[6, 26] == 236 and out[10, 20] == 87
    assert (out[:, :6] == 87).all() and (out[-4:] == 87).all()
    assert background(frame[None, None])[0, 0, 0, 0] == 87


def test_composition_applies_left_to_right_and_records_its_parameters():
    t = FrameTransform("rot90+invert", zoom=1.3)
    np.testing.assert_array_equal(t(FRAMES), 255 - np.rot90(FRAMES, 1, axes=(2, 3)))
    assert t.params() == {}  # zoom is not one of its parts
    z = FrameTransform("shift+gamma", shift=(1, 2), gamma=0.5)
    assert z.params() == {"shift": [1, 2], "gamma": 0.5}
    np.testing.assert_array_equal(z(FRAMES), apply_transform(apply_transform(FRAMES, "shift", shift=(1, 2)),
                                                             "gamma", gamma=0.5))


@pytest.mark.parametrize("name", [*EXACT, "rot90+invert", "transpose+vflip+invert"])
def test_inverse_undoes_transform(name):
    back = apply_transform(apply_transform(FRAMES, name), inverse_transform(name))
    np.testing.assert_array_equal(back, FRAMES)


@pytest.mark.parametrize("name", ["zoom", "shift", "gamma", "rot90+zoom"])
def test_a_lossy_transform_has_no_inverse(name):
    with pytest.raises(KtError, match="has no exact inverse"):
        inverse_transform(name)


@pytest.mark.parametrize("name", TRANSFORMS)
def test_transform_acts_alike_on_every_frame_and_keeps_order(name):
    t = FrameTransform(name, zoom=1.2, shift=(3, -2), gamma=2.0)
    out = t(FRAMES)
    for k in range(4):
        np.testing.assert_array_equal(out[:, k], t(FRAMES[:, k]))


def test_unknown_transform_part_and_game_are_refused_by_name():
    with pytest.raises(KtError, match="unknown part 'rot45' in 'rot90\\+rot45'"):
        split_transform("rot90+rot45")
    with pytest.raises(KtError, match="'rot45'"):
        apply_transform(FRAMES, "rot45")
    with pytest.raises(KtError, match=r"env.game: unknown ALE game 'pongg'.*pong"):
        check_game("pongg")
