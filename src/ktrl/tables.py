"""Markdown tables, as the report and the sweeps write them: one format for a cell, one layout."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def cell(x: Any, digits: int = 1) -> str:
    """A float to `digits` decimals, None as a dash, anything else as str() gives it."""
    if x is None:
        return "–"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def markdown(header: list[str], rows: Iterable[list[str]]) -> list[str]:
    """The lines of a table: the header, its rule, then one line per row."""
    return ["| " + " | ".join(header) + " |", "|---" * len(header) + "|",
            *("| " + " | ".join(row) + " |" for row in rows)]
