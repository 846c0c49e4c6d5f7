import math

import numpy as np
import pytest
import torch

from ktrl.formats.frames.generators import (
    FramewiseGenerator,
    PatchDiscriminator,
    ResnetGenerator,
    ResnetRotationGenerator,
    RotationGenerator,
    build_generator,
    set_fp32_output,
    to_signed,
)
from ktrl.formats.frames.transforms import apply_transform
from ktrl.formats.registry import load_generator, save_generator


def test_shapes_and_value_ranges():
    x = torch.rand(2, 4, 84, 84)
    for g in (ResnetGenerator(4, 4, 4, 2), ResnetRotationGenerator(4, 4, 1), RotationGenerator()):
        y = g(x)
        assert y.shape == x.shape and y.dtype == torch.float32
        assert float(y.detach().min()) >= 0.0 and float(y.detach().max()) <= 1.0
    f = ResnetGenerator(4, 1, 4, 3, n_actions=6, action_block=1, squash=False)
    assert f(x, torch.tensor([0, 5])).shape == (2, 1, 84, 84)
    d = PatchDiscriminator(4, 8, 3)
    assert d(x).shape == (2, 1, 8, 8)


@pytest.mark.parametrize("downsampling", [0, 1, 2])
def test_downsampling_sets_the_inner_size_and_keeps_the_frame_size(downsampling):
    g = ResnetGenerator(4, 4, 4, 1, downsampling=downsampling)
    x = torch.rand(2, 4, 84, 84)
    inner = g.down(x)
    assert inner.shape == (2, 4 * 2 ** downsampling, 84 // 2 ** downsampling, 84 // 2 ** downsampling)
    assert g(x).shape == x.shape
    assert g.arch["downsampling"] == downsampling
    # a residual block costs the same at every depth: channels double as each side halves
    side = 84 // 2 ** downsampling
    assert g.blocks[0].body[1].weight.numel() * side * side == 9 * 4 * 4 * 84 * 84


def test_action_changes_the_output_of_an_action_generator():
    torch.manual_seed(0)
    f = ResnetGenerator(4, 1, 4, 3, norm="batch", n_actions=6, action_block=1).eval()
    x = torch.rand(1, 4, 84, 84)
    assert not torch.allclose(f(x, torch.tensor([0])), f(x, torch.tensor([3])))
    # instance norm removes the per-channel constant that constant action planes add: blind
    blind = ResnetGenerator(4, 1, 4, 3, norm="instance", n_actions=6, action_block=1)
    torch.testing.assert_close(blind(x, torch.tensor([0])), blind(x, torch.tensor([3])))
    with pytest.raises(ValueError, match="needs an action"):
        f(x)


def test_rotation_starts_at_identity_and_rotates_exactly_by_quarter_turns():
    g = RotationGenerator()
    x = torch.rand(1, 4, 84, 84)
    torch.testing.assert_close(g(x), x)
    frames = x.numpy()
    matches = {}
    for degrees in (90.0, -90.0):
        g.angle.data = torch.tensor(math.radians(degrees))
        y = g(x).detach().numpy()
        matches[degrees] = [name for name in ("rot90", "rot270")
                            if np.allclose(y, apply_transform(frames, name), atol=1e-4)]
    assert sorted(matches[90.0] + matches[-90.0]) == ["rot270", "rot90"]


def test_rotation_generator_recovers_a_known_rotation_of_synthetic_frames():
    """From the identity, gradient descent on L1 finds the angle that undoes a 30 degree turn."""
    torch.manual_seed(0)
    # smooth blobs: a loss surface with a wide basin, as real frames give through the GAN
    base = torch.nn.functional.avg_pool2d(torch.rand(8, 4, 84, 84), 9, 1, 4)
    base = torch.nn.functional.avg_pool2d(base, 9, 1, 4)
    truth = RotationGenerator()
    truth.angle.data = torch.tensor(math.radians(30.0))
    with torch.no_grad():
        target = truth(base)
    g = RotationGenerator()
    opt = torch.optim.Adam(g.parameters(), lr=0.02)
    for _ in range(300):
        loss = (g(base) - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert abs(g.degrees - 30.0) < 1.0


def test_rotation_in_eval_mode_is_the_exact_quarter_turn_when_near_it():
    """Nearest sampling in eval mode: within a quarter degree of -90, the frame is exactly
    np.rot90 (clockwise as displayed), no blur; training mode stays bilinear (differentiable)."""
    import numpy as np

    from ktrl.formats.frames.generators import RotationGenerator

    x = torch.rand(2, 4, 84, 84)
    want = torch.from_numpy(np.rot90(x.numpy(), -1, axes=(-2, -1)).copy())
    for degrees in (-90.0, -89.8, -90.2):
        g = RotationGenerator(degrees).eval()
        inner = (slice(None), slice(None), slice(1, -1), slice(1, -1))
        torch.testing.assert_close(g(x)[inner], want[inner], rtol=0, atol=0)
    g = RotationGenerator(-89.8).train()
    assert not torch.equal(g(x)[:, :, 1:-1, 1:-1], want[:, :, 1:-1, 1:-1])


def test_an_exact_copy_reaches_the_discriminator_bit_identical_to_the_real_state_under_bf16():
    frames = np.random.default_rng(0).integers(0, 256, (2, 4, 84, 84), dtype=np.uint8)
    x = torch.from_numpy(frames).float() / 255
    copy = RotationGenerator().eval()  # angle 0, nearest sampling: an exact copy
    d = PatchDiscriminator(4, 8, 3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        fake = copy(x)
        assert torch.equal(to_signed(fake), to_signed(x))
        assert torch.equal(d(fake), d(x))
        # a bf16 input takes the same fp32 step to [-1, 1] as an fp32 one
        assert to_signed(x.bfloat16()).dtype == torch.float32


def test_a_correspondence_resnet_gives_fp32_values_under_bf16_autocast():
    """A bf16 sigmoid can give 0.341797 but never a real background pixel's 87/255 = 0.341176."""
    x = torch.rand(2, 4, 84, 84)
    for g in (ResnetGenerator(4, 4, 4, 1, out_fp32=True), FramewiseGenerator(4, 1)):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            y = g(x)
        assert y.dtype == torch.float32
        assert not torch.equal(y, y.bfloat16().float())  # values off the bf16 grid exist
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert ResnetGenerator(4, 4, 4, 1)(x).dtype == torch.bfloat16  # F_S's default path, unchanged


def test_set_fp32_output_changes_no_weight_and_only_the_last_layer_s_rounding():
    from ktrl.formats.frames.env_model import EnvModel

    torch.manual_seed(0)
    f = EnvModel(6, 4, 2).eval()
    before = {k: v.clone() for k, v in f.state_dict().items()}
    x, a = torch.rand(2, 4, 84, 84), torch.tensor([0, 3])
    plain = f(x, a)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        rounded = f(x, a)
    set_fp32_output(f)
    assert all(torch.equal(v, before[k]) for k, v in f.state_dict().items())
    torch.testing.assert_close(f(x, a), plain)  # no autocast: the same numbers
    with torch.autocast("cpu", dtype=torch.bfloat16):
        precise = f(x, a)
    assert precise.dtype == torch.float32
    assert float((precise - plain).abs().max()) < float((rounded.float() - plain).abs().max())


def test_the_rotation_layer_computes_in_fp32_under_bf16_autocast():
    g = RotationGenerator(3.0).train()  # bilinear, off the pixel grid
    x = torch.rand(2, 4, 84, 84)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = g(x)
    assert y.dtype == torch.float32
    torch.testing.assert_close(y, g(x), rtol=0, atol=0)


def test_the_framewise_generator_never_mixes_the_frames_of_a_stack():
    torch.manual_seed(0)
    g = FramewiseGenerator(4, 1).eval()
    x = torch.rand(2, 4, 84, 84)
    y = g(x)
    x2 = x.clone()
    x2[:, 0] = torch.rand(2, 84, 84)
    y2 = g(x2)
    assert not torch.allclose(y2[:, 0], y[:, 0])
    torch.testing.assert_close(y2[:, 1:], y[:, 1:])
    torch.testing.assert_close(y[:, 2], g.frame(x[:, 2:3])[:, 0])  # one single-frame map for each


@pytest.mark.parametrize("framewise", [False, True])
def test_a_skip_resnet_starts_as_the_exact_identity_and_learns_to_erase_a_patch(framewise):
    torch.manual_seed(0)
    g = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=framewise)
    x = torch.randint(0, 256, (2, 4, 84, 84)).float() / 255.0
    torch.testing.assert_close(g(x), x, rtol=0, atol=0)
    # On a dark screen with sparse objects, learn to erase a fixed 2x4 block (a distractor).
    x = (torch.rand(2, 4, 84, 84) < 0.01).float() * 0.3
    x[:, :, 40:42, 40:44] = 0.75
    want = x.clone()
    want[:, :, 40:42, 40:44] = 0.0
    opt = torch.optim.Adam(g.parameters(), lr=1e-3)
    for _ in range(40):
        opt.zero_grad()
        loss = ((g(x) - want) ** 2).mean()
        loss.backward()
        opt.step()
    y = g(x).detach()
    assert float(((y - want) ** 2).mean()) < 0.1 * float(((x - want) ** 2).mean())
    assert float(y[:, :, 40:42, 40:44].max()) < 0.1
    assert float(y.min()) >= 0.0 and float(y.max()) <= 1.0


def test_a_skip_resnet_needs_as_many_channels_out_as_in_and_other_resnets_keep_their_arch():
    with pytest.raises(ValueError, match="skip: a generator of 4 channels in gives 1 out"):
        ResnetGenerator(4, 1, 4, 1, skip=True)
    assert "skip" not in ResnetGenerator(4, 1, 4, 1, n_actions=6, squash=False).arch  # F_S files as before
    assert ResnetGenerator(4, 4, 4, 1, skip=True).arch["skip"] is True


def test_a_skip_resnets_dead_zone_snaps_small_changes_in_use_only_and_round_trips(tmp_path):
    torch.manual_seed(0)
    g = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=True, dead_zone=0.06)
    last = g.frame.up[-1]
    torch.nn.init.zeros_(last.weight)
    x = torch.full((1, 4, 84, 84), 0.5)
    x[:, :, 10:12, 10:14] = 0.8  # a bright block that the change below darkens by more than 0.06
    with torch.no_grad():
        last.bias.fill_(-0.03)  # a haze over the whole frame
        torch.testing.assert_close(g.train()(x), x - 0.03)  # learning sees the raw change
        torch.testing.assert_close(g.eval()(x), x, rtol=0, atol=0)  # in use the haze is gone
        last.bias.fill_(-0.3)
        torch.testing.assert_close(g.eval()(x), x - 0.3)  # a change above the zone stays whole
    assert g.arch["dead_zone"] == 0.06
    save_generator(tmp_path / "g.pt", g, {"generator": "resnet_skip"})
    back = load_generator(tmp_path / "g.pt")
    assert back.frame.dead_zone == 0.06
    torch.testing.assert_close(back.eval()(x), g.eval()(x))
    assert "dead_zone" not in build_generator("resnet_skip", 4, 1, downsampling=0).arch  # files as before


def test_a_dead_zone_belongs_to_a_skip_generator_alone():
    with pytest.raises(ValueError, match="dead_zone: 0.05 applies to resnet_skip, not 'resnet'"):
        build_generator("resnet", 4, 1, dead_zone=0.05)
    with pytest.raises(ValueError, match="dead_zone: 0.05 applies to a skip generator's change only"):
        ResnetGenerator(4, 4, 4, 1, dead_zone=0.05)


def test_coordinate_planes_let_a_skip_resnet_change_a_patch_by_where_it_is(tmp_path):
    torch.manual_seed(0)
    plain = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=True)
    placed = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=True, coords=True)
    assert "coords" not in plain.arch and "coords" not in plain.frame.arch  # files as before
    assert placed.arch["coords"] is True and placed.frame.down[1].in_channels == 3
    x = torch.zeros(1, 4, 84, 84)
    x[:, :, 30:33, 30:33] = 0.5  # the same patch at two places, far from the borders
    x[:, :, 50:53, 50:53] = 0.5
    torch.testing.assert_close(placed(x), x, rtol=0, atol=0)  # the identity at the start, as without
    with torch.no_grad():
        for g in (plain, placed):
            torch.nn.init.normal_(g.frame.up[-1].weight, 0.0, 0.05)
        a, b = plain(x) - x, placed(x) - x
    torch.testing.assert_close(a[..., 30:33, 30:33], a[..., 50:53, 50:53])  # convolutions: alike
    assert float((b[..., 30:33, 30:33] - b[..., 50:53, 50:53]).abs().max()) > 1e-3  # by place
    save_generator(tmp_path / "g.pt", placed, {"generator": "resnet_skip"})
    back = load_generator(tmp_path / "g.pt")
    assert back.frame.coords
    torch.testing.assert_close(back(x), placed(x))
    with pytest.raises(ValueError, match="coords: applies to resnet and resnet_skip, not 'rotation'"):
        build_generator("rotation", 4, 1, coords=True)
