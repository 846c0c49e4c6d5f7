import dataclasses

import numpy as np
import pytest
import torch
from conftest import tiny_params

from ktrl.config import ConfigError, Params, parse
from ktrl.cyclegan import LossSettings, make_models, make_optimizers, sample_batch, update
from ktrl.errors import KtError
from ktrl.formats.frames.env_model import EnvModel
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.frames.generators import build_generator
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import load_generator, save_generator
from ktrl.image_pool import ImagePool
from ktrl.play import Transitions
from ktrl.q_views import PreciseQ


def _setup(generator: str, lambdas: dict[str, float]):
    params = parse(Params, tiny_params(), "params.yaml: ")
    cfg = dataclasses.replace(params.correspondence, generator=generator, bf16=False, pool_size=0)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    n = 16
    obs = rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8)
    mem = Transitions(obs, rng.integers(0, 6, n), np.zeros(n, np.float32), np.roll(obs, 1, 0),
                      np.zeros(n, bool), np.zeros(n, bool))
    q_net = PreciseQ(QNetwork(6, 0.25, True).eval().requires_grad_(False))
    f = EnvModel(6, 4, 2)
    f.reset_parameters()
    torch.nn.init.normal_(f.net.up[-1].weight, 0, 0.02)  # not the copy baseline: a real gradient
    f.eval().requires_grad_(False)
    models = make_models(cfg, torch.device("cpu"), FRAMES, (4, 84, 84))
    opts = make_optimizers(models, cfg)
    pools = (ImagePool(0, rng), ImagePool(0, rng))
    batch = sample_batch(mem, mem, 4, rng, torch.device("cpu"))
    weights = LossSettings({"gan": 1.0, "f": 0.0, **lambdas})
    return models, opts, pools, batch, q_net, f, weights, cfg


def _state(module):
    return {k: v.clone() for k, v in module.state_dict().items()}


@pytest.mark.parametrize("generator", ["rotation", "resnet", "resnet_rotation"])
def test_frozen_networks_stay_frozen_while_generators_learn_through_them(generator):
    models, opts, pools, batch, q_net, f, weights, cfg = _setup(generator, {"cyc": 1.0, "q": 1.0, "m": 1.0})
    q_before, f_before, g_before = _state(q_net), _state(f), _state(models.g_t)
    out = update(models, opts, pools, batch, q_net, f, weights, cfg)
    assert set(out) == {"gan", "cyc", "q", "m", "f", "total", "d"}
    for before, module in ((q_before, q_net), (f_before, f)):
        for k, v in module.state_dict().items():
            torch.testing.assert_close(v, before[k])
    assert any(not torch.equal(v, g_before[k]) for k, v in models.g_t.state_dict().items())


def _grad_from(term: str, generator: str) -> float:
    """Gradient norm on G_T's parameters from one term alone (the others weighted 0)."""
    lambdas = {"cyc": 0.0, "q": 0.0, "m": 0.0}
    models, opts, pools, batch, q_net, f, weights, cfg = _setup(generator, lambdas)
    from ktrl.cyclegan import generator_terms
    from ktrl.gan_losses import weighted_sum

    w = {"gan": 0.0, "cyc": 0.0, "q": 0.0, "m": 0.0, "f": 0.0, term: 1.0}
    terms, _ = generator_terms(models, batch, q_net, f, LossSettings(w))
    total = weighted_sum(terms, w)
    models.g_t.zero_grad()
    total.backward()
    return sum(float(p.grad.abs().sum()) for p in models.g_t.parameters() if p.grad is not None)


@pytest.mark.parametrize("term", ["cyc", "q", "m", "f", "id"])
def test_each_term_reaches_g_t_and_a_zero_weight_removes_it(term):
    assert _grad_from(term, "resnet") > 0.0
    models, opts, pools, batch, q_net, f, weights, cfg = _setup("resnet", {"cyc": 0.0, "q": 0.0, "m": 0.0})
    from ktrl.cyclegan import generator_terms
    from ktrl.gan_losses import weighted_sum

    terms, _ = generator_terms(models, batch, q_net, f, weights)
    total = weighted_sum(terms, {"gan": 0.0, "cyc": 0.0, "q": 0.0, "m": 0.0, "f": 0.0})
    models.g_t.zero_grad()
    total.backward()
    assert all(p.grad is None or float(p.grad.abs().sum()) == 0.0 for p in models.g_t.parameters())


@pytest.mark.parametrize("lambdas", [{"cyc": 0.0, "q": 0.0, "m": 1.0}, {"cyc": 1.0, "q": 0.0, "m": 1.0}])
@pytest.mark.parametrize("kind", ["rotation", "resnet_rotation"])
def test_angle_search_finds_the_inverse_of_an_unknown_quarter_turn(kind, lambdas):
    """F predicts a fixed source-like image; the target sees it turned by rot90. Only the angle
    that undoes the turn makes L_M small, and the search finds it from the data alone (with a
    ResNet in front, scoring the rotation layer alone; the ResNet is back afterwards)."""
    from ktrl.formats.frames.generators import rotation_of
    from ktrl.formats.frames.transforms import apply_transform
    from ktrl.start_search import search_start

    models, opts, pools, batch, q_net, f, weights, cfg = _setup(kind, lambdas)
    resnet = getattr(models.g_t, "resnet", None)
    torch.manual_seed(1)
    template = torch.nn.functional.avg_pool2d(torch.rand(1, 4, 84, 84), 9, 1, 4)
    turned = torch.from_numpy(apply_transform(template.numpy(), "rot90"))
    batch = batch._replace(real_t=turned.expand(4, -1, -1, -1), next_t=turned.expand(4, -1, -1, -1))

    def fixed_model(x, a):
        return template.expand(x.shape[0], -1, -1, -1)

    losses = search_start(models, FRAMES, batch, q_net, fixed_model, weights, 24, np.random.default_rng(0))
    assert len(losses) == 24
    found = rotation_of(models.g_t).degrees
    undo = rotation_of(models.g_t).__class__()
    matched = []
    for candidate in (90.0, -90.0):
        undo.angle.data.fill_(np.radians(candidate))
        if torch.allclose(undo(turned), template, atol=1e-4):
            matched.append(candidate)
    assert len(matched) == 1 and abs(found - matched[0]) <= 7.5
    assert getattr(models.g_t, "resnet", None) is resnet
    if lambdas["cyc"] > 0:  # and G_S's angle undoes G_T's
        assert abs((rotation_of(models.g_s).degrees + found + 180) % 360 - 180) <= 7.5


def test_with_l_m_the_only_rl_term_g_s_is_not_scored(monkeypatch):
    """L_M does not see G_S: where it is the only RL term weighted (the default, lambda_m alone),
    every G_S candidate ties, so none is scored (the full terms are never computed) and G_S keeps
    the first candidate."""
    import ktrl.start_search as corr
    from ktrl.formats.frames.generators import rotation_of

    models, opts, pools, batch, q_net, f, weights, cfg = _setup("rotation", {"cyc": 0.0, "q": 0.0, "m": 1.0})

    def never(*args, **kwargs):
        raise AssertionError("the search computed every term to score G_S")

    monkeypatch.setattr(corr, "generator_terms", never)
    corr.search_start(models, FRAMES, batch, q_net, f, weights, 24, np.random.default_rng(0))
    first = np.random.default_rng(0).uniform(0.0, 1.0) * 360.0 / 24
    assert rotation_of(models.g_s).degrees == pytest.approx(first, abs=1e-4)


@pytest.mark.parametrize("kind", ["resnet", "resnet_rotation"])
@pytest.mark.parametrize("framewise", [False, True])
def test_a_saved_generator_comes_back_with_its_downsampling(tmp_path, kind, framewise):
    g = build_generator(kind, 4, 1, downsampling=1, framewise=framewise).eval()
    save_generator(tmp_path / "g.pt", g, {"best_eval_reward": 0.0})
    back = load_generator(tmp_path / "g.pt")
    resnet = back if kind == "resnet" else back.resnet
    resnet = resnet.frame if framewise else resnet
    assert resnet.arch["downsampling"] == 1 and len(resnet.down) == 4 + 3
    assert resnet.down[1].in_channels == (1 if framewise else 4)
    x = torch.rand(2, 4, 84, 84)
    torch.testing.assert_close(back(x), g(x))


@pytest.mark.parametrize("options", [
    {"feature_weight": 1.0},
    {"identity_weight": 1.0, "cycle_change_weight": 5.0},
    {"cycle_quantize": True, "cycle_noise": 0.01},
    {"framewise": True},
])
@pytest.mark.parametrize("bf16", [False, True])
def test_every_option_gives_finite_terms_and_leaves_q_s_and_f_s_frozen(options, bf16):
    models, opts, pools, batch, q_net, f, weights, cfg = _setup("resnet", {"cyc": 1.0, "q": 1.0, "m": 1.0})
    cfg = dataclasses.replace(cfg, bf16=bf16, **options)
    models = make_models(cfg, torch.device("cpu"), FRAMES, (4, 84, 84))
    opts = make_optimizers(models, cfg)
    loss = LossSettings({"gan": 1.0, "cyc": 1.0, "q": 1.0, "m": 1.0, "f": cfg.feature_weight,
                         "id": cfg.identity_weight},
                        cfg.cycle_change_weight, cfg.cycle_quantize, cfg.cycle_noise)
    q_before, f_before, g_before = _state(q_net), _state(f), _state(models.g_t)
    out = update(models, opts, pools, batch, q_net, f, loss, cfg, torch.Generator().manual_seed(0))
    assert all(np.isfinite(v) for v in out.values())
    assert (out["f"] > 0.0) == (cfg.feature_weight > 0.0)
    assert ("id" in out) == (cfg.identity_weight > 0.0)  # computed, and in the loss curve, only where weighed
    for before, module in ((q_before, q_net), (f_before, f)):
        for k, v in module.state_dict().items():
            torch.testing.assert_close(v, before[k])
    assert any(not torch.equal(v, g_before[k]) for k, v in models.g_t.state_dict().items())


def _pong_like_template() -> np.ndarray:
    """(1,4,84,84) uint8: a grey field with bars, paddles and a ball at four grey levels, nowhere
    symmetric, so that every dihedral element moves it."""
    t = np.full((1, 4, 84, 84), 87, np.uint8)
    t[..., 0:6, :] = 236  # a top bar
    t[..., 20:36, 70:74] = 147  # a paddle on the right
    t[..., 50:62, 8:12] = 213  # another on the left, lower
    t[..., 40:42, 30:32] = 236  # the ball
    t[..., 70:80, 50:66] = 30  # a dark patch at the bottom right
    return t


@pytest.mark.parametrize(("kind", "spec", "kw"), [
    ("affine", "hflip", {}), ("affine", "transpose", {}), ("affine", "zoom", {"zoom": 1.2}),
    ("affine", "shift", {"shift": [6, -4]}), ("affine", "rot90+shift", {"shift": [6, -4]}),
    ("intensity", "gamma", {"gamma": 2.0}), ("intensity", "invert", {}),
    ("affine+intensity", "rot90+invert", {}),
])
def test_search_undoes_a_known_change_of_synthetic_frames(kind, spec, kw):
    """F predicts a fixed source-like frame; the target sees it through a transform. The search
    finds the map that undoes it from the data alone: the mirror and the shift exactly (nearest
    sampling), the zoom's scale, the gamma's and the inversion's curve. M_S holds the source frame."""
    from ktrl.formats.frames.transforms import FrameTransform
    from ktrl.start_search import search_start
    from ktrl.unit_range import to_unit

    models, opts, pools, batch, q_net, f, weights, cfg = _setup(kind, {"cyc": 0.0, "q": 0.0, "m": 1.0})
    template_u8 = _pong_like_template()
    template = to_unit(torch.from_numpy(template_u8))
    target = to_unit(torch.from_numpy(FrameTransform(spec, **kw)(template_u8)))
    batch = batch._replace(real_s=template.expand(4, -1, -1, -1), real_t=target.expand(4, -1, -1, -1),
                           next_t=target.expand(4, -1, -1, -1))

    def fixed_model(x, a):
        return template.expand(x.shape[0], -1, -1, -1)

    search_start(models, FRAMES, batch, q_net, fixed_model, weights, 24, np.random.default_rng(0))
    g = models.g_t.eval()
    with torch.no_grad():
        undone = g(target)
    if spec == "zoom":  # the border is lost: the centre comes back, and the scale is found
        theta = g.theta.detach()
        assert theta[0, 0] == pytest.approx(1.2) and theta[1, 1] == pytest.approx(1.2)
        assert float((undone - template)[..., 12:72, 12:72].abs().mean()) < 0.02
    elif "shift" in spec:  # what came in from outside is lost: the rest comes back exactly
        inside = (slice(None), slice(None), slice(4, 80), slice(0, 78))
        torch.testing.assert_close(undone[inside], template[inside], atol=1e-6, rtol=0)
    elif spec == "gamma":  # grey levels rounded by the target: back within a level or two
        assert float((undone - template).abs().max()) < 0.03
    else:
        torch.testing.assert_close(undone, template, atol=1e-6, rtol=0)


def _affine_run(tmp_path, stop_score: float | None = None, noop_max: int | None = None, **changes):
    """learn_correspondence with the affine generator on 8 random stacks through an untrained Q_S
    and F_S, one game per evaluation, `changes` to the tiny correspondence params."""
    from ktrl.checkpoint import Checkpointer
    from ktrl.correspondence import TargetTask, learn_correspondence
    from ktrl.runtime import make_rngs

    params = parse(Params, tiny_params(), "params.yaml: ")
    if noop_max is not None:
        params = dataclasses.replace(params, env=dataclasses.replace(params.env, noop_max=noop_max))
    cfg = dataclasses.replace(params.correspondence, generator="affine", eval_games=1, eval_envs=1,
                              bf16=False, **changes)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (8, 4, 84, 84), dtype=np.uint8)
    mem = Transitions(obs, rng.integers(0, 6, 8), np.zeros(8, np.float32), np.roll(obs, 1, 0),
                      np.zeros(8, bool), np.zeros(8, bool))
    q_net = QNetwork(6, 0.25, True)
    f = EnvModel(6, 4, 2)
    f.reset_parameters()
    ckpt = Checkpointer("c", {}, root=tmp_path)
    return learn_correspondence(cfg, LossSettings.of(params), TargetTask.of(params), 0, make_rngs(0), q_net,
                                f, mem, mem, torch.device("cpu"), ckpt, progress=False, stop_score=stop_score)


def test_eval_at_start_scores_the_searched_generator_before_any_update(tmp_path):
    """With eval_at_start, update 0 (the search's result) is evaluated and can be the G_T kept."""
    out = _affine_run(tmp_path, steps=2, eval_every=2, eval_at_start=True)
    assert [e["step"] for e in out.eval_curve] == [0, 2] and [s for s, _ in out.strips] == [0, 2]
    assert out.metrics["best_step"] in (0, 2) and "affine_theta" in out.metrics

def test_the_stop_score_is_a_fraction_of_a_winning_q_s_score():
    from ktrl.correspondence import stop_score

    cfg = parse(Params, tiny_params(), "params.yaml: ").correspondence
    on, off = dataclasses.replace(cfg, stop_fraction=0.9), dataclasses.replace(cfg, stop_fraction=0.0)
    assert stop_score(on, {"eval_mean_reward": 19.5}) == pytest.approx(17.55)
    assert stop_score(off, {"eval_mean_reward": 19.5}) is None
    assert stop_score(on, {"eval_mean_reward": -20.0}) is None and stop_score(on, {}) is None


@pytest.mark.parametrize("eval_at_start", [False, True])
def test_learning_stops_at_the_first_evaluation_at_the_stop_score(tmp_path, eval_at_start):
    """A stop score below any game's score ends learning at the first evaluation (update 0 with
    eval_at_start), with the G_T of that evaluation kept and the metrics written."""
    out = _affine_run(tmp_path, stop_score=-100.0, steps=6, eval_every=2, eval_at_start=eval_at_start,
                      log_every=4)
    first = 0 if eval_at_start else 2
    assert [e["step"] for e in out.eval_curve] == [first] and out.metrics["steps"] == first
    assert out.metrics["stopped_early"] and out.metrics["best_step"] == first
    assert [p["step"] for p in out.loss_curve] == ([] if eval_at_start else [2])


def test_eval_starts_plays_the_same_game_from_each_start_at_every_evaluation(tmp_path, monkeypatch):
    """With eval_starts an evaluation is one game per no-op start (3 with noop_max 4), from the same
    seeds each time, found once from the selection range, greedy unless eval_epsilon says otherwise;
    vector states have no such set."""
    import ktrl.correspondence as corr
    from ktrl.formats.vectors.format import VECTORS

    played = []
    real = corr.evaluate_transfer

    def spy(*args, **kw):
        played.append(args[7])
        return real(*args, **kw)

    explored = []
    real_eps = corr.epsilon_greedy

    def eps_spy(policy, epsilon, n_actions, rng):
        explored.append(epsilon)
        return real_eps(policy, epsilon, n_actions, rng)

    monkeypatch.setattr(corr, "evaluate_transfer", spy)
    monkeypatch.setattr(corr, "epsilon_greedy", eps_spy)
    out = _affine_run(tmp_path, noop_max=4, steps=4, eval_every=2, eval_starts=True)
    assert [e["step"] for e in out.eval_curve] == [2, 4] and played[0] == played[1] and len(played[0]) == 3
    assert explored == []  # greedy unless eval_epsilon > 0
    _affine_run(tmp_path / "eps", noop_max=4, steps=2, eval_every=2, eval_starts=True, eval_epsilon=0.5)
    assert explored == [0.5]
    with pytest.raises(KtError, match="correspondence.eval_starts: the vectors format"):
        VECTORS.start_seeds(parse(Params, tiny_params(), "p: ").env, 0)


def test_the_selection_games_play_and_the_stage_keeps_the_average_of_g_t(tmp_path, monkeypatch):
    """With correspondence.weight_average, each evaluation plays G_T's weights averaged over the
    updates so far (the first update's weights, then decay * average + (1 - decay) * weights), not
    the learnt ones, and the G_T kept is the one of its best evaluation."""
    import ktrl.correspondence as corr

    after, played = [], []
    real_update, real_eval = corr.update, corr.evaluate_transfer

    def update_spy(models, *args, **kw):
        out = real_update(models, *args, **kw)
        after.append({k: v.clone() for k, v in models.g_t.state_dict().items()})
        return out

    def eval_spy(q_net, g_t, *args, **kw):
        played.append({k: v.clone() for k, v in g_t.state_dict().items()})
        return real_eval(q_net, g_t, *args, **kw)

    monkeypatch.setattr(corr, "update", update_spy)
    monkeypatch.setattr(corr, "evaluate_transfer", eval_spy)
    decay = 0.5
    out = _affine_run(tmp_path, steps=4, eval_every=2, weight_average=decay)
    expected, average = [], None
    for i, weights in enumerate(after):
        average = ({k: v.clone() for k, v in weights.items()} if average is None else
                   {k: decay * average[k] + (1 - decay) * v for k, v in weights.items()})
        if i % 2 == 1:
            expected.append(average)
    assert len(played) == 2 and not torch.equal(played[1]["theta"], after[3]["theta"])
    for got, want in zip(played, expected, strict=True):
        for k in want:
            torch.testing.assert_close(got[k], want[k], rtol=0, atol=1e-6)
    kept = played[out.metrics["best_step"] // 2 - 1]
    for k, v in out.best_g_t.state_dict().items():
        torch.testing.assert_close(v, kept[k], rtol=0, atol=1e-6)


def test_coords_give_both_generators_the_coordinate_planes_and_are_refused_off_the_resnets(tmp_path):
    params = parse(Params, tiny_params(), "params.yaml: ")
    cfg = dataclasses.replace(params.correspondence, generator="resnet_skip", framewise=True, coords=True,
                              dead_zone=0.06)
    torch.manual_seed(0)
    models = make_models(cfg, torch.device("cpu"), FRAMES, (4, 84, 84))
    for g in models.generators():
        assert g.arch["coords"] is True and g.arch["dead_zone"] == 0.06 and g.frame.coords
    x = torch.rand(2, 4, 84, 84)
    torch.testing.assert_close(models.g_t(x), x, rtol=0, atol=0)  # still the identity at the start
    save_generator(tmp_path / "g.pt", models.g_t, {"best_eval_reward": 0.0})
    back = load_generator(tmp_path / "g.pt")
    assert back.frame.coords and back.frame.dead_zone == 0.06
    with pytest.raises(ConfigError, match="correspondence.coords: true applies to the frame generators "
                                          "resnet and resnet_skip, not 'rotation'; use false"):
        make_models(dataclasses.replace(cfg, generator="rotation", dead_zone=0.0), torch.device("cpu"),
                    FRAMES, (4, 84, 84))
    from ktrl.formats.vectors.format import VECTORS
    with pytest.raises(ConfigError, match="correspondence.coords: true applies to the frame generators "
                                          "resnet and resnet_skip, not 'mlp'; use false"):
        make_models(dataclasses.replace(cfg, generator="mlp", dead_zone=0.0), torch.device("cpu"),
                    VECTORS, (4,))


def test_a_dead_zone_changes_only_what_g_t_does_in_use_and_is_refused_off_resnet_skip(tmp_path):
    params = parse(Params, tiny_params(), "params.yaml: ")
    plain = dataclasses.replace(params.correspondence, generator="resnet_skip", framewise=True)
    zoned = dataclasses.replace(plain, dead_zone=0.06)
    built = []
    for cfg in (plain, zoned):
        torch.manual_seed(0)
        built.append((make_models(cfg, torch.device("cpu"), FRAMES, (4, 84, 84)), torch.rand(3)))
    (a, after_a), (b, after_b) = built
    torch.testing.assert_close(after_b, after_a)  # one RNG stream, as without a dead zone
    for x, y in zip(a.generators() + a.discriminators(), b.generators() + b.discriminators(), strict=True):
        for k, v in x.state_dict().items():
            torch.testing.assert_close(y.state_dict()[k], v)
    assert b.g_t.arch["dead_zone"] == 0.06 and "dead_zone" not in a.g_t.arch
    save_generator(tmp_path / "g.pt", b.g_t, {"best_eval_reward": 0.0})
    assert load_generator(tmp_path / "g.pt").frame.dead_zone == 0.06
    for kind in ("resnet", "rotation"):
        with pytest.raises(ConfigError, match=f"correspondence.dead_zone: 0.06 applies to the change of "
                                              f"generator resnet_skip, not '{kind}'; use 0"):
            make_models(dataclasses.replace(zoned, generator=kind), torch.device("cpu"), FRAMES, (4, 84, 84))
