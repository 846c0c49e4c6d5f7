"""ktrl.movie: the GIF of Q_S through G_T playing the target task that a preset names."""

import numpy as np
import torch
import yaml
from conftest import tiny_params
from PIL import Image

from ktrl import movie
from ktrl.formats.frames.generators import build_generator
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import save_generator, save_qnetwork
from ktrl.presets import preset_params


def test_a_preset_names_the_target_task_that_the_movie_plays(tmp_path, capsys):
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(tiny_params(), sort_keys=False))
    torch.manual_seed(0)
    save_qnetwork(tmp_path / "q.pt", QNetwork(4, 0.25, True), {"game": "breakout"})  # Breakout's 4 actions
    g = build_generator("resnet_skip", 4, 1, downsampling=0)  # the identity at the start
    save_generator(tmp_path / "g.pt", g, {})
    out = tmp_path / "movie.gif"
    movie.main(["--preset", "breakout-moving-square-random-ms-no-lm-skip-dz-stack",
                "--params", str(tmp_path / "params.yaml"), "--q-source", str(tmp_path / "q.pt"),
                "--g-target", str(tmp_path / "g.pt"), "--out", str(out), "--steps", "6"])
    assert capsys.readouterr().out.strip().endswith("movie.gif")
    with Image.open(out) as gif:
        assert gif.n_frames == 3  # every second step of 6


def test_the_movie_plays_the_presets_target_task_through_g_t(tmp_path):
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(tiny_params(), sort_keys=False))
    params = preset_params("breakout-moving-square-random-ms-no-lm-skip-dz-stack", tmp_path / "params.yaml")
    torch.manual_seed(0)
    g = build_generator("resnet_skip", 4, 1, downsampling=0)  # the identity at the start
    pictures, scores = movie.record_transfer(params, QNetwork(4, 0.25, True), g, torch.device("cpu"), 4, 0)
    assert len(pictures) == len(scores) == 4 and scores[0] == "score 0"
    seen, made = pictures[0][:, :84], pictures[0][:, 86:]  # the target frame, a white gap, G_T of it
    np.testing.assert_array_equal(seen, made)
    # The red square of Breakout's moving-square variant, grey level 76, at its first place:
    # screen rows 154-159, columns 40-45 (84x84 rows 61-64, columns 21-23).
    assert (seen[61:65, 20:25] == 76).any() and not (seen[:, 30:] == 76).any()
