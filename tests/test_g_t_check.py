"""ktrl.g_t_check on real Pong: paired source and target games, Q_S's actions and G_T's errors."""

import json
import math
import sys
import textwrap

import pytest
import torch
import yaml
from conftest import tiny_params

from ktrl import g_t_check, movie
from ktrl.config import Params, parse
from ktrl.cyclegan import with_dead_zone
from ktrl.errors import KtError
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.frames.generators import build_generator
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import save_generator, save_qnetwork
from ktrl.formats.vectors.format import VECTORS
from ktrl.formats.vectors.networks import MLPQNetwork


def _run(angle_degrees: float, steps: int = 6) -> dict:
    data = tiny_params()
    data["target"]["transform"] = "rot90"
    params = parse(Params, data, "params.yaml: ")
    torch.manual_seed(0)
    q = QNetwork(6, params.source.width, params.source.layer_norm)
    g = build_generator("rotation", 4, 1)
    with torch.no_grad():
        g.angle.fill_(math.radians(angle_degrees))
    return g_t_check.check(params, q, g, torch.device("cpu"), steps)


def test_the_exact_inverse_gives_q_s_its_own_actions_and_no_error():
    r = _run(-90.0)
    assert r["states"] == 6 * 2 and r["same_action_through_g_t"] == 1.0
    assert r["mean_abs_error"]["every element"] == 0.0
    assert r["mean_abs_error"]["changed by the transform"] == 0.0
    shares = r["share_of_elements"]
    assert shares["every element"] == 1.0 and 0.0 < shares["changed by the transform"] < 1.0
    parts = ("changed by the transform", "moving in s", "the rest")
    assert sum(shares[k] for k in parts) == pytest.approx(1.0)
    assert "argmax Q_S the same as on s: through G_T 1.000" in g_t_check.report(r)


def test_a_g_t_that_leaves_the_target_as_it_is_errs_where_the_transform_changed_it():
    r = _run(0.0)
    assert r["same_action_through_g_t"] == r["same_action_without_g_t"]  # G_T(t) is t, pixel for pixel
    errors = r["mean_abs_error"]
    assert errors["changed by the transform"] > 0.0 and errors["the rest"] == 0.0


def test_no_steps_is_refused():
    with pytest.raises(KtError, match="--steps"):
        g_t_check.main(["--steps", "0"])


def _skip_g_t_on_pong(tmp_path, change: float, steps: int) -> tuple[dict, torch.nn.Module, list[str]]:
    """Identity-target Pong params, a Q_S and a resnet_skip G_T that adds `change` to every pixel,
    saved under tmp_path: the params, G_T and g_t_check's arguments for them."""
    data = tiny_params()
    data["target"]["transform"] = "identity"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    params = parse(Params, data, "params.yaml: ")
    torch.manual_seed(0)
    save_qnetwork(tmp_path / "q.pt", QNetwork(6, params.source.width, params.source.layer_norm), {})
    g = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=True)
    with torch.no_grad():
        g.frame.up[-1].bias.fill_(change)
    save_generator(tmp_path / "g.pt", g, {})
    return data, g, ["--params", str(tmp_path / "params.yaml"), "--q-source", str(tmp_path / "q.pt"),
                     "--g-target", str(tmp_path / "g.pt"), "--steps", str(steps)]


def test_a_dead_zone_given_to_the_check_removes_a_skip_g_ts_faint_haze(tmp_path, capsys):
    _, g, common = _skip_g_t_on_pong(tmp_path, 0.03, 3)  # a faint change over the whole frame, nothing else
    for extra, out in (([], "plain.json"), (["--dead-zone", "0.06"], "zoned.json")):
        g_t_check.main([*common, *extra, "--out", str(tmp_path / out)])
    plain, zoned = (json.loads((tmp_path / n).read_text()) for n in ("plain.json", "zoned.json"))
    assert plain["mean_abs_error"]["the rest"] == pytest.approx(0.03, abs=1e-6)
    assert zoned["mean_abs_error"]["every element"] == 0.0 and zoned["same_action_through_g_t"] == 1.0
    assert zoned["dead_zone"] == 0.06 and "dead_zone" not in plain
    assert "G_T's dead zone 0.06" in capsys.readouterr().out
    zoned_file = with_dead_zone(g, "resnet_skip", FRAMES, 0.06)
    save_generator(tmp_path / "g.pt", zoned_file, {})
    g_t_check.main([*common, "--out", str(tmp_path / "own.json")])
    assert json.loads((tmp_path / "own.json").read_text()) == zoned  # the file's own dead zone, recorded
    with pytest.raises(KtError, match=r"--dead-zone: 1.0; give a value in \[0, 1\)"):
        g_t_check.main([*common, "--dead-zone", "1.0"])


def test_behind_the_gate_a_g_t_that_dims_everything_errs_less_on_pongs_moving_pixels(tmp_path, capsys):
    data, _, common = _skip_g_t_on_pong(tmp_path, -0.2, 4)  # every pixel 0.2 darker
    for extra, out in (([], "plain.json"), (["--still-gate"], "gated.json")):
        g_t_check.main([*common, *extra, "--out", str(tmp_path / out)])
    plain, gated = (json.loads((tmp_path / n).read_text()) for n in ("plain.json", "gated.json"))
    assert plain["mean_abs_error"]["moving in s"] > 0.0 and "still_gate" not in plain
    # "moving in s" also holds pixels of the oldest frame that moved before it, still in the stack.
    assert gated["mean_abs_error"]["moving in s"] < plain["mean_abs_error"]["moving in s"] / 2
    assert 0.0 < gated["mean_abs_error"]["the rest"] < plain["mean_abs_error"]["the rest"]
    assert gated["still_gate"] is True
    assert "behind the still gate" in capsys.readouterr().out
    data["evaluate"]["still_gate"] = True  # as a -still preset sets it: checked as evaluate plays it
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    g_t_check.main([*common, "--out", str(tmp_path / "own.json")])
    assert json.loads((tmp_path / "own.json").read_text()) == gated
    gif = movie.write_movie(parse(Params, data, "params.yaml: "), tmp_path / "q.pt", tmp_path / "g.pt",
                            tmp_path / "m.gif", steps=4, still_gate=True)
    assert gif.stat().st_size > 0


def test_a_target_env_that_is_not_the_source_seen_through_a_map_is_refused(tmp_path, monkeypatch):
    """CartPole-v1 beside a build of it, defined outside the project, that pays 2 a step."""
    (tmp_path / "doublepole.py").write_text(textwrap.dedent('''
        import gymnasium as gym
        from gymnasium.envs.classic_control import CartPoleEnv

        class DoublePole(CartPoleEnv):
            def step(self, action):
                obs, reward, terminated, truncated, info = super().step(action)
                return obs, 2 * reward, terminated, truncated, info

        gym.register("DoublePole-v0", entry_point=DoublePole, max_episode_steps=500)
    '''))
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    data = tiny_params()
    data["env"]["game"] = "CartPole-v1"
    data["target"].update(transform="identity", env="doublepole:DoublePole-v0")
    data["correspondence"]["generator"] = "linear"
    params = parse(Params, data, "params.yaml: ")
    torch.manual_seed(0)
    q = MLPQNetwork(2, 4, params.source.mlp_hidden, params.source.layer_norm)
    g = VECTORS.generator(params.correspondence, (4,))
    with pytest.raises(KtError, match="target: step 0 of the paired games scored differently"):
        g_t_check.check(params, q, g, torch.device("cpu"), 10)
    sys.modules.pop("doublepole", None)
