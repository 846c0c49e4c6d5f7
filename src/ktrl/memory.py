"""Experience memories as zarr v3 groups (DESIGN.md's data contract).

Arrays: `obs` and `next_obs` (N,4,84,84) uint8 for frames or (N,d) float32 for vector states,
`action` (N,) int64, `reward` (N,) float32, `terminated` and `truncated` (N,) bool; zstd-compressed,
chunked along N in a few large chunks. Attributes record the state format (and for vector states
`obs_dim` and the target map), the environment, the target transform, the policy, epsilon, seed and
the package version. `read_memory` checks all of it and names what is wrong with a store that does
not match.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from ktrl import __version__
from ktrl.errors import KtError
from ktrl.formats.registry import format_named
from ktrl.io import atomic_path
from ktrl.play import Transitions

FORMAT = "ktrl.memory/1"
REQUIRED_ATTRS = ("format", "state_format", "env", "transform", "policy", "epsilon", "seed", "n_actions",
                  "package_version")


def schema(attrs: dict[str, Any]) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """dtype and per-transition shape of every array, for the store's state format."""
    state = format_named(attrs.get("state_format")).state_schema(attrs)
    return {"obs": state, "action": (np.dtype(np.int64), ()), "reward": (np.dtype(np.float32), ()),
            "next_obs": state, "terminated": (np.dtype(bool), ()), "truncated": (np.dtype(bool), ())}


class StoreError(KtError):
    """A memory store that does not match the data contract."""


def write_memory(path: str | Path, data: Transitions, attrs: dict[str, Any],
                 chunk_transitions: int) -> None:
    """Write `data` as a zarr v3 group at `path`, atomically (a temporary store, then a rename)."""
    n = len(data.action)
    arrays = schema(attrs)
    for name, (dtype, shape) in arrays.items():
        arr = getattr(data, name)
        if arr.dtype != dtype or arr.shape != (n, *shape):
            raise ValueError(f"{name}: expected {dtype} {(n, *shape)}, got {arr.dtype} {arr.shape}")
    chunk = max(1, min(chunk_transitions, n))
    with atomic_path(path) as tmp:
        group = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        group.attrs.update({"format": FORMAT, "package_version": __version__, **attrs})
        for name, (_, shape) in arrays.items():
            # Byte shuffle and zstd: Atari frames are mostly flat background (docs/memories.md).
            group.create_array(name, data=getattr(data, name), chunks=(chunk, *shape),
                               compressors=BloscCodec(cname="zstd", clevel=5, shuffle="bitshuffle"),
                               config={"write_empty_chunks": True})  # so a missing chunk is damage


def read_memory(path: str | Path, expect: dict[str, Any] | None = None) -> tuple[Transitions, dict]:
    """Load and validate a memory; `expect` lists attribute values the caller requires."""
    p = Path(path)
    if not p.exists():
        raise StoreError(f"{p}: memory store not found (run the stage that collects it: dvc repro)")
    try:
        group = zarr.open_group(str(p), mode="r")
    except Exception as e:
        raise StoreError(f"{p}: not a zarr group ({type(e).__name__})") from None
    attrs = dict(group.attrs)
    for key in REQUIRED_ATTRS:
        if key not in attrs:
            raise StoreError(f"{p}: attribute {key!r} missing")
    if attrs["format"] != FORMAT:
        raise StoreError(f"{p}: attribute 'format' is {attrs['format']!r}, expected {FORMAT!r}")
    try:
        arrays_expected = schema(attrs)
    except (ValueError, KeyError, TypeError) as e:
        raise StoreError(f"{p}: attribute 'state_format' is {attrs['state_format']!r}, which does not "
                         f"describe its states ({e})") from None
    for key, value in (expect or {}).items():
        if attrs.get(key) != value:
            raise StoreError(f"{p}: attribute {key!r} is {attrs.get(key)!r}, expected {value!r}")
    arrays: dict[str, np.ndarray] = {}
    n = None
    for name, (dtype, shape) in arrays_expected.items():
        if name not in group:
            raise StoreError(f"{p}: array {name!r} missing")
        arr = group[name]
        if not isinstance(arr, zarr.Array):
            raise StoreError(f"{p}: {name!r} is not an array")
        if arr.dtype != dtype:
            raise StoreError(f"{p}: array {name!r} has dtype {arr.dtype}, expected {dtype}")
        if tuple(arr.shape[1:]) != shape or arr.ndim != 1 + len(shape):
            raise StoreError(f"{p}: array {name!r} has shape {arr.shape}, expected (N, {shape})")
        n = arr.shape[0] if n is None else n
        if arr.shape[0] != n:
            raise StoreError(f"{p}: array {name!r} has {arr.shape[0]} rows, 'obs' has {n}")
        if arr.nchunks_initialized != arr.nchunks:
            raise StoreError(f"{p}: array {name!r} has {arr.nchunks - arr.nchunks_initialized} "
                             f"of {arr.nchunks} chunks missing")
        try:
            arrays[name] = arr[...]
        except Exception as e:
            raise StoreError(f"{p}: array {name!r} cannot be read ({type(e).__name__}): "
                               "a chunk is missing or corrupt") from None
    if n == 0:
        raise StoreError(f"{p}: memory holds no transitions")
    return Transitions(**arrays), attrs
