"""Forwarding of names whose home moved: old import paths keep working (one home per concept)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def forward(old: str, homes: Mapping[str, str], default: str | None = None) -> Callable[[str], Any]:
    """A module ``__getattr__`` for the old module *old*: name -> the module that now owns it (*homes*, else
    *default*), imported on first use; an unknown name fails with one line saying where names went."""

    def __getattr__(name: str) -> Any:
        home = homes.get(name, default)
        if home is None or name.startswith("__"):
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        module = importlib.import_module(home)
        try:
            return getattr(module, name)
        except AttributeError:
            raise AttributeError(f"{old}.{name} does not exist; {old}'s names moved to {home}") from None

    return __getattr__
