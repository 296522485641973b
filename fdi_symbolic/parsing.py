"""Whitelist parser for rational model strings.

Model files and ``TransferMatrixModel.from_strings`` hold user text.  It is never
given to ``eval`` or ``sympify``: this module tokenizes it and builds the sympy
expression itself from a closed grammar::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom (("^" | "**") unary)?        exponent: an integer constant
    atom   := NUMBER | NAME | "(" expr ")"

Names are identifiers (``[A-Za-z][A-Za-z0-9_]*``); a name followed by ``(`` is a
function call and is refused, as is any other character.  Numbers are decimal
(``3``, ``0.25``, ``1e-3``) and become exact rationals.

Examples
--------
>>> from fdi_symbolic.parsing import parse_rational
>>> parse_rational("K1/(T1*s + 1)", laplace="s")
K1/(T1*s + 1)
"""

from __future__ import annotations

import re
from collections.abc import Callable

import sympy as sp

from .errors import ParseError

__all__ = ["parse_rational", "is_identifier", "exact_number", "MAX_LENGTH"]

MAX_LENGTH = 10_000
_MAX_DEPTH = 64
_MAX_EXPONENT = 64

_TOKEN = re.compile(
    r"\s*(?:"
    r"(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/^()])"
    r")"
)
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def is_identifier(name: object) -> bool:
    """Return True when *name* is a safe signal or parameter name.

    A safe name starts with a letter and holds letters, digits and underscores.

    Examples
    --------
    >>> is_identifier("T1"), is_identifier("__import__"), is_identifier("2x")
    (True, False, False)
    """
    return isinstance(name, str) and bool(_IDENT.match(name))


def exact_number(x: object, where: str, error: type[Exception] = ParseError) -> sp.Expr:
    """Exact rational of a Python or sympy number; floats go through their decimal repr (0.1 -> 1/10).

    Raises *error* for bools, non-numbers and non-finite values.

    Examples
    --------
    >>> exact_number(0.1, "x"), exact_number(3, "x")
    (1/10, 3)
    """
    import math
    from numbers import Number

    if isinstance(x, bool) or not isinstance(x, (Number, sp.Number)):
        raise error(f"{where}: expected a number, got {x!r}")
    if isinstance(x, float):
        if not math.isfinite(x):
            raise error(f"{where}: non-finite number {x!r}")
        return sp.Rational(repr(x))
    if isinstance(x, sp.Number) and not x.is_finite:
        raise error(f"{where}: non-finite number {x!r}")
    return sp.nsimplify(x, rational=True)


def _tokenize(text: str, where: str) -> list[tuple[str, str, int]]:
    tokens = []
    pos = 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            bad = text[pos:].lstrip()[:1] or text[pos]
            raise ParseError(
                f"{where}: unexpected character {bad!r} at position {pos}; "
                "only names, numbers, + - * / ^ and parentheses are allowed"
            )
        kind = m.lastgroup
        tokens.append((kind, m.group(kind), m.start(kind)))
        pos = m.end()
    return tokens


class _Parser:
    def __init__(self, text: str, where: str, make_symbol: Callable[[str], sp.Symbol]):
        self.text = text
        self.where = where
        self.tokens = _tokenize(text, where)
        self.i = 0
        self.depth = 0
        self.make_symbol = make_symbol

    def error(self, msg: str) -> ParseError:
        return ParseError(f"{self.where}: {msg} in {self.text!r}")

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.i] if self.i < len(self.tokens) else None

    def take(self) -> tuple[str, str, int]:
        tok = self.peek()
        if tok is None:
            raise self.error("unexpected end of expression")
        self.i += 1
        return tok

    def is_op(self, *ops: str) -> bool:
        tok = self.peek()
        return tok is not None and tok[0] == "op" and tok[1] in ops

    def parse(self) -> sp.Expr:
        if not self.tokens:
            raise self.error("empty expression")
        expr = self.expr()
        if self.peek() is not None:
            kind, val, pos = self.peek()
            if kind in ("name", "num") or val == "(":
                raise self.error(f"missing operator before {val!r} at position {pos} (write '*' explicitly)")
            raise self.error(f"unexpected {val!r} at position {pos}")
        return expr

    def expr(self) -> sp.Expr:
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            raise self.error(f"expression nested deeper than {_MAX_DEPTH} levels")
        out = self.term()
        while self.is_op("+", "-"):
            op = self.take()[1]
            rhs = self.term()
            out = out + rhs if op == "+" else out - rhs
        self.depth -= 1
        return out

    def term(self) -> sp.Expr:
        out = self.unary()
        while self.is_op("*", "/"):
            op = self.take()[1]
            rhs = self.unary()
            if op == "*":
                out = out * rhs
            else:
                if rhs == 0:
                    raise self.error("division by zero")
                out = out / rhs
        return out

    def unary(self) -> sp.Expr:
        if self.is_op("+", "-"):
            op = self.take()[1]
            self.depth += 1
            if self.depth > _MAX_DEPTH:
                raise self.error(f"expression nested deeper than {_MAX_DEPTH} levels")
            val = self.unary()
            self.depth -= 1
            return -val if op == "-" else val
        return self.power()

    def power(self) -> sp.Expr:
        base = self.atom()
        if self.is_op("^", "**"):
            self.take()
            exp = self.unary()
            if not (exp.is_Integer):
                raise self.error(
                    f"exponent {exp} is not an integer constant: entries must be rational functions"
                )
            if abs(int(exp)) > _MAX_EXPONENT:
                raise self.error(f"exponent {exp} exceeds the limit of {_MAX_EXPONENT}")
            if base == 0 and exp < 0:
                raise self.error("division by zero")
            return base ** int(exp)
        return base

    def atom(self) -> sp.Expr:
        kind, val, pos = self.take()
        if kind == "num":
            return sp.Rational(val)
        if kind == "name":
            if self.is_op("("):
                raise self.error(
                    f"function call {val!r}(...) at position {pos} is not allowed: "
                    "entries must be rational functions of the Laplace variable"
                )
            if not is_identifier(val):
                raise self.error(f"name {val!r} at position {pos} is not allowed (names start with a letter)")
            return self.make_symbol(val)
        if val == "(":
            inner = self.expr()
            if not self.is_op(")"):
                raise self.error(f"unbalanced parenthesis opened at position {pos}")
            self.take()
            return inner
        raise self.error(f"unexpected {val!r} at position {pos}")


def parse_rational(
    text: str,
    laplace: str = "s",
    symbols: dict[str, sp.Symbol] | None = None,
    allow_new: bool = True,
    where: str = "expression",
) -> sp.Expr:
    """Parse *text* into a sympy expression without evaluating any code.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"K1/(T1*s + 1)"``.
    laplace : str
        Name of the Laplace variable; it maps to ``symbols[laplace]`` or to
        ``Symbol(laplace)``.
    symbols : dict, optional
        Known names and their symbols.  New names are added to it (as real
        symbols) when *allow_new* is true.
    allow_new : bool
        When false, a name that is not in *symbols* raises :class:`ParseError`.
    where : str
        Where the text came from, for error messages (e.g. ``"G[0,1]"``).

    Returns
    -------
    sympy.Expr

    Examples
    --------
    >>> parse_rational("(s + 2)^2 / 4", laplace="s")
    (s + 2)**2/4
    >>> parse_rational("exp(-s)")
    Traceback (most recent call last):
    ...
    fdi_symbolic.errors.ParseError: expression: function call 'exp'(...) at position 0 is not allowed: ...
    """
    if not isinstance(text, str):
        raise ParseError(f"{where}: expected a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ParseError(f"{where}: expression longer than {MAX_LENGTH} characters")
    table = symbols if symbols is not None else {}
    if laplace not in table:
        table[laplace] = sp.Symbol(laplace)

    def make_symbol(name: str) -> sp.Symbol:
        if name in table:
            return table[name]
        if not allow_new:
            known = ", ".join(sorted(k for k in table if k != laplace)) or "none"
            raise ParseError(f"{where}: unknown name {name!r}; declared parameters: {known}")
        sym = sp.Symbol(name, real=True)
        table[name] = sym
        return sym

    return _Parser(text, where, make_symbol).parse()
