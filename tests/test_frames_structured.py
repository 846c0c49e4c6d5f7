import numpy as np
import pytest
import torch

from ktrl.formats.frames.frame_cache import FrameCache, single_frame_map
from ktrl.formats.frames.generators import GENERATORS, STRUCTURED, build_generator
from ktrl.formats.frames.structured import (
    DIHEDRAL_XY,
    AffineGenerator,
    Chain,
    IntensityGenerator,
    RotationGenerator,
)
from ktrl.formats.frames.transforms import DIHEDRAL, apply_transform
from ktrl.formats.registry import load_generator, save_generator
from ktrl.unit_range import to_unit

FRAMES = np.random.default_rng(0).integers(0, 256, (2, 4, 84, 84), dtype=np.uint8)


def _affine(theta) -> AffineGenerator:
    g = AffineGenerator().eval()
    with torch.no_grad():
        g.theta.copy_(torch.tensor(theta, dtype=torch.float32))
    return g


@pytest.mark.parametrize("kind", STRUCTURED)
def test_a_structured_generator_starts_as_the_exact_identity(kind):
    g = build_generator(kind, 4, 1).eval()
    x = to_unit(torch.from_numpy(FRAMES))
    with torch.no_grad():
        torch.testing.assert_close(g(x), x, atol=1e-6, rtol=0)


@pytest.mark.parametrize("kind", GENERATORS)
def test_a_generator_knows_nothing_of_the_target(kind):
    """Built twice from the same seed, a generator starts the same: nothing but its kind and sizes
    goes in (the builder takes no target), so it starts identically for any target."""
    states = []
    for _ in range(2):
        torch.manual_seed(3)
        states.append(build_generator(kind, 4, 1).state_dict())
    assert states[0].keys() == states[1].keys()
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


def test_the_eight_dihedral_matrices_give_the_eight_dihedral_transforms_exactly():
    x = to_unit(torch.from_numpy(FRAMES))
    found = set()
    for m in DIHEDRAL_XY:
        g = _affine([[m[0][0], m[0][1], 0.0], [m[1][0], m[1][1], 0.0]])
        assert g.pixel_map_error() == 0.0
        with torch.no_grad():
            y = (g(x) * 255).round().byte().numpy()
        found |= {name for name in DIHEDRAL if np.array_equal(y, apply_transform(FRAMES, name))}
    assert found == set(DIHEDRAL)


def test_a_whole_pixel_shift_is_exact_and_a_zoom_is_bilinear():
    x = to_unit(torch.from_numpy(FRAMES))
    shifted = _affine([[1.0, 0.0, 2 * 3 / 84 + 0.001], [0.0, 1.0, 0.0]])  # read 3 pixels to the right
    assert shifted.pixel_map_error() < 0.1
    with torch.no_grad():
        y = shifted(x)
    torch.testing.assert_close(y[..., :-3], x[..., 3:], atol=0, rtol=0)
    torch.testing.assert_close(y[..., -3:], x[..., -1:].expand(-1, -1, -1, 3), atol=0, rtol=0)  # the edge
    assert _affine([[1.2, 0.0, 0.0], [0.0, 1.2, 0.0]]).pixel_map_error() > 1.0
    assert _affine([[0.7, 0.7, 0.0], [-0.7, 0.7, 0.0]]).pixel_map_error() == float("inf")


def test_affine_learns_by_gradient_while_training():
    g = AffineGenerator().train()
    x = torch.rand(2, 4, 84, 84)
    g(x).mean().backward()
    assert g.theta.grad is not None and float(g.theta.grad.abs().sum()) > 0


def test_intensity_map_is_exact_at_grey_levels_and_has_a_gradient_between_them():
    g = IntensityGenerator()
    with torch.no_grad():
        g.table.copy_(1.0 - torch.linspace(0, 1, 256))  # inversion
    x = to_unit(torch.from_numpy(FRAMES))
    torch.testing.assert_close(g(x), 1.0 - x, atol=1e-6, rtol=0)
    v = torch.tensor([0.5 / 255], requires_grad=True)
    g(v).sum().backward()
    assert float(v.grad) == pytest.approx(-1.0, rel=1e-3)


@pytest.mark.parametrize("make", [
    lambda: _affine([[0.0, -1.0, 0.0], [1.0, 0.0, 2 / 84]]),
    lambda: IntensityGenerator(),
    lambda: Chain(intensity=IntensityGenerator(), affine=_affine([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])),
    lambda: Chain(rotation=RotationGenerator(90.0)),
])
def test_frame_cache_maps_a_structured_generator_as_it_maps_the_stack(make):
    g = make().eval()
    frame_map = single_frame_map(g)
    assert frame_map is not None
    cache = FrameCache(frame_map, torch.device("cpu"))
    first = FRAMES
    second = np.concatenate([first[:, 1:], first[:, :1]], 1)  # the stack shifted by one step
    for obs in (first, second):
        with torch.no_grad():
            torch.testing.assert_close(cache(obs), g(to_unit(torch.from_numpy(obs))), atol=1e-6, rtol=0)


@pytest.mark.parametrize("kind", ["affine", "intensity", "affine+intensity", "resnet+affine"])
def test_a_saved_structured_generator_comes_back_the_same(tmp_path, kind):
    g = build_generator(kind, 4, 1).eval()
    with torch.no_grad():
        for p in g.parameters():
            p.add_(0.01 * torch.randn_like(p))
    save_generator(tmp_path / "g.pt", g, {"generator": kind})
    back = load_generator(tmp_path / "g.pt")
    x = to_unit(torch.from_numpy(FRAMES))
    with torch.no_grad():
        torch.testing.assert_close(back(x), g(x), atol=0, rtol=0)
