"""ktrl.g_t_check on real Pong: paired source and target games, Q_S's actions and G_T's errors."""

import math

import pytest
import torch
from conftest import tiny_params

from ktrl import g_t_check
from ktrl.config import Params, parse
from ktrl.errors import KtError
from ktrl.formats.frames.generators import build_generator
from ktrl.formats.frames.networks import QNetwork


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
