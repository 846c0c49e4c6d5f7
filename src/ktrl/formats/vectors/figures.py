"""Pictures and checks of vector-state correspondences, the counterparts of the frame strips.

A frame strip shows a target frame beside G_T of it. For vector states the readable picture is
the map itself: G_T composed with the target map T, fitted as an affine map of the true state,
    G_T(T(s)) ~ M s + c,
is the identity (M = I, c = 0) exactly when G_T undoes T. M is reported in standard units of each
dimension (M_ij * std_j / std_i over the sample), so that an entry says how much of dimension j's
typical variation leaks into dimension i, whatever the dimensions' scales. The heatmap shows that
M, +1 red, 0 white, -1 blue, one labelled cell per pair of dimensions (row i: output dimension,
column j: true state dimension), with its colour scale.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ktrl.formats.vectors.envs import VectorMap


def composite_map(g_t: nn.Module, obs_t: np.ndarray, target_map: VectorMap,
                  device: torch.device) -> tuple[np.ndarray, np.ndarray, float]:
    """(M in standard units, c in standard units, rms residual in standard units) of the
    least-squares fit G_T(o) ~ M s + c, s = T^-1(o)."""
    states = target_map.invert(obs_t).astype(np.float64)
    was_training = g_t.training
    g_t.eval()
    with torch.no_grad():
        mapped = g_t(torch.from_numpy(obs_t).float().to(device)).cpu().numpy().astype(np.float64)
    g_t.train(was_training)
    design = np.concatenate([states, np.ones((len(states), 1))], 1)
    coef, *_ = np.linalg.lstsq(design, mapped, rcond=None)
    std = states.std(0) + 1e-12
    residual = (mapped - design @ coef) / std
    return coef[:-1].T * std[None, :] / std[:, None], coef[-1] / std, float(np.sqrt((residual ** 2).mean()))


def _colour(v: np.ndarray) -> np.ndarray:
    """values in [-1, 1] -> uint8 RGB: +1 red, 0 white, -1 blue."""
    v = np.clip(v, -1.0, 1.0)
    pos, neg = np.clip(v, 0, 1), np.clip(-v, 0, 1)
    return np.round(np.stack([1 - neg, 1 - pos - neg, 1 - pos], -1) * 255).astype(np.uint8)


def heatmap(matrix: np.ndarray, cell: int = 40) -> np.ndarray:
    """(d,d) values -> uint8 RGB picture: one cell per entry coloured +1 red, 0 white, -1 blue
    (values beyond clipped) with its value written in it, row i labelled out_i (G_T's output
    dimension) on the left, column j labelled s_j (the true state's dimension) below, and a colour
    scale on the right. The identity is a red diagonal of 1.00 on white."""
    from PIL import Image, ImageDraw

    d = len(matrix)
    left, top, bottom, bar, right = 40, 6, 34, 14, 40
    grid = np.kron(_colour(matrix), np.ones((cell, cell, 1), np.uint8))
    grid[::cell, :] = 160
    grid[:, ::cell] = 160
    width = left + d * cell + 12 + bar + right
    img = Image.new("RGB", (width, top + d * cell + bottom), "white")
    img.paste(Image.fromarray(grid), (left, top))
    draw = ImageDraw.Draw(img)
    for i in range(d):
        draw.text((4, top + i * cell + cell // 2 - 6), f"out_{i}", fill="black")
        draw.text((left + i * cell + cell // 2 - 9, top + d * cell + 3), f"s_{i}", fill="black")
        for j in range(d):
            draw.text((left + j * cell + 5, top + i * cell + cell // 2 - 6), f"{matrix[i, j]:+.2f}",
                      fill="black")
    draw.text((left, top + d * cell + 18), "rows: G_T(T(s)); columns: true s", fill="black")
    x0, h = left + d * cell + 12, d * cell
    scale = _colour(np.linspace(1.0, -1.0, h))[:, None, :].repeat(bar, 1)
    img.paste(Image.fromarray(scale), (x0, top))
    for value, y in ((1, 0), (0, h // 2), (-1, h - 1)):
        draw.text((x0 + bar + 4, top + y - 6), f"{value:+d}" if value else "0", fill="black")
    return np.asarray(img)


def mapping_sample(obs_t: np.ndarray, n: int = 512) -> np.ndarray:
    """A fixed, evenly spaced sample of target states (no RNG consumed)."""
    return obs_t[np.linspace(0, len(obs_t) - 1, min(n, len(obs_t))).astype(int)]
