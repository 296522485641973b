"""Whitelist parser for rational model strings.

Model files and ``TransferMatrixModel.from_strings`` hold user text.  It is never
given to ``eval`` or ``sympify``: this module tokenizes it and builds the sympy
expression itself from a closed grammar::

    expr   := term (("+" | "-") term)*
    term   := unary (("*" | "/") unary)*
    unary  := ("+" | "-") unary | power
    power  := atom (("^" | "**") unary)?        exponent: an integer constant
    atom   := NUMBER | NAME | "(" expr ")"

Names are identifiers (``[A-Za-z][A-Za-z0-9_]*``, ASCII); a name followed by ``(`` is a
function call and is refused, as is any other character.  Numbers are decimal
(``3``, ``0.25``, ``1e-3``, ASCII digits) and become exact rationals.  ``nan``, ``inf`` and
their spellings are refused: an entry must be a finite rational function.

Limits.  A short string must not make the parser (or the exact algebra after it) run for
minutes or exhaust memory, so before it builds any sub-expression the parser bounds what
that sub-expression becomes once it is brought over a common denominator and expanded:
the total degree of its numerator and denominator (``MAX_DEGREE``), their number of terms
(``MAX_TERMS``) and the size of their coefficients in bits (``MAX_BITS``, a bound on the
sum of the absolute values of the coefficients).  Nesting is limited to ``MAX_DEPTH`` levels,
exponents to ``MAX_EXPONENT`` and the text to ``MAX_LENGTH`` characters.  Each refusal names
the limit that was hit.

Examples
--------
>>> from fdi_symbolic.parsing import parse_rational
>>> parse_rational("K1/(T1*s + 1)", laplace="s")
K1/(T1*s + 1)
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import sympy as sp

from .errors import ParseError

__all__ = ["parse_rational", "is_identifier", "exact_number", "exact_floats", "MAX_LENGTH", "MAX_DEPTH", "MAX_EXPONENT",
           "MAX_DEGREE", "MAX_TERMS", "MAX_BITS", "RESERVED_NAMES"]

MAX_LENGTH = 10_000
MAX_DEPTH = 64
MAX_EXPONENT = 64
MAX_DEGREE = 100        # total degree of an entry's numerator or denominator
MAX_TERMS = 5_000       # terms of an entry's expanded numerator or denominator
MAX_BITS = 2_048        # coefficient size: about 616 decimal digits
#: names that would stand for a non-finite number; refused as parameter names (case-insensitive)
RESERVED_NAMES = frozenset({"nan", "inf", "infinity", "oo", "zoo"})

_TOKEN = re.compile(
    r"[ \t\r\n]*(?:"
    r"(?P<num>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/^()])"
    r")"
)
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z", re.ASCII)
_LOG2_10 = math.log2(10)


class _Poly:
    """Bounds on an expanded polynomial: total degree, variables, number of terms, log2 of the coefficient 1-norm."""

    __slots__ = ("deg", "vars", "terms", "bits")

    def __init__(self, deg: int, vars: frozenset, terms: int, bits: float) -> None:
        self.deg, self.vars, self.terms, self.bits = deg, vars, terms, bits

    @staticmethod
    def _cap_terms(t: float, vars: frozenset, deg: int) -> int:
        return int(min(t, math.comb(len(vars) + deg, len(vars))))

    def mul(self, o: _Poly) -> _Poly:
        v, d = self.vars | o.vars, self.deg + o.deg
        _check_degree(d)
        return _Poly(d, v, self._cap_terms(self.terms * o.terms, v, d), self.bits + o.bits)

    def add(self, o: _Poly) -> _Poly:
        v, d = self.vars | o.vars, max(self.deg, o.deg)
        hi, lo = max(self.bits, o.bits), min(self.bits, o.bits)
        return _Poly(d, v, self._cap_terms(self.terms + o.terms, v, d), hi + math.log2(1 + 2.0 ** (lo - hi)))

    def pow(self, k: int) -> _Poly:
        d = self.deg * k
        _check_degree(d)
        t = math.inf if k * math.log2(max(self.terms, 1)) > 60 else self.terms ** k
        return _Poly(d, self.vars, self._cap_terms(t, self.vars, d), self.bits * k)


_ONE = _Poly(0, frozenset(), 1, 0.0)


def _check_degree(d: int) -> None:
    if d > MAX_DEGREE:
        raise _LimitHit(f"the total degree would reach {d}, above the limit of {MAX_DEGREE}")


class _LimitHit(Exception):
    pass


class _Size:
    """Bounds on a rational expression brought over a common denominator: numerator and denominator."""

    __slots__ = ("num", "den")

    def __init__(self, num: _Poly, den: _Poly = _ONE) -> None:
        self.num, self.den = num, den
        for p in (num, den):
            if p.terms > MAX_TERMS:
                raise _LimitHit(f"an expanded numerator or denominator would have {p.terms} terms, "
                                f"above the limit of {MAX_TERMS}")
            if p.bits > MAX_BITS:
                raise _LimitHit(f"coefficients would need {p.bits:.0f} bits, above the limit of {MAX_BITS} "
                                f"(about {int(MAX_BITS / _LOG2_10)} decimal digits)")

    def add(self, o: _Size) -> _Size:
        return _Size(self.num.mul(o.den).add(o.num.mul(self.den)), self.den.mul(o.den))

    def mul(self, o: _Size) -> _Size:
        return _Size(self.num.mul(o.num), self.den.mul(o.den))

    def div(self, o: _Size) -> _Size:
        return _Size(self.num.mul(o.den), self.den.mul(o.num))

    def pow(self, k: int) -> _Size:
        return _Size(self.num.pow(k), self.den.pow(k)) if k >= 0 else _Size(self.den.pow(-k), self.num.pow(-k))


def _number_bits(token: str) -> float:
    """Bits of numerator and denominator of a decimal literal, from its text alone (nothing is built)."""
    mant, _, exp = token.lower().partition("e")
    whole, _, frac = mant.partition(".")
    digits = len((whole + frac).lstrip("0")) or 1
    if len(exp.lstrip("+-")) > 9:
        return math.inf
    e = int(exp) if exp else 0
    return (digits + abs(e - len(frac))) * _LOG2_10 + 1


def is_identifier(name: object) -> bool:
    """Return True when *name* is a safe signal or parameter name.

    A safe name starts with a letter and holds letters, digits and underscores.

    Parameters
    ----------
    name : object
        The candidate name (anything not a str is not safe).

    Examples
    --------
    >>> is_identifier("T1"), is_identifier("__import__"), is_identifier("2x")
    (True, False, False)
    """
    return isinstance(name, str) and bool(_IDENT.match(name))


def exact_number(x: object, where: str, error: type[Exception] = ParseError) -> sp.Expr:
    """Exact rational of a Python or sympy number; floats go through their decimal repr (0.1 -> 1/10).

    Raises *error* for bools, non-numbers and non-finite values.

    Parameters
    ----------
    x : int, float, or sympy number
        The number.
    where : str
        Where it comes from, for the error message (a key of the model file).
    error : type of Exception
        The exception class raised (default :class:`~fdi_symbolic.errors.ParseError`).

    Returns
    -------
    sympy.Rational
        Its exact value (other exact sympy numbers made rational by ``nsimplify(rational=True)``).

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
    if isinstance(x, sp.Rational):
        return x
    return sp.nsimplify(x, rational=True)


def exact_floats(e: object) -> sp.Expr:
    """*e* with every float replaced by the rational of its decimal repr (as :func:`exact_number`); exact numbers are
    never touched.

    ``sp.nsimplify`` without ``rational=True`` looks for a closed form and, on sympy 1.14, turns some exact
    rationals into irrational products (``17904265/33376392``) and some floats into surds (``0.7071067811865476``
    into ``sqrt(2)/2``): the model, the filters and the bounds must stay exactly rational.

    Parameters
    ----------
    e : object
        A sympy expression (or anything ``sympify`` takes).

    Returns
    -------
    sympy.Expr
        *e* with rational numbers where it had floats.

    Examples
    --------
    >>> import sympy as sp
    >>> exact_floats(sp.Rational(17904265, 33376392)), exact_floats(0.7071067811865476), exact_floats(0.5 * sp.I)
    (17904265/33376392, 1767766952966369/2500000000000000, I/2)
    """
    if isinstance(e, float):
        return sp.Rational(repr(e))
    e = sp.sympify(e)
    if not e.has(sp.Float):
        return e
    return e.xreplace({f: sp.Rational(repr(float(f))) if f._prec <= 53 else sp.nsimplify(f, rational=True)
                       for f in e.atoms(sp.Float)})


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
    """Recursive descent over the tokens; every method returns ``(expression, size bounds)``."""

    def __init__(self, text: str, where: str, make_symbol: Callable[[str], sp.Symbol]):
        self.text = text
        self.where = where
        self.tokens = _tokenize(text, where)
        self.i = 0
        self.depth = 0
        self.make_symbol = make_symbol

    def error(self, msg: str) -> ParseError:
        return ParseError(f"{self.where}: {msg} in {_short(self.text)!r}")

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

    def enter(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.error(f"expression nested deeper than the limit of {MAX_DEPTH} levels")

    def parse(self) -> sp.Expr:
        if not self.tokens:
            raise self.error("empty expression")
        try:
            expr, _ = self.expr()
        except _LimitHit as exc:
            raise self.error(f"expression too large: {exc}") from None
        if self.peek() is not None:
            kind, val, pos = self.peek()
            if kind in ("name", "num") or val == "(":
                raise self.error(f"missing operator before {val!r} at position {pos} (write '*' explicitly)")
            raise self.error(f"unexpected {val!r} at position {pos}")
        return expr

    def expr(self) -> tuple[sp.Expr, _Size]:
        self.enter()
        out, size = self.term()
        while self.is_op("+", "-"):
            op = self.take()[1]
            rhs, rsize = self.term()
            size = size.add(rsize)
            out = out + rhs if op == "+" else out - rhs
        self.depth -= 1
        return out, size

    def term(self) -> tuple[sp.Expr, _Size]:
        out, size = self.unary()
        while self.is_op("*", "/"):
            op = self.take()[1]
            rhs, rsize = self.unary()
            if op == "*":
                size = size.mul(rsize)
                out = out * rhs
            else:
                if rhs == 0 or (not rhs.is_number and sp.cancel(rhs) == 0):
                    raise self.error("division by zero (the divisor is identically zero)")
                size = size.div(rsize)
                out = out / rhs
        return out, size

    def unary(self) -> tuple[sp.Expr, _Size]:
        self.enter()
        if self.is_op("+", "-"):
            op = self.take()[1]
            val, size = self.unary()
            out = (-val if op == "-" else val), size
        else:
            out = self.power()
        self.depth -= 1
        return out

    def power(self) -> tuple[sp.Expr, _Size]:
        base, size = self.atom()
        if self.is_op("^", "**"):
            self.take()
            exp, _ = self.unary()
            if not (exp.is_Integer):
                raise self.error(
                    f"exponent {_short(str(exp))} is not an integer constant: entries must be rational functions"
                )
            if abs(int(exp)) > MAX_EXPONENT:
                raise self.error(f"exponent {_short(str(exp))} exceeds the limit of {MAX_EXPONENT}")
            if base == 0 and exp < 0:
                raise self.error("division by zero")
            k = int(exp)
            return base ** k, size.pow(k)
        return base, size

    def atom(self) -> tuple[sp.Expr, _Size]:
        kind, val, pos = self.take()
        if kind == "num":
            bits = _number_bits(val)
            if bits > MAX_BITS:
                raise self.error(f"number {_short(val)!r} at position {pos} is too large or too precise "
                                 f"(limit {MAX_BITS} bits, about {int(MAX_BITS / _LOG2_10)} decimal digits)")
            q = sp.Rational(val)
            return q, _Size(_Poly(0, frozenset(), 1, math.log2(max(abs(q.p), 1))),
                            _Poly(0, frozenset(), 1, math.log2(q.q)))
        if kind == "name":
            if self.is_op("("):
                raise self.error(
                    f"function call {val!r}(...) at position {pos} is not allowed: "
                    "entries must be rational functions of the Laplace variable"
                )
            if not is_identifier(val):
                raise self.error(f"name {val!r} at position {pos} is not allowed (names start with a letter)")
            if val.lower() in RESERVED_NAMES:
                raise self.error(f"{val!r} at position {pos} is not a finite number: entries must be finite "
                                 "rational functions (nan and inf are not allowed)")
            sym = self.make_symbol(val)
            return sym, _Size(_Poly(1, frozenset([val]), 1, 0.0))
        if val == "(":
            inner = self.expr()
            if not self.is_op(")"):
                raise self.error(f"unbalanced parenthesis opened at position {pos}")
            self.take()
            return inner
        raise self.error(f"unexpected {val!r} at position {pos}")


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[:n] + "..."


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
        raise ParseError(f"{where}: expression of {len(text)} characters is longer than the limit of {MAX_LENGTH}")
    table = symbols if symbols is not None else {}
    if laplace not in table:
        table[laplace] = sp.Symbol(laplace)

    def make_symbol(name: str) -> sp.Symbol:
        if name in table:
            return table[name]
        if not allow_new:
            known = ", ".join(sorted(k for k in table if k != laplace)) or "none"
            raise ParseError(f"{where}: unknown name {name!r}; declared parameters: {known} (declare it: "
                             f"[parameters.{name}] in a model file, parameters= in Python)")
        sym = sp.Symbol(name, real=True)
        table[name] = sym
        return sym

    return _Parser(text, where, make_symbol).parse()
