"""Seeding, devices and the threads torch may use."""

from __future__ import annotations

import random
import sys

import numpy as np
import torch

from ktrl.errors import KtError


def seed_everything(seed: int) -> tuple[np.random.Generator, torch.Generator]:
    """Seed python, numpy and torch globally (for library code that reads them) and return the
    explicit generators that our own code takes as arguments."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed), torch.Generator().manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    """`auto` takes CUDA when present and says when it falls back; `cuda` without CUDA is an error."""
    if name == "cpu":
        return torch.device("cpu")
    if torch.cuda.is_available():
        return torch.device("cuda")
    if name == "cuda":
        raise KtError("device: cuda was requested but torch sees no CUDA device (use auto or cpu)")
    print("device: auto -> cpu (no CUDA device found)", file=sys.stderr)
    return torch.device("cpu")
