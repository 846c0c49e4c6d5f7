"""Model files: weights with the constructor arguments that rebuild the network. Which file
formats exist, and which network each rebuilds, is the state formats' (`formats.registry`).

A file is a dict {"format", "arch", "meta", "state_dict"} saved by torch; loading checks the format
and that the weights fit the recorded architecture, and says in one line what is wrong."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import torch
from torch import nn

from ktrl.errors import KtError
from ktrl.io import atomic_path

M = TypeVar("M", bound=nn.Module)


def save_module(path: str | Path, fmt: str, module: nn.Module, meta: dict[str, Any]) -> None:
    state = {"format": fmt, "arch": dict(module.arch), "meta": meta,
             "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()}}
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_module(path: str | Path, fmt: str | dict[str, Callable[..., M]], build: Callable[..., M] | None,
                stage: str, device: torch.device | str = "cpu") -> tuple[M, dict[str, Any]]:
    """Rebuild a saved module in eval mode, or raise a KtError naming the file and the fault.
    `fmt` is one format with its `build`, or a mapping of formats to builders (build None)."""
    builders = fmt if isinstance(fmt, dict) else {fmt: build}
    p = Path(path)
    if not p.is_file():
        raise KtError(f"{p}: model file not found (run the stage that writes it: dvc repro {stage})")
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:
        raise KtError(f"{p}: not a readable model file ({type(e).__name__}), truncated or corrupt?") from None
    if not isinstance(state, dict) or state.get("format") not in builders:
        raise KtError(f"{p}: not a {' or '.join(builders)} file")
    try:
        module = builders[state["format"]](**state["arch"])
        module.load_state_dict(state["state_dict"])
    except (TypeError, RuntimeError, KeyError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise KtError(f"{p}: weights do not fit the recorded architecture: {first}") from None
    return module.to(device).eval(), dict(state.get("meta", {}))
