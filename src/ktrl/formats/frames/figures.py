"""Pictures and figures of frames: what a generator makes of target frames."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.errors import KtError
from ktrl.formats.frames.structured import AffineGenerator, IntensityGenerator
from ktrl.formats.frames.transforms import apply_transform, inverse_transform
from ktrl.images import frames_grid
from ktrl.unit_range import to_unit


def frames_strip(g_t: nn.Module, frames_t: torch.Tensor) -> np.ndarray:
    """Target frames (top row) above their mapped frames G_T(s) (bottom row), newest frame of
    each stack, as one uint8 image."""
    was_training = g_t.training
    g_t.eval()
    with torch.no_grad():
        mapped = g_t(frames_t)
    g_t.train(was_training)

    def row(x: torch.Tensor) -> np.ndarray:
        return (x[:, -1].float().clamp(0, 1) * 255).round().byte().cpu().numpy()

    return frames_grid([row(frames_t), row(mapped)])


def structured_metrics(g_t: nn.Module, obs_t: np.ndarray, spec: str | None,
                       device: torch.device) -> dict[str, Any]:
    """What G_T's structured layers learned (the affine matrix, how far it is from an exact pixel
    map, the value of each grey level of `obs_t`) and, where the target transform `spec` has an
    exact inverse, G_T(obs_t) against that inverse: mean absolute difference in grey levels and the
    fraction of pixels equal once rounded."""
    out: dict[str, Any] = {}
    for m in g_t.modules():
        if isinstance(m, AffineGenerator):
            out["affine_theta"] = [[round(v, 4) for v in row] for row in m.theta.detach().tolist()]
            err = m.pixel_map_error()
            out["affine_pixel_map_error"] = round(err, 3) if math.isfinite(err) else None
        elif isinstance(m, IntensityGenerator):
            curve = m.curve().cpu().numpy()
            out["intensity_levels"] = {str(v): round(float(curve[v]) * 255.0, 1) for v in np.unique(obs_t)}
    try:
        inverse = inverse_transform(spec) if spec else None
    except KtError:
        inverse = None
    if inverse is not None:
        was_training = g_t.training
        g_t.eval()
        with torch.no_grad():
            mapped = (g_t(to_unit(torch.from_numpy(obs_t).to(device))).float().clamp(0, 1) * 255).round()
        g_t.train(was_training)
        truth = torch.from_numpy(apply_transform(obs_t, inverse)).float().to(device)
        if truth.shape == mapped.shape:
            out["true_inverse_l1"] = round(float((mapped - truth).abs().mean()), 3)
            out["true_inverse_exact_fraction"] = round(float((mapped == truth).float().mean()), 4)
    return out
