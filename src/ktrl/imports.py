"""Functions named in params by an import path, `package.module:function`: a user's own target
transform, defined outside `ktrl`.

The module is imported as Python imports it, from the working directory first (the repository
root, where DVC runs every stage), then the installed packages: `targets.example:swap_paddles` is
the function `swap_paddles` of `targets/example.py`.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

from ktrl.errors import KtError


def is_import_path(text: str) -> bool:
    """Whether `text` names a function by import path (it has a colon)."""
    return ":" in text


def load_module(name: str, key: str) -> ModuleType:
    """The module `name`, imported from the working directory or the installed packages; a
    one-line error naming `key` when it cannot be imported."""
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    try:
        return importlib.import_module(name)
    except Exception as e:  # any failure of the user's module is reported the same way
        raise KtError(f"{key}: cannot import {name!r} ({type(e).__name__}: {e})") from None


def load_function(path: str, key: str) -> Callable[..., Any]:
    """The function `path` names; a one-line error naming `key` and `path` when it cannot be had."""
    module_name, _, attr = path.strip().partition(":")
    if not module_name or not attr:
        raise KtError(f"{key}: {path!r} is no import path (write package.module:function)")
    module = load_module(module_name, key)
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise KtError(f"{key}: {module_name!r} has no function {attr!r} ({path!r})")
    return fn
