"""Pictures and checks of vector-state correspondences, the counterparts of the frame strips.

A frame strip shows a target frame beside G_T of it. For vector states the readable picture is
the map itself: G_T composed with the target map T, fitted as an affine map of the true state,
    G_T(T(s)) ~ M s + c,
is the identity (M = I, c = 0) exactly when G_T undoes T. M is reported in standard units of each
dimension (M_ij * std_j / std_i over the sample), so that an entry says how much of dimension j's
typical variation leaks into dimension i, whatever the dimensions' scales. The heatmap shows that
M, +1 red, 0 white, -1 blue, one cell per pair of dimensions (row i: output dimension, column j:
true state dimension).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ktrl.vector_envs import VectorMap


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


def heatmap(matrix: np.ndarray, cell: int = 16) -> np.ndarray:
    """(d,d) values -> (d*cell, d*cell, 3) uint8 RGB image: +1 red, 0 white, -1 blue, values
    beyond clipped; grey grid lines. The identity is a red diagonal on white."""
    v = np.clip(matrix, -1.0, 1.0)
    pos, neg = np.clip(v, 0, 1), np.clip(-v, 0, 1)
    rgb = np.stack([1 - neg, 1 - pos - neg, 1 - pos], -1)  # red keeps R, blue keeps B
    img = np.kron(np.round(rgb * 255).astype(np.uint8), np.ones((cell, cell, 1), np.uint8))
    img[::cell, :] = 160
    img[:, ::cell] = 160
    return img


def mapping_sample(obs_t: np.ndarray, n: int = 512) -> np.ndarray:
    """A fixed, evenly spaced sample of target states (no RNG consumed)."""
    return obs_t[np.linspace(0, len(obs_t) - 1, min(n, len(obs_t))).astype(int)]
