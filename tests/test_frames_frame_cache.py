"""FrameCache: G_T of frame stacks in play, each frame mapped once, equal to G_T itself."""

import numpy as np
import pytest
import torch

from ktrl.formats.frames.frame_cache import FrameCache, single_frame_map
from ktrl.formats.frames.generators import (
    FramewiseGenerator,
    ResnetGenerator,
    ResnetRotationGenerator,
    RotationGenerator,
)
from ktrl.unit_range import to_unit


def _stacks(rng, steps: int, n: int, reset_at: int):
    """Frame stacks of n environments over `steps` steps, each a shifted window of its frames;
    environment 1 starts a new game (an unrelated stack) at step `reset_at`."""
    frames = rng.integers(0, 256, (n, steps + 3, 20, 20), dtype=np.uint8)
    out = []
    for t in range(steps):
        obs = np.stack([frames[i, t:t + 4] for i in range(n)])
        if t == reset_at:
            obs[1] = rng.integers(0, 256, (4, 20, 20), dtype=np.uint8)
        out.append(obs)
    return out


def _rotated(g):
    (g.rotation if hasattr(g, "rotation") else g).angle.data.fill_(np.radians(-90.0))
    return g


@pytest.mark.parametrize("make", [
    lambda: FramewiseGenerator(4, 1, downsampling=0),
    lambda: _rotated(RotationGenerator()),
    lambda: _rotated(ResnetRotationGenerator(filters=4, blocks=1, downsampling=0, framewise=True)),
])
def test_cached_play_equals_the_generator_and_maps_each_frame_once(make):
    torch.manual_seed(0)
    g = make().eval()
    cache = FrameCache(single_frame_map(g), torch.device("cpu"))
    stacks = _stacks(np.random.default_rng(0), steps=12, n=3, reset_at=6)
    with torch.no_grad():
        for obs in stacks:
            torch.testing.assert_close(cache(obs), g(to_unit(torch.from_numpy(obs))), atol=1e-5, rtol=0)
    # 4 frames for every stack at the start, 1 for a shifted stack; environment 1's stack at the
    # reset and the one after it (its old game again here) are no shifts: 4 frames each
    assert cache.frames_mapped == 3 * 4 + (len(stacks) - 1) * 3 + 2 * 3


def test_a_generator_that_mixes_the_frames_has_no_single_frame_map():
    assert single_frame_map(ResnetGenerator(4, 4, 4, 1)) is None
    assert single_frame_map(ResnetRotationGenerator(filters=4, blocks=1, framewise=False)) is None
