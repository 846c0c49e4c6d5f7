import numpy as np
import torch
from PIL import Image

from ktrl.formats.frames.env_model import EnvModel
from ktrl.formats.frames.format import FRAMES
from ktrl.images import frames_grid, labelled, save_png
from ktrl.play import Transitions


def test_frames_grid_puts_rows_of_frames_between_white_gaps():
    a, b = np.zeros((3, 4, 5), np.uint8), np.full((3, 4, 5), 100, np.uint8)
    grid = frames_grid([a, b], gap=2)
    assert grid.shape == (2 * 4 + 2, 3 * 5 + 2 * 2)
    assert (grid[:4, :5] == 0).all() and (grid[6:, :5] == 100).all() and (grid[4:6] == 255).all()


def test_labels_add_a_title_band_and_a_row_margin_with_text():
    image = np.full((20, 30), 87, np.uint8)
    plain = labelled(image, scale=2)
    assert plain.size == (60, 40)
    out = labelled(image, scale=2, title="19.0", rows=("target s", "G_T(s)"))
    margin, band = out.width - 60, out.height - 40
    assert margin > 20 and band > 10
    px = np.asarray(out)
    assert (px[band:, margin:] == 87).all()  # the picture itself is untouched
    assert (px[:band, margin:] < 128).any()  # the title is drawn
    assert (px[band:band + 20, :margin] < 128).any() and (px[band + 20:, :margin] < 128).any()  # both rows


def test_a_title_longer_than_the_picture_widens_it():
    title = "resnet G_T, update 400: Q_S(G_T(s)) scores 20.0"
    out = labelled(np.zeros((10, 10), np.uint8), scale=2, title=title)
    px = np.asarray(out)
    assert out.width > 200 and (px[:16, 150:] < 128).any()  # the end of the title is on the picture


def test_the_heatmap_has_labels_values_and_a_colour_scale():
    from ktrl.formats.vectors.figures import heatmap

    m = np.eye(3)
    m[0, 1] = -0.5
    img = heatmap(m, cell=40)
    assert img.dtype == np.uint8 and img.ndim == 3
    left, top = 40, 6
    cell = img[top + 45: top + 75, left + 45: left + 75]  # inside the (1, 1) cell: +1, red
    assert (cell == [255, 0, 0]).all(axis=-1).mean() > 0.5
    assert (cell < 100).all(axis=-1).any()  # its value, written in black
    blue = img[top + 5: top + 35, left + 45: left + 75]  # (0, 1): -0.5, light blue
    assert ((blue == [127, 127, 255]) | (blue == [128, 128, 255])).all(axis=-1).mean() > 0.5
    assert (img[top:top + 120, :left] < 100).any()  # row labels
    assert (img[top + 120:, left:left + 120] < 100).any()  # column labels
    bar = img[top:top + 120, left + 120 + 12: left + 120 + 26]
    assert tuple(bar[0, 0]) == (255, 0, 0) and tuple(bar[-1, 0]) == (0, 0, 255)  # the scale, +1 to -1


def test_save_png_writes_the_labelled_picture(tmp_path):
    path = tmp_path / "strip.png"
    save_png(path, np.zeros((10, 10), np.uint8), scale=3, title="t", rows=("a",))
    with Image.open(path) as im:
        assert im.mode == "RGB" and im.width > 30 and im.height > 30
    save_png(path, np.zeros((10, 10), np.uint8), scale=3)
    with Image.open(path) as im:
        assert im.mode == "L" and im.size == (30, 30)


def test_env_model_picture_has_a_row_per_name_and_an_error_row():
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (6, 4, 84, 84), dtype=np.uint8)
    data = Transitions(obs, rng.integers(0, 6, 6), np.zeros(6, np.float32), obs, np.zeros(6, bool),
                       np.zeros(6, bool))
    torch.manual_seed(0)
    picture = FRAMES.env_model_picture(EnvModel(6, 4, 1).eval(), data, np.arange(6), "cpu")
    rows = len(FRAMES.layout.env_model_rows)
    assert picture.shape == (rows * 84 + (rows - 1) * 2, 6 * 84 + 5 * 2)
    pred = picture[2 * 86: 2 * 86 + 84, :84].astype(int)
    true = picture[86: 86 + 84, :84].astype(int)
    error = picture[3 * 86:, :84].astype(int)
    assert np.array_equal(error, 255 - np.minimum(255, 4 * np.abs(pred - true)))
