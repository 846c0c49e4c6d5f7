"""Model files: weights with the constructor arguments that rebuild the network."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from ktrl.errors import KtError
from ktrl.io import atomic_path
from ktrl.networks import QNetwork

_FORMAT = "ktrl.qnetwork/1"


def save_qnetwork(path: str | Path, net: QNetwork, meta: dict[str, Any]) -> None:
    state = {"format": _FORMAT, "arch": net.arch, "meta": meta,
             "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()}}
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_qnetwork(path: str | Path, device: torch.device | str = "cpu") -> tuple[QNetwork, dict]:
    """Rebuild a saved Q-network in eval mode; one-line errors for a missing or damaged file."""
    p = Path(path)
    if not p.is_file():
        raise KtError(f"{p}: model file not found (run the stage that writes it: dvc repro)")
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:
        raise KtError(f"{p}: not a readable model file ({type(e).__name__}), truncated or corrupt?") from None
    if not isinstance(state, dict) or state.get("format") != _FORMAT:
        raise KtError(f"{p}: not a {_FORMAT} file")
    try:
        net = QNetwork(**state["arch"])
        net.load_state_dict(state["state_dict"])
    except (TypeError, RuntimeError, KeyError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise KtError(f"{p}: weights do not fit the recorded architecture: {first}") from None
    return net.to(device).eval(), dict(state.get("meta", {}))
