"""Networks of vector-state tasks, the counterparts of the frame networks with the same contracts:

    MLPQNetwork       (B,d) float32 -> (B,A) Q-values, differentiable in its input
    LinearGenerator   (B,d) -> (B,d)  one affine map, G(o) = W o + c (in standard units)
    MLPGenerator      (B,d) -> (B,d)  two hidden layers (in standard units)
    MLPDiscriminator  (B,d) -> (B,1)  logits, real state or mapped one

States are raw float32, as the environment gives them: there is no value range to share, so
nothing is rescaled between networks; generators standardise inside themselves. Generators start
from torch's default random init, which knows nothing of the target map.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def mlp(sizes: list[int], act: type[nn.Module], layer_norm: bool = False) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        mods.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            if layer_norm:
                mods.append(nn.LayerNorm(b))
            mods.append(act())
    return nn.Sequential(*mods)


class MLPQNetwork(nn.Module):
    """Two hidden layers of `hidden` units, LayerNorm optional (PQN needs it)."""

    def __init__(self, n_actions: int, dim: int, hidden: int = 128, layer_norm: bool = True):
        super().__init__()
        self.arch = {"n_actions": n_actions, "dim": dim, "hidden": hidden, "layer_norm": layer_norm}
        self.net = mlp([dim, hidden, hidden, n_actions], nn.ReLU, layer_norm)

    def body_and_head(self) -> tuple[nn.Sequential, nn.Module]:
        """Everything before the last linear layer, and that layer."""
        return self.net[:-1], self.net[-1]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.float()).float()


class _VectorGenerator(nn.Module):
    """A map between two state spaces that works in standard units of each: the input is
    standardised with its memory's mean and spread, the output is given the other memory's.

    The constants come from the memories (`fit_scales`), not from the target map, and are fixed
    buffers. Without them the offsets of an affine target leave gradient descent badly
    conditioned (docs/vector-states.md, "Standardised generators").
    """

    def __init__(self, dim: int, core: nn.Module):
        super().__init__()
        self.core = core
        for name, value in (("in_mean", 0.0), ("in_std", 1.0), ("out_mean", 0.0), ("out_std", 1.0)):
            self.register_buffer(name, torch.full((dim,), value))

    def fit_scales(self, x_in: np.ndarray, x_out: np.ndarray) -> None:
        for name, x in (("in", x_in), ("out", x_out)):
            getattr(self, f"{name}_mean").copy_(torch.from_numpy(x.mean(0)))
            getattr(self, f"{name}_std").copy_(torch.from_numpy(x.std(0) + 1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out_mean + self.out_std * self.core((x - self.in_mean) / self.in_std)


class LinearGenerator(_VectorGenerator):
    def __init__(self, dim: int):
        super().__init__(dim, nn.Linear(dim, dim))


class MLPGenerator(_VectorGenerator):
    def __init__(self, dim: int, hidden: int = 64):
        super().__init__(dim, mlp([dim, hidden, hidden, dim], nn.ReLU))


class MLPDiscriminator(nn.Module):
    def __init__(self, dim: int, hidden: int = 64):
        super().__init__()
        self.net = mlp([dim, hidden, hidden, 1], lambda: nn.LeakyReLU(0.2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


GENERATORS = ("linear", "mlp")


def build_generator(kind: str, dim: int, hidden: int, filters: int = 0, blocks: int = 0) -> nn.Module:
    """A vector generator of `kind` (linear, mlp) on states of `dim` numbers; `filters` and `blocks`
    are only recorded (the frame generators' keys, kept so that every G_T file has them)."""
    if kind not in GENERATORS:
        raise ValueError(f"unknown vector generator {kind!r}")
    g = LinearGenerator(dim) if kind == "linear" else MLPGenerator(dim, hidden)
    g.arch = {"kind": kind, "filters": filters, "blocks": blocks, "dim": dim, "hidden": hidden}
    return g
