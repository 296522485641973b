"""Forwarding of names whose home moved: old import paths keep working (one home per concept)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def forward(old: str, homes: Mapping[str, str], default: str | None = None) -> Callable[[str], Any]:
    """A module ``__getattr__`` for the old module *old*: name -> the module that now owns it (*homes*, else
    *default*), imported on first use; an unknown name fails with one line saying where names went.

    Parameters
    ----------
    old : str
        The old module's dotted name (``__name__`` of the forwarding module).
    homes : mapping name -> module
        The dotted name of the module that now owns each forwarded name.
    default : str, optional
        The module of every name not in *homes* (None: such names are unknown).

    Returns
    -------
    callable
        The ``__getattr__(name)`` to assign in the forwarding module.

    Examples
    --------
    >>> get = forward("old.place", {"sqrt": "math"})
    >>> get("sqrt")(4.0)
    2.0
    """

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
