"""Seeding, devices and the threads torch may use."""

from __future__ import annotations

import random
import sys
from typing import NamedTuple

import numpy as np
import torch

from ktrl.errors import KtError


class Rngs(NamedTuple):
    """A stage's random generators: made once by the stage from its seed and passed to whatever
    draws; no library function seeds itself. (A set of evaluation games is named by an int seed
    instead, so that every policy it scores faces the same games and the same exploration.)"""

    numpy: np.random.Generator
    torch: torch.Generator


def make_rngs(seed: int, device: torch.device | None = None) -> Rngs:
    """Fresh generators from `seed` (the torch one on `device`, the CPU by default)."""
    return Rngs(np.random.default_rng(seed),
                torch.Generator(device=device or torch.device("cpu")).manual_seed(seed))


def seed_everything(seed: int, device: torch.device | None = None) -> Rngs:
    """Seed python, numpy and torch globally (network initialisation draws from torch's global
    generator) and return the explicit generators, from the same seed."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return make_rngs(seed, device)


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


def bf16_autocast(device: torch.device | str, enabled: bool) -> torch.autocast:
    """bf16 autocast on `device`'s kind (CUDA or CPU), the one context every learner and player
    uses; a no-op when not `enabled`."""
    return torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=enabled)


def native_bf16() -> str | None:
    """The CPU flags that compute bf16 natively (amx_bf16, avx512_bf16), or None where torch emulates
    bf16, which is then slower than fp32 (docs/reproduce.md)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = set(f.read().split())
    except OSError:
        return None
    native = sorted(flags & {"amx_bf16", "avx512_bf16"})
    return ", ".join(native) or None
