"""Resumable training: checkpoints outside DVC's outputs, keyed by what the stage depends on.

A key is a hash of the stage name, its params and its dependencies' contents, so a changed param
or upstream artifact never resumes an unrelated run. The folder is git-ignored and removed once
the stage has written its outputs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from ktrl.io import atomic_path

ROOT = Path(".checkpoints")


def file_digest(path: str | Path) -> str:
    """Content hash of a file or a directory tree."""
    p = Path(path)
    h = hashlib.sha256()
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
    for f in files:
        h.update(str(f.relative_to(p) if f != p else f.name).encode())
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


class Checkpointer:
    """Saves and restores one training state under `.checkpoints/<stage>-<key>/state.pt`."""

    def __init__(self, stage: str, params: Any, deps: list[str | Path] = (), root: Path = ROOT):
        blob = json.dumps({"stage": stage, "params": params,
                           "deps": [file_digest(d) for d in deps]}, sort_keys=True, default=str)
        key = hashlib.sha256(blob.encode()).hexdigest()[:16]
        self.dir = Path(root) / f"{stage}-{key}"
        self.path = self.dir / "state.pt"

    def load(self) -> dict[str, Any] | None:
        if not self.path.is_file():
            return None
        try:
            return torch.load(self.path, map_location="cpu", weights_only=False)
        except Exception:  # a checkpoint cut short by a kill mid-write: start again
            return None

    def save(self, state: dict[str, Any]) -> None:
        with atomic_path(self.path) as tmp:
            torch.save(state, tmp)

    def clear(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


@contextlib.contextmanager
def saved_on_interrupt(save: Callable[[], None]) -> Iterator[None]:
    """Ctrl-C (KeyboardInterrupt) inside the block saves a checkpoint first, then propagates
    (the stage exits non-zero; the next run resumes from the checkpoint)."""
    try:
        yield
    except KeyboardInterrupt:
        save()
        print("interrupted: checkpoint saved", file=sys.stderr)
        raise
