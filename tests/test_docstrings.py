"""Every public function and class documents its parameters (numpydoc ``Parameters`` section).

A public function or class of a module (listed in the module's ``__all__``, or not starting with ``_``, and defined
in that module) whose signature has parameters (besides ``self``/``cls``; a class: its ``__init__``'s) has a
``Parameters`` section naming each one, as ``name : type`` followed by an indented line saying what it means.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import fdi_symbolic

_MODULES = sorted(m.name for m in pkgutil.walk_packages(fdi_symbolic.__path__, "fdi_symbolic.")
                  if not m.name.endswith("__main__"))
_HEADER = re.compile(r"^Parameters\n-{10,}\n", re.MULTILINE)
_SECTION = re.compile(r"^\S.*\n-{3,}$", re.MULTILINE)   # the next numpydoc section's title and underline
_ENTRY = re.compile(r"^(?P<names>[*\w][*\w, ]*?)\s+:\s+(?P<type>\S.*)$")


def _public(mod) -> dict[str, object]:
    """The module's public functions and classes, by name: in ``__all__`` or not ``_``-prefixed, defined here."""
    names = set(getattr(mod, "__all__", ())) | {n for n in vars(mod) if not n.startswith("_")}
    out = {}
    for name in sorted(names):
        obj = getattr(mod, name, None)
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and getattr(obj, "__module__", None) == mod.__name__:
            out[name] = obj
    return out


def _parameters(obj) -> list[str]:
    """The names a docstring must document: the signature's (a class: its own ``__init__``'s), ``*args`` included."""
    if inspect.isclass(obj):
        init = obj.__dict__.get("__init__") or next(
            (c.__dict__["__init__"] for c in obj.__mro__[1:] if "__init__" in c.__dict__), None)
        if init is None or not getattr(init, "__module__", "").startswith("fdi_symbolic") and not (
                getattr(init, "__qualname__", "").startswith(obj.__qualname__ + ".")):
            return []            # object's, Exception's, Enum's, NamedTuple's own __init__: nothing of ours
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    out = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        out.append(prefix + p.name)
    return out


def _documented(doc: str) -> dict[str, bool]:
    """The names in *doc*'s ``Parameters`` section -> whether each has a type and an indented meaning after it."""
    head = _HEADER.search(doc)
    if head is None:
        return {}
    body = doc[head.end():]
    nxt = _SECTION.search(body)
    lines = (body[:nxt.start()] if nxt else body).splitlines()
    out: dict[str, bool] = {}
    for i, line in enumerate(lines):
        if not line or line[0].isspace():
            continue
        m = _ENTRY.match(line)
        names = [n.strip() for n in (m.group("names") if m else line).split(",")]
        meaning = i + 1 < len(lines) and lines[i + 1][:1].isspace() and bool(lines[i + 1].strip())
        for name in names:
            out[name] = bool(m) and meaning
    return out


def _problems(obj) -> list[str]:
    params = _parameters(obj)
    if not params:
        return []
    documented = _documented(inspect.getdoc(obj) or "")
    if not documented:
        return ["no Parameters section"]
    out = []
    for p in params:
        ok = documented.get(p, documented.get(p.lstrip("*")))
        if ok is None:
            out.append(f"{p} not documented")
        elif not ok:
            out.append(f"{p} lacks its type or meaning")
    return out


def test_the_walk_finds_the_package():
    assert "fdi_symbolic.design" in _MODULES and "fdi_symbolic.codegen.c" in _MODULES


@pytest.mark.parametrize("module", _MODULES)
def test_public_callables_document_their_parameters(module):
    mod = importlib.import_module(module)
    bad = {name: probs for name, obj in _public(mod).items() if (probs := _problems(obj))}
    assert not bad, f"{module}: " + "; ".join(f"{name} ({', '.join(p)})" for name, p in bad.items())
