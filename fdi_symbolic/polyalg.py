"""Exact polynomial and rational-function algebra used by the design.

Everything here works on sympy's low-level domain elements (``sympy.polys``):
rational functions are elements of the field ``ZZ(s, p1, ..., pk)`` and
polynomials of the ring ``ZZ[s, p1, ..., pk]``.  This is far faster than
manipulating ``sympy.Expr`` trees with ``simplify``.

The central routine is :func:`left_minimal_basis`: a minimal-degree (row-reduced)
polynomial basis of the left null space of a polynomial matrix, computed degree by
degree from block-Toeplitz (Sylvester) systems over the coefficient field
``QQ(p1, ..., pk)`` with :class:`sympy.polys.matrices.DomainMatrix`.  Its row
degrees are the left minimal (Kronecker) indices.

Examples
--------
>>> import sympy as sp
>>> s, K1, K2, T1, T2 = sp.symbols("s K1 K2 T1 T2")
>>> alg = RationalAlgebra(s, (K1, K2, T1, T2))
>>> col = alg.clear_column([alg.to_field(K1/(T1*s + 1)), alg.to_field(K2/(T2*s + 1))])
>>> [(d, [alg.to_sympy(x) for x in v]) for d, v in alg.left_minimal_basis([col], 2)]
[(1, [K2*T1*s + K2, -K1*T2*s - K1])]
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import reduce

import sympy as sp
from sympy import ZZ
from sympy.polys.matrices import DomainMatrix

from .errors import DesignError

__all__ = ["RationalAlgebra", "hurwitz"]


class RationalAlgebra:
    """Field ``ZZ(s, params)`` and ring ``ZZ[s, params]`` with FDI helpers.

    Parameters
    ----------
    s : sympy.Symbol
        The Laplace variable (first generator).
    params : sequence of sympy.Symbol
        The model parameters.

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s")
    >>> alg = RationalAlgebra(s)
    >>> alg.to_sympy(alg.to_field(1 / (s + 1)) * alg.to_field(s + 1))
    1
    """

    def __init__(self, s: sp.Symbol, params: Sequence[sp.Symbol] = ()) -> None:
        self.s = s
        self.params = tuple(params)
        self.F = ZZ.frac_field(s, *self.params)
        self.field = self.F.field
        self.ring = self.field.ring
        if self.params:
            self.P = ZZ[self.params]
            self.pring = self.P.ring
        else:
            self.P = ZZ
            self.pring = None
        self.zero = self.field.zero
        self.one = self.field.one

    def __reduce__(self):
        # sympy's rings and fields do not pickle (PolyRing.__getstate__ raises): rebuild them from the generators
        return (RationalAlgebra, (self.s, self.params))

    # ---------------------------------------------------------------- conversion
    def dump(self, el) -> tuple:
        """A field or ring element as plain data that pickles: ``(numerator, denominator)`` dicts of exponent
        tuples to integers (denominator None for a ring element).  :meth:`load` is its inverse.

        Examples
        --------
        >>> import pickle, sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> x = alg.to_field((s + 2) / (3*s - 1))
        >>> alg.load(pickle.loads(pickle.dumps(alg.dump(x)))) == x
        True
        """
        def terms(p) -> dict:
            return {tuple(int(e) for e in m): int(c) for m, c in p.terms()}

        if hasattr(el, "numer") and hasattr(el, "denom"):
            return (terms(el.numer), terms(el.denom))
        return (terms(el), None)

    def load(self, data: tuple):
        """The element written by :meth:`dump`, in this algebra's field (or ring)."""
        num, den = data
        n = self.ring.from_dict(dict(num)) if num else self.ring.zero
        if den is None:
            return n
        return self.field.raw_new(n, self.ring.from_dict(dict(den)))

    def to_field(self, expr: sp.Expr):
        """Convert a sympy expression to a field element."""
        return self.F.from_sympy(sp.sympify(expr))

    def to_sympy(self, el) -> sp.Expr:
        """Convert a field or ring element back to a sympy expression."""
        if hasattr(el, "numer") and hasattr(el, "denom"):
            return self.F.to_sympy(el)
        return el.as_expr()

    def poly(self, p):
        """A ring element as a field element."""
        return self.field.new(p, self.ring.one)

    def frac(self, num, den):
        return self.field.new(num, den)

    def dot(self, xs: Sequence, ys: Sequence):
        """``sum(x * y)`` over the field with one common denominator and a single cancellation."""
        terms = [(x.numer * y.numer, x.denom * y.denom) for x, y in zip(xs, ys) if x and y]
        if not terms:
            return self.zero
        L = terms[0][1]
        for _, d in terms[1:]:
            if d != L:
                L = L.lcm(d)
        num = self.ring.zero
        for n, d in terms:
            num += n if d == L else n * L.exquo(d)
        return self.field.new(num, L)

    # ------------------------------------------------------------------ polynomial
    def s_degree(self, p) -> int:
        """Degree in s of a ring element (-1 for zero)."""
        if not p:
            return -1
        return max(m[0] for m in p.monoms())

    def s_coeffs(self, p) -> dict:
        """Split a ring element into ``{k: coefficient of s**k}`` over ``ZZ[params]``."""
        out: dict[int, dict] = {}
        for monom, c in p.terms():
            out.setdefault(monom[0], {})[monom[1:]] = c
        if self.pring is None:
            return {k: ZZ(v[()]) for k, v in out.items()}
        return {k: self.pring.from_dict(v) for k, v in out.items()}

    def from_s_coeffs(self, coeffs: dict):
        """Inverse of :meth:`s_coeffs`."""
        terms = {}
        for k, c in coeffs.items():
            if not c:
                continue
            if self.pring is None:
                terms[(k,)] = c
            else:
                for monom, cc in c.terms():
                    terms[(k,) + monom] = cc
        return self.ring.from_dict(terms) if terms else self.ring.zero

    def clear_column(self, col: Sequence) -> list:
        """Multiply a column of field elements by the lcm of its denominators.

        Returns a list of ring elements spanning the same left null space.
        """
        den = reduce(lambda a, b: a.lcm(b), (e.denom for e in col), self.ring.one)
        out = []
        for e in col:
            q, r = (e.numer * den).div(e.denom)
            assert not r
            out.append(q)
        g = reduce(lambda a, b: a.gcd(b), out, self.ring.zero)
        if g and g != self.ring.one:
            out = [x.exquo(g) for x in out]
        return out

    def clear_row(self, row: Sequence) -> list:
        """Primitive polynomial row proportional to a row of field elements.

        The result has no common factor and the first non-zero entry has a positive
        leading coefficient.
        """
        return self.primitive(self.clear_column(row))

    def primitive(self, row: Sequence) -> list:
        """Divide a ring row by the gcd of its entries and fix the sign."""
        row = list(row)
        g = reduce(lambda a, b: a.gcd(b), row, self.ring.zero)
        if not g:
            return row
        row = [x.exquo(g) for x in row]
        for x in row:
            if x:
                if self.leading_sign(x) < 0:
                    row = [-y for y in row]
                break
        return row

    def leading_sign(self, p) -> int:
        """Sign of the numeric coefficient of the leading term in s (then params)."""
        k = self.s_degree(p)
        best = max(m for m in p.monoms() if m[0] == k)
        return 1 if p[best] > 0 else -1

    # ------------------------------------------------------------------ null space
    def rank(self, cols: Sequence[Sequence]) -> int:
        """Rank over the rational-function field of a matrix given by columns."""
        if not cols:
            return 0
        M = DomainMatrix([[self.poly(c[i]) for c in cols] for i in range(len(cols[0]))], (len(cols[0]), len(cols)), self.F)
        return M.rank()

    def left_minimal_basis(self, cols: Sequence[Sequence], ny: int) -> list[tuple[int, list]]:
        """Minimal polynomial basis of ``{w(s) : w(s) N(s) = 0}``.

        Parameters
        ----------
        cols : sequence of columns
            Columns of the polynomial matrix ``N`` (each a list of *ny* ring elements).
        ny : int
            Number of rows of ``N``.

        Returns
        -------
        list of (degree, row)
            Rows of ring elements, sorted by degree; the degrees are the left minimal
            indices of ``N``.  Rows are primitive with a positive leading sign.
        """
        if not cols:
            return [(0, [self.ring.one if i == j else self.ring.zero for j in range(ny)]) for i in range(ny)]
        need = ny - self.rank(cols)
        if need <= 0:
            return []
        coeffs = [[self.s_coeffs(p) for p in c] for c in cols]
        degs = [max((self.s_degree(p) for p in c), default=-1) for c in cols]
        bound = sum(max(d, 0) for d in degs) + 1
        Pdom = self.P
        basis: list[tuple[int, list]] = []
        leads: list[list] = []
        zero = Pdom.zero
        for d in range(bound + 1):
            nunk = (d + 1) * ny
            rows = []
            for c, cc in enumerate(coeffs):
                for k in range(d + degs[c] + 1):
                    row = [zero] * nunk
                    for j in range(d + 1):
                        e = k - j
                        if 0 <= e <= degs[c]:
                            for i in range(ny):
                                v = cc[i].get(e)
                                if v:
                                    row[j * ny + i] = v
                    if any(row):
                        rows.append(row)
            if rows:
                M = DomainMatrix(rows, (len(rows), nunk), Pdom)
                null = M.nullspace().to_list()
            else:
                null = [[Pdom.one if a == b else zero for a in range(nunk)] for b in range(nunk)]
            for x in null:
                lead = x[d * ny:(d + 1) * ny]
                if not any(lead):
                    continue
                if self._extends(leads, lead):
                    leads.append(lead)
                    vec = [self.from_s_coeffs({j: x[j * ny + i] for j in range(d + 1)}) for i in range(ny)]
                    basis.append((d, self.primitive(vec)))
                    if len(basis) == need:
                        return basis
        raise DesignError("internal error: minimal basis search did not terminate; please report this model")

    def _extends(self, leads: list[list], lead: list) -> bool:
        Pdom = self.P
        K = Pdom.get_field()
        rows = leads + [lead]
        M = DomainMatrix(rows, (len(rows), len(lead)), Pdom).convert_to(K)
        return M.rank() == len(rows)

    # ------------------------------------------------------------------ stability
    def is_hurwitz(self, p) -> bool | None:
        """Whether a ring element (polynomial in s) has all roots in Re s < 0."""
        return hurwitz(sp.Poly(self.to_sympy(p), self.s) if p else sp.Poly(0, self.s), self.s)


def _sign_positive(x: sp.Expr) -> bool | None:
    x = sp.cancel(x)
    if x.is_number:
        return bool(x > 0)
    pos = x.is_positive
    if pos is None:
        num, den = sp.fraction(sp.factor(x))
        pn, pd = num.is_positive, den.is_positive
        nn, nd = num.is_negative, den.is_negative
        if (pn and pd) or (nn and nd):
            return True
        if (pn and nd) or (nn and pd) or num.is_zero:
            return False
    return pos


def hurwitz(poly: sp.Poly, s: sp.Symbol) -> bool | None:
    """Decide whether *poly* is Hurwitz (all roots strictly in the left half plane).

    Works on each irreducible factor with the Routh table.  Symbolic coefficients are
    decided through sympy's assumptions (declare gains and time constants positive).

    Parameters
    ----------
    poly : sympy.Poly
        The polynomial in *s* (its coefficients may hold symbols).
    s : sympy.Symbol
        The Laplace variable.

    Returns
    -------
    True, False, or None when it cannot be decided.

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s"); T = sp.Symbol("T", positive=True)
    >>> hurwitz(sp.Poly(T*s + 1, s), s), hurwitz(sp.Poly(s - 1, s), s), hurwitz(sp.Poly(s**2 + 1, s), s)
    (True, False, False)
    """
    if poly.is_zero:
        return False
    if poly.degree() <= 0:
        return True
    _, factors = sp.factor_list(poly.as_expr(), s)
    result: bool | None = True
    for f, _mult in factors:
        fp = sp.Poly(f, s)
        if fp.degree() <= 0:
            continue
        verdict = _routh(fp.all_coeffs())
        if verdict is False:
            return False
        if verdict is None:
            result = None
    return result


def _routh(coeffs: list) -> bool | None:
    n = len(coeffs) - 1
    first = [coeffs[0]]
    r0 = list(coeffs[0::2])
    r1 = list(coeffs[1::2])
    r1 += [0] * (len(r0) - len(r1))
    rows = [r0, r1]
    for _ in range(n - 1):
        a, b = rows[-2], rows[-1]
        if b[0] == 0:
            return False if sp.sympify(b[0]).is_zero else None
        new = [sp.cancel((b[0] * a[k + 1] - a[0] * b[k + 1]) / b[0]) if k + 1 < len(a) and k + 1 < len(b) else 0
               for k in range(len(a) - 1)]
        new += [0] * (len(b) - len(new))
        rows.append(new)
    first = [r[0] for r in rows[: n + 1]]
    result: bool | None = True
    for x in first[1:]:
        ok = _sign_positive(sp.sympify(x) / sp.sympify(first[0]))
        if ok is False:
            return False
        if ok is None:
            result = None
    return result
