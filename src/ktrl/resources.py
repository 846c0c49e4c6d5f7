"""Resource checks before a stage starts: free disk against what the stage will write."""

from __future__ import annotations

import shutil
from pathlib import Path

from ktrl.errors import KtError

MB = 1 << 20
FRAME_BYTES = 4 * 84 * 84  # one uint8 frame stack


def memory_store_bytes(transitions: int) -> int:
    """A generous bound on a zarr memory store: obs and next_obs at a compression ratio of 1/4
    (Atari frames compress far better), twice over for the temporary copy and DVC's cache."""
    return 2 * (2 * transitions * FRAME_BYTES) // 4


def require_free_disk(path: str | Path, need_bytes: int, what: str) -> None:
    """Raise a KtError naming the folder, what needs the space and how much, if it is not free."""
    p = Path(path).resolve()
    probe = next((q for q in (p, *p.parents) if q.exists()), Path("/"))
    free = shutil.disk_usage(probe).free
    if free < need_bytes:
        raise KtError(f"{p}: not enough free disk for {what}: needs {need_bytes / MB:,.0f} MB, "
                      f"{free / MB:,.0f} MB free")


MODEL_STAGE_BYTES = 64 * MB
"""What a stage that writes models, a checkpoint and metrics needs (the largest file is a few MB,
held three times: the checkpoint, the temporary output and DVC's cache)."""
