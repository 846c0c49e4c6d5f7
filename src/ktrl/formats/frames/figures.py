"""Pictures and figures of frames: what a generator makes of target frames."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.errors import KtError
from ktrl.formats.frames.structured import AffineGenerator, IntensityGenerator
from ktrl.formats.frames.transforms import (
    FrameTransform,
    apply_transform,
    geometric_inverse,
    intensity_inverse,
    inverse_transform,
)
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


def structured_figure(plt: Any, metrics: dict[str, Any], truth: FrameTransform, title: str) -> Any | None:
    """What G_T's structured layers learned beside what would undo the target transform exactly:
    the affine matrix (learned | true, shifts in pixels) and the grey-level map at the target's
    levels (learned points on the true curve). None for a G_T without such layers. `truth` is the
    transform M_T recorded, used for this picture only."""
    theta, levels = metrics.get("affine_theta"), metrics.get("intensity_levels")
    if theta is None and levels is None:
        return None
    panels = (theta is not None) + (levels is not None)
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 3.6), squeeze=False)
    axes = list(axes[0])
    if theta is not None:
        ax = axes.pop(0)
        learned, true = np.array(theta, float), geometric_inverse(truth)
        for m in (learned, true):
            m[:, 2] *= 42.0  # shifts in pixels (the frame is 84 wide: 2 units)
        both = np.concatenate([learned, np.full((2, 1), np.nan), true], 1)
        ax.imshow(np.nan_to_num(both, nan=0.0), cmap="coolwarm", vmin=-1.5, vmax=1.5)
        for (i, j), v in np.ndenumerate(both):
            if not np.isnan(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=9)
        ax.set_xticks([0, 1, 2, 4, 5, 6], ["x", "y", "px", "x", "y", "px"])
        ax.set_yticks([0, 1], ["x'", "y'"])
        ax.set_title(f"affine G_T: learned | true inverse\n(pixel-map error "
                     f"{metrics.get('affine_pixel_map_error')} px)", fontsize=9)
    if levels is not None:
        ax = axes.pop(0)
        grey = np.array(sorted(int(k) for k in levels))
        ax.plot(grey, [levels[str(g)] for g in grey], "o", color="tab:green", label="learned")
        inverse = intensity_inverse(truth, grey)
        ax.plot(grey, inverse, "x", color="black", markersize=9, label="true inverse")
        ax.plot([0, 255], [0, 255], ":", color="gray", linewidth=1, label="identity")
        ax.set(xlabel="grey level of a target frame", ylabel="G_T's grey level", xlim=(-5, 260),
               ylim=(-5, 260))
        ax.set_title("intensity G_T at the target's grey levels", fontsize=9)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
