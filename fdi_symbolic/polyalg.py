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

import functools
import itertools
import math
import random as _random
from collections.abc import Callable, Sequence
from fractions import Fraction
from functools import reduce
from typing import Any

import sympy as sp
from sympy import QQ, ZZ
from sympy.polys.matrices import DomainMatrix
from sympy.polys.matrices.sdm import sdm_irref

from .errors import InternalError

__all__ = ["RationalAlgebra", "hurwitz", "routh_hurwitz", "MAX_SUBSETS"]

#: the prime of the modular ranks that bound the dimensions of integer systems from above
_P = 2_147_483_647

#: the most subsets of basis rows (or supports of rows of ``N``) tried at the random point per degree for sparse
#: rows, before the whole system is solved exactly at that degree
MAX_SUBSETS = 400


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
        self._one = self.ring.one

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
        """A ring element as a field element (over the denominator one: already canonical, no cancellation)."""
        return self.field.raw_new(p, self._one)

    def frac(self, num, den):
        return self.field.new(num, den)

    def dot(self, xs: Sequence, ys: Sequence):
        """``sum(x * y)`` over the field with one common denominator and a single cancellation."""
        pairs = [(x, y) for x, y in zip(xs, ys) if x and y]
        if len(pairs) == 1 and pairs[0][0] == self.one:     # a unit row's entry: the other factor itself
            return pairs[0][1]
        terms = [(x.numer * y.numer, x.denom * y.denom) for x, y in pairs]
        if not terms:
            return self.zero
        L = terms[0][1]
        for _, d in terms[1:]:
            if d != L:
                L = self.lcm(L, d)
        num = self.ring.zero
        for n, d in terms:
            num += n if d == L else n * L.exquo(d)
        return self.field.new(num, L)

    def lcm(self, a, b):
        """The lcm of two ring elements as ``a * (b / gcd)``: sympy's ``a.lcm(b)`` divides the whole product by the
        gcd, which is slow for large multivariate polynomials.

        Parameters
        ----------
        a, b : ring elements
            Polynomials of this algebra's ring.

        Returns
        -------
        ring element
            A least common multiple (up to a unit).

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> p, q = alg.to_field(s + 1).numer, alg.to_field((s + 1) * (s + 2)).numer
        >>> alg.to_sympy(alg.lcm(p, q)).factor()
        (s + 1)*(s + 2)
        """
        if a == b or not b:
            return a
        if a == self.ring.one:
            return b
        g = self.gcd(a, b)
        return a * b if g == self.ring.one else a * b.exquo(g)

    def gcd(self, a, b):
        """``a.gcd(b)``, remembered per pair: the design and the structures enumeration take the gcds of the same
        denominators and entries many times.

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> p, q = alg.to_field(s**2 - 1).numer, alg.to_field(s**2 + 2*s + 1).numer
        >>> alg.to_sympy(alg.gcd(p, q))
        s + 1
        """
        cache = self.__dict__.setdefault("_gcd_cache", {})
        key = (a, b)
        g = cache.get(key)
        if g is None:
            if len(cache) > 100_000:
                cache.clear()
            g = _constant_gcd(self.ring, a, b)
            if g is None:
                g = a.gcd(b)
            cache[key] = g
        return g

    def lcm_all(self, items):
        """The lcm of ring elements (one for none).

        Parameters
        ----------
        items : iterable of ring elements
            The polynomials.

        Returns
        -------
        ring element
            Their least common multiple, built with :meth:`lcm`.

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> alg.to_sympy(alg.lcm_all([alg.to_field(s + 1).numer, alg.to_field(s + 2).numer])).expand()
        s**2 + 3*s + 2
        """
        return self._lcm_factored(items)[0]

    def _lcm_factored(self, items) -> tuple[Any, tuple[int, dict] | None]:
        """:meth:`lcm_all` and, for many small denominators, its content and factors ``(c, {factor: multiplicity})``
        (the lcm is ``c * prod factor**multiplicity``, each factor of positive leading sign); else None."""
        items = list({x for x in items if x and x != self.ring.one and x != -self.ring.one})
        if len(items) > 2 and all(self.s_degree(x) <= 2 for x in items):
            # many small denominators: the product of the largest powers of their (cached) irreducible factors,
            # instead of a gcd of a growing product with each
            cache = self.__dict__.setdefault("_factored", {})
            coef, powers = 1, {}
            for x in items:
                if x not in cache:
                    c, fl = x.factor_list()
                    cache[x] = (abs(int(c)), [(f if self.leading_sign(f) > 0 else -f, k) for f, k in fl])
                c, fl = cache[x]
                coef = math.lcm(coef, c)
                for f, k in fl:
                    powers[f] = max(powers.get(f, 0), k)
            out = self.ring.one * coef
            for f, k in powers.items():
                out = out * f ** k
            return out, (coef, powers)
        return reduce(self.lcm, items, self.ring.one), None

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
        den = self.lcm_all(e.denom for e in col)
        out = []
        for e in col:
            q, r = (e.numer * den).div(e.denom)
            if r:
                raise InternalError(f"clearing a column: the lcm of its denominators {self.to_sympy(den)} is not a "
                                    f"multiple of {self.to_sympy(e.denom)}")
            out.append(q)
        g = reduce(self.gcd, out, self.ring.zero)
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
        nz = sorted((x for x in row if x), key=len)      # the gcd of the shortest entries first: often 1 at once
        if not nz:
            return row
        g = nz[0]
        one = self.ring.one
        if g.is_ground:                                  # a constant entry: the gcd of the integer contents
            c = abs(int(g.LC))
            for x in nz[1:]:
                for v in x.values():
                    if c == 1:
                        break
                    c = math.gcd(c, int(v))
            g = one * c
        for x in nz[1:] if not g.is_ground else ():
            if g == one or g == -one:
                break
            g = self.gcd(g, x)
        if g == -one:
            row = [-x for x in row]
        elif g != one:
            row = [x.exquo(g) if x else x for x in row]
        for x in row:
            if x:
                if self.leading_sign(x) < 0:
                    row = [-y if y else y for y in row]
                break
        return row

    def leading_sign(self, p) -> int:
        """Sign of the numeric coefficient of the leading term in s (then params)."""
        k = self.s_degree(p)
        best = max(m for m in p.monoms() if m[0] == k)
        return 1 if p[best] > 0 else -1

    # ------------------------------------------------------------------ null space
    def rank(self, cols: Sequence[Sequence]) -> int:
        """Rank over the rational-function field of a matrix given by columns: full where the matrix has full rank
        at a random point of ``s`` and the parameters modulo a prime (a specialized rank can only drop, so that
        proves it), else exactly."""
        if not cols:
            return 0
        n, m = len(cols[0]), len(cols)
        value = self.value_at(7)
        vals = [[value(c[i]) if c[i] else Fraction(0) for c in cols] for i in range(n)]
        if all(v is not None for row in vals for v in row):
            ints = []
            for row in vals:
                den = math.lcm(*[v.denominator for v in row]) if row else 1
                ints.append([int(v * den) for v in row])
            if _rank_mod_p(ints, _P) == min(n, m):
                return min(n, m)
        M = DomainMatrix([[self.poly(c[i]) for c in cols] for i in range(len(cols[0]))], (len(cols[0]), len(cols)), self.F)
        return M.rank()

    def left_minimal_basis(self, cols: Sequence[Sequence], ny: int, exact_search: bool = False) -> list[tuple[int, list]]:
        """Minimal polynomial basis of ``{w(s) : w(s) N(s) = 0}``.

        Parameters
        ----------
        cols : sequence of columns
            Columns of the polynomial matrix ``N`` (each a list of *ny* ring elements).
        ny : int
            Number of rows of ``N``.
        exact_search : bool, default False
            Solve every degree's system exactly over the parameters (the reference).  By default, with parameters,
            sparse rows on ``rank + 1`` rows of ``N`` are tried first where a random integer point of the
            parameters proves them minimal (the same degrees, faster).

        Returns
        -------
        list of (degree, row)
            Rows of ring elements, sorted by degree; the degrees are the left minimal
            indices of ``N``.  Rows are primitive with a positive leading sign.
        """
        if not cols:
            return [(0, [self.ring.one if i == j else self.ring.zero for j in range(ny)]) for i in range(ny)]
        supports = [[i for i, x in enumerate(c) if x] for c in cols]
        if all(len(sp_) == 1 for sp_ in supports) and not exact_search:
            # unit columns (sensor faults): the unit rows of the other outputs, what the systems below give
            hit = {sp_[0] for sp_ in supports}
            one, zero = self.ring.one, self.ring.zero
            return [(0, [one if j == i else zero for j in range(ny)]) for i in range(ny) if i not in hit]
        need = ny - self.rank(cols)
        if need <= 0:
            return []
        exact = _SylvesterSystem(self, cols, ny)
        if self.params and ny > 2 and need < ny and not exact_search:
            guided = self._left_basis_guided(cols, ny, need, exact)
            if guided is not None:
                return guided
        basis: list[tuple[int, list]] = []
        leads = _Echelon(self.P)
        for d in range(exact.bound + 1):
            for vec in exact.rows(d):
                if leads.add(self._lead(vec, d)):
                    basis.append((d, self.primitive(vec)))
                    if len(basis) == need:
                        return basis
        raise InternalError("minimal basis search: no basis within the degree bound")

    def _lead(self, vec: list, d: int) -> list:
        """The coefficients of ``s**d`` of a row of ring elements (its leading coefficients at degree *d*)."""
        return [self.s_coeffs(x).get(d, self.P.zero) if x else self.P.zero for x in vec]

    def _den_factors(self, G: Sequence[Sequence]) -> list:
        """The irreducible factors (of positive degree in s) of the denominators of *G*'s entries, once each."""
        cache = self.__dict__.setdefault("_factor_cache", {})
        key = tuple(x.denom if x else None for row in G for x in row)
        known = self.__dict__.setdefault("_den_factors_of", {})
        if key in known:
            return list(known[key])
        out: list = []
        for row in G:
            for x in row:
                if not x or self.s_degree(x.denom) <= 0:
                    continue
                if x.denom not in cache:
                    cache[x.denom] = [f for f, _ in x.denom.factor_list()[1] if self.s_degree(f) > 0]
                for f in cache[x.denom]:
                    if f not in out and -f not in out:
                        out.append(f)
        known[key] = list(out)
        return out

    def _split(self, e, factors: list, powers: dict | None = None) -> list:
        """*e* as coprime powers ``f**mult`` of the known *factors* (and what is left, if it has degree in s); from
        *powers* (``{factor: multiplicity}`` of *e*, signs normalized) without division where they account for the
        whole degree of *e*."""
        if powers is not None:
            out, deg = [], 0
            for f in factors:
                mult = powers.get(f) or powers.get(-f)
                if mult:
                    out.append(f ** mult)
                    deg += mult * self.s_degree(f)
            if deg == self.s_degree(e):
                return out
        out = []
        for f in factors:
            if self.s_degree(e) < self.s_degree(f):
                break
            mult = 0
            while True:
                q, r = e.div(f)
                if r:
                    break
                e, mult = q, mult + 1
            if mult:
                out.append(f ** mult)
        if self.s_degree(e) > 0:
            out.append(e)
        return out

    def _point(self, seed: int = 20261217):
        """A random integer point of the parameters, the algebra without parameters, and the map of ring elements
        to that point (the Laplace variable kept)."""
        rng = _random.Random(seed)
        alg0 = RationalAlgebra(self.s)
        values = [rng.randint(1_000, 1_000_000) for _ in self.params]
        return alg0, _specializer(alg0, values)

    def value_at(self, seed: int = 1):
        """A map of field (or ring) elements to their exact value (a ``fractions.Fraction``) at a random integer
        point of ``s`` and the parameters, None where the denominator vanishes there: a value other than zero
        proves an element non-zero without the element's arithmetic.

        Parameters
        ----------
        seed : int, default 1
            The seed of the random point.

        Returns
        -------
        callable
            ``value(x) -> Fraction | None``.

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> value = alg.value_at()
        >>> value(alg.to_field(s - s)) == 0, value(alg.to_field(1 / (s + 1))) > 0
        (True, True)
        """
        rng = _random.Random(seed)
        values = [rng.randint(1_000, 1_000_000) for _ in range(1 + len(self.params))]
        cache: dict = {}

        def ev(p) -> int:
            if not p:
                return 0
            key = id(p)
            if key in cache and cache[key][0] is p:
                return cache[key][1]
            v = sum(int(c) * math.prod(x ** e for x, e in zip(values, m) if e) for m, c in p.terms())
            cache[key] = (p, v)
            return v

        def value(x) -> Fraction | None:
            if hasattr(x, "numer") and hasattr(x, "denom"):
                d = ev(x.denom)
                return None if d == 0 else Fraction(ev(x.numer), d)
            return Fraction(ev(x))
        return value

    def _left_basis_guided(self, cols: Sequence[Sequence], ny: int, need: int, exact: _SylvesterSystem):
        """:meth:`left_minimal_basis` from sparse rows: on ``rank + 1`` rows of ``N`` the null space has one row,
        found exactly on that small matrix; a specialized system's rank can only drop, so the dimensions at a random
        integer point of the parameters bound the generic ones from above, and rows whose degrees give exactly the
        point's dimensions at every degree (with leading coefficients independent at the point) are a minimal basis.
        Degrees where sparse rows do not suffice are searched exactly; None (search it all exactly) where the point
        is degenerate or there are too many supports to try."""
        rank = ny - need
        if math.comb(ny, rank + 1) > MAX_SUBSETS:
            return None
        alg0, at = self._point()
        cols0 = [[at(x) for x in c] for c in cols]
        ref = _SylvesterSystem(alg0, cols0, ny, degs=exact.degs)     # the specialized system (same shape)
        found: list[tuple[int, list]] = []
        ech0, state = _Echelon(alg0.P), {"exact": None}
        small: dict[tuple[int, ...], Any] = {}

        def accept(d: int, vec: list) -> bool:
            if state["exact"] is None:
                if ech0.add(alg0._lead([at(x) for x in vec], d)):
                    found.append((d, vec))
                    return True
                state["exact"] = _Echelon(self.P)
                for e, r in found:
                    state["exact"].add(self._lead(r, e))
            if state["exact"].add(self._lead(vec, d)):
                found.append((d, vec))
                return True
            return False

        def sparse_row(S: tuple[int, ...]):
            """The degree and lead at the point of the one null row on the rows *S*, or None."""
            if S not in small:
                sub0 = [[c[i] for i in S] for c in cols0]
                basis0 = alg0.left_minimal_basis(sub0, len(S)) if alg0.rank(sub0) == rank else []
                small[S] = basis0[0] if len(basis0) == 1 else None
            return small[S]

        for d in range(exact.bound + 1):
            new = ref.dim(d) - sum(max(0, d - e + 1) for e, _ in found)
            if new > 0:
                for S in itertools.combinations(range(ny), rank + 1):
                    if new <= 0:
                        break
                    r0 = sparse_row(S)
                    if r0 is None or r0[0] != d:
                        continue
                    full0 = [alg0.ring.zero] * ny
                    for i, x in zip(S, r0[1]):
                        full0[i] = x
                    if not ech0.independent(alg0._lead(full0, d)):
                        continue
                    sub = [[c[i] for i in S] for c in cols]
                    rows = self._null_row_by_minors(sub, [[c[i] for i in S] for c in cols0], rank, d)
                    for v in rows:
                        full = [self.ring.zero] * ny
                        for i, x in zip(S, v):
                            full[i] = x
                        if new > 0 and accept(d, full):
                            new -= 1
            if new > 0:
                for vec in exact.rows(d):
                    if new > 0 and accept(d, vec):
                        new -= 1
            if len(found) == need:
                return [(e, self.primitive(v)) for e, v in found]
        return None  # pragma: no cover

    def _null_row_by_minors(self, sub: list, sub0: list, rank: int, d: int) -> list[list]:
        """The rows of degree *d* of the left null space of ``rank + 1`` rows of ``N`` whose rank is *rank* (one
        dimension): its minimal row is the vector of signed maximal minors of *rank* independent columns (chosen at
        the point, columns *sub0*: independent there, so independent generically), divided by their gcd (Gauss's
        lemma: a common factor over the parameters' field can be taken in the ring).  Exact without the Sylvester
        system, whose fraction-free elimination over many parameters grows without bound; ``[]`` where the row's
        degree is not *d* (the exact search of that degree then decides)."""
        alg0 = RationalAlgebra(self.s)
        keep: list[int] = []
        for j in range(len(sub)):
            if alg0.rank([sub0[k] for k in keep + [j]]) == len(keep) + 1:
                keep.append(j)
            if len(keep) == rank:
                break
        if len(keep) != rank:
            return []
        n = rank + 1
        A = [[sub[j][i] for j in keep] for i in range(n)]            # n x rank, rows of N
        row = [self._det([A[k] for k in range(n) if k != i]) * (-1 if i % 2 else 1) for i in range(n)]
        if not any(row):
            return []
        row = self.primitive(row)
        if max(self.s_degree(x) for x in row if x) != d:
            return []
        return [row]

    def _det(self, M: list[list]):
        """The determinant of a square matrix of ring elements (Bareiss's fraction-free elimination: every division
        exact)."""
        n = len(M)
        if n == 0:
            return self.ring.one
        M = [list(r) for r in M]
        sign, prev = 1, self.ring.one
        for k in range(n - 1):
            piv = next((i for i in range(k, n) if M[i][k]), None)
            if piv is None:
                return self.ring.zero
            if piv != k:
                M[k], M[piv] = M[piv], M[k]
                sign = -sign
            for i in range(k + 1, n):
                for j in range(k + 1, n):
                    M[i][j] = (M[i][j] * M[k][k] - M[i][k] * M[k][j]).exquo(prev)
            prev = M[k][k]
        return M[n - 1][n - 1] * sign

    def generator_minimal_basis(self, basis: Sequence[tuple[int, list]], G: Sequence[Sequence],
                                enough: Callable[[list], bool] | None = None,
                                blind: Sequence[Sequence] | None = None) -> list[tuple[int, list]]:
        """Minimal polynomial basis of the residual generators ``q = [q_y, q_u]`` on ``[y; u]`` (``q_y G + q_u = 0``)
        whose output part lies in the space spanned by a minimal basis *basis* of rows ``w_i``.

        Every polynomial ``q_y`` in that space is ``a W`` with ``a`` polynomial and ``deg a_i <= deg q_y - deg w_i``
        (predictable degree of the minimal basis ``W``), so the generators of degree at most ``d`` are the vectors
        ``a`` of that degree for which ``a (W G)`` is polynomial of degree at most ``d``: one exact linear system in
        the ``a_i``'s coefficients per degree (each column of ``W G`` over its common denominator ``e_j``: the
        remainder of ``sum a_i n_ij`` by ``e_j`` vanishes, and so do its coefficients above ``d + deg e_j``).  Rows
        are taken degree by degree while their leading coefficient vectors stay independent, which gives a minimal
        basis (the same degrees as :meth:`left_minimal_basis` of ``[[G, ...], [I, 0]]``) from systems in
        ``len(basis) * (d + 1)`` unknowns instead of ``(ny + nu) * (d + 1)``.

        With parameters, the same systems are first solved at a random integer point of the parameters (over
        ``QQ``, fast).  A specialized system's rank can only drop, so the point's dimensions bound the generic ones
        from above: a degree at which the point shows no new row is skipped, and the single rows
        ``L_i [w_i, -w_i G]`` (``L_i`` the denominators of ``w_i G``) are taken where the point shows they suffice;
        only the remaining degrees are solved exactly.  Every row returned is exact and the degrees are proven.

        Parameters
        ----------
        basis : sequence of (degree, row)
            A minimal basis (e.g. from :meth:`left_minimal_basis`) of the admissible ``q_y``: rows of *ny* ring
            elements sorted by degree.
        G : sequence of rows
            The plant ``G`` as *ny* rows of *nu* field elements.
        enough : callable, optional
            Called with the rows found so far after each degree; when it returns True the search stops there
            (every row of that degree and below is then found).  None: the whole basis.
        blind : sequence of columns, optional
            The polynomial columns (*ny* ring elements each) whose left null space *basis* spans.  With them, the
            rows decoupled per output (``q_y = c diag(L_r)``, ``L_r`` the denominators of ``G``'s row ``r``, ``c``
            from the minimal basis of ``diag(L_r)`` times these columns) are tried first: often sparse and of least
            degree, and small where the combinations of *basis* rows are large.

        Returns
        -------
        list of (degree, row)
            Rows of ``ny + nu`` ring elements sorted by degree: the degrees are the least orders of the generators.

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> G = [[alg.to_field(1 / (s + 1))], [alg.to_field(2 / (s + 3))]]
        >>> W = [(0, [alg.ring.one, alg.ring.zero]), (0, [alg.ring.zero, alg.ring.one])]
        >>> [(d, [alg.to_sympy(x) for x in v]) for d, v in alg.generator_minimal_basis(W, G)]
        [(1, [s + 1, 0, -1]), (1, [0, s + 3, -2])]
        """
        return self.generator_basis_and_indices(basis, G, enough, blind)[0]

    def generator_basis_and_indices(self, basis: Sequence[tuple[int, list]], G: Sequence[Sequence],
                                    enough: Callable[[list], bool] | None = None,
                                    blind: Sequence[Sequence] | None = None) -> tuple[list, list[int]]:
        """:meth:`generator_minimal_basis` and all the minimal indices of the generator space: exact for the rows
        found; beyond where *enough* stopped the search, those at the random integer point of the parameters (the
        generic ones except on a set of parameter values of measure zero).

        Parameters
        ----------
        basis : sequence of (degree, row)
            As for :meth:`generator_minimal_basis`.
        G : sequence of rows
            As for :meth:`generator_minimal_basis`.
        enough : callable, optional
            As for :meth:`generator_minimal_basis`.
        blind : sequence of columns, optional
            As for :meth:`generator_minimal_basis`.

        Returns
        -------
        tuple
            ``(rows, indices)``.

        Examples
        --------
        >>> import sympy as sp
        >>> s = sp.Symbol("s")
        >>> alg = RationalAlgebra(s)
        >>> G = [[alg.to_field(1 / (s + 1))], [alg.to_field(2 / (s + 3))]]
        >>> W = [(0, [alg.ring.one, alg.ring.zero]), (0, [alg.ring.zero, alg.ring.one])]
        >>> alg.generator_basis_and_indices(W, G, enough=lambda rows: True)[1]
        [1, 1]
        """
        basis = list(basis)
        if not basis:
            return [], []
        ny = len(basis[0][1])
        nu = len(G[0]) if G else 0
        if nu == 0:
            return [(d, list(v)) for d, v in basis], [d for d, _ in basis]
        degs = [d for d, _ in basis]
        rows_w = [list(v) for _, v in basis]
        ring = self.ring
        zero = ring.zero
        k = len(rows_w)
        # the columns of W G: C[j][i] = w_i G_j, as n_ij / e_j over their common denominators
        C = []
        for j in range(nu):
            Gj = [G[r][j] for r in range(ny)]
            c = []
            for w in rows_w:                          # the basis rows are sparse (unit rows for sensor faults)
                nz = [r for r in range(ny) if w[r] and Gj[r]]
                c.append(self.dot([self.poly(w[r]) for r in nz], [Gj[r] for r in nz]) if nz else self.zero)
            C.append(c)
        rows_w, degs = self._absorb_private_factors(rows_w, degs, C)
        known = self._den_factors(G)
        known_set = set(known) | {-f for f in known}

        def columns(alg: RationalAlgebra, CC: list, idx: Sequence[int]) -> list:
            """``(e_j, n_j, factors of e_j)`` of the basis rows *idx* (the factors only in this algebra)."""
            out = []
            for j in range(nu):
                c = [CC[j][i] for i in idx]
                e, fact = alg._lcm_factored([x.denom for x in c if x])
                n = _Numerators(alg, e, c, known_set if alg is self else None, fact)
                out.append((e, n, alg._split(e, known, fact[1] if fact else None)) if alg is self else (e, n))
            return out
        cols = columns(self, C, range(k))
        exact = _GeneratorSystem(self, rows_w, degs, cols)
        point = self._at_point(rows_w, degs, cols) if self.params else None
        at = point[1] if point else (lambda p: p)
        ref = point[0] if point else exact           # the dimensions that bound the generic ones
        alg0 = ref.alg
        cand = []                                    # single rows L_i [w_i, -w_i G], by degree
        for i, w in enumerate(rows_w):
            L = self.lcm_all(C[j][i].denom for j in range(nu) if C[j][i])
            q = [x * L if x else zero for x in w] + [-(C[j][i].numer * L.exquo(C[j][i].denom)) if C[j][i] else zero
                                                     for j in range(nu)]
            cand.append((max(self.s_degree(x) for x in q), i, q))
        # rows decoupled per output, first at each degree; where the blind columns are unit vectors (sensor faults
        # only) and so are the rows of W, those are the single rows already
        if blind is not None and all(sum(1 for x in col if x) == 1 for col in blind) \
                and all(sum(1 for x in w if x) == 1 for w in rows_w):
            blind = None
        if blind is not None:
            Lr = [self.lcm_all(G[r][j].denom for j in range(nu) if G[r][j]) for r in range(ny)]
            LG = [[G[r][j].numer * Lr[r].exquo(G[r][j].denom) if G[r][j] else ring.zero for j in range(nu)]
                  for r in range(ny)]
            M = []
            for col in blind:
                m = [Lr[r] * col[r] for r in range(ny)]
                g = reduce(self.gcd, m, ring.zero)
                if g:
                    M.append([x.exquo(g) for x in m])
            for _dc, c in self.left_minimal_basis(M, ny):
                q = [c[r] * Lr[r] if c[r] else zero for r in range(ny)] + [
                    -sum((c[r] * LG[r][j] for r in range(ny) if c[r] and LG[r][j]), zero) for j in range(nu)]
                cand.append((max(self.s_degree(x) for x in q), -1, q))
        cand.sort(key=lambda c: (c[0], c[1]))
        found: list[tuple[int, list]] = []
        bound = max(degs) + sum(self.s_degree(e) for e, *_ in cols)     # the lcm's degree at most
        ech0 = _Echelon(alg0.P)                      # the found rows' leading coefficients at the point
        state: dict[str, Any] = {"exact": None}      # and exactly, once a lead is dependent at the point

        def lead_of(alg: RationalAlgebra, q: list, d: int) -> list:
            return [alg.s_coeffs(x).get(d, alg.P.zero) if x else alg.P.zero for x in q]

        def accept(d: int, q: list) -> bool:
            """Take *q* (degree *d*) if its leading coefficients extend the found rows': at the point while every
            lead so far was independent there (independent at a point, independent generically), else exactly."""
            if state["exact"] is None:
                if ech0.add(lead_of(alg0, [at(x) for x in q], d)):
                    found.append((d, q))
                    return True
                if point is None:                    # without parameters the point is the model itself
                    return False
                state["exact"] = _Echelon(self.P)
                for e, r in found:
                    state["exact"].add(lead_of(self, r, e))
            if state["exact"].add(lead_of(self, q, d)):
                found.append((d, q))
                return True
            return False

        def extends0(d: int, q0: list) -> bool:      # a row at the point that would add a lead there
            return ech0.independent(lead_of(alg0, q0, d))

        C0 = [[alg0.field.new(at(x.numer), at(x.denom)) if x else alg0.zero for x in c] for c in C] if point else C

        subs0: dict[tuple[int, ...], _GeneratorSystem] = {}

        def subsystem0(idx: tuple[int, ...]) -> _GeneratorSystem:
            """The system at the point of the rows on the basis rows *idx* alone (a filter: cheap)."""
            if idx not in subs0:
                subs0[idx] = _GeneratorSystem(alg0, [[at(x) for x in rows_w[i]] for i in idx], [degs[i] for i in idx],
                                              columns(alg0, C0, idx))
            return subs0[idx]

        d = min(degs)
        stopped = None
        while d <= bound and len(found) < k:
            new = ref.dim(d) - sum(max(0, d - e + 1) for e, _ in found)
            if new > 0:
                for dc, _i, q in cand:
                    if dc == d and new > 0 and accept(d, q):
                        new -= 1
            tried = 0                                # rows on a few basis rows (sparse, small) where the point has them
            for z in range(2, k) if point else ():
                for idx in itertools.combinations(range(k), z):
                    if new <= 0 or tried >= MAX_SUBSETS:
                        break
                    tried += 1
                    sub0 = subsystem0(idx)
                    if sub0.dim(d) == 0 or not any(extends0(d, q) for q in sub0.rows(d)):
                        continue
                    sub = _GeneratorSystem(self, [rows_w[i] for i in idx], [degs[i] for i in idx], columns(self, C, idx))
                    for q in sub.rows(d):
                        if new > 0 and accept(d, q):
                            new -= 1
            if new > 0:
                for q in exact.rows(d):
                    if new > 0 and accept(d, q):
                        new -= 1
            if enough is not None and enough(found):
                stopped = d
                break
            d += 1
        if len(found) < k and stopped is None:       # pragma: no cover
            raise InternalError("generator basis search: no basis within the degree bound")
        rows = [(dd, self.primitive(q)) for dd, q in found]
        indices = [dd for dd, _ in rows]
        if len(indices) < k:                          # the rest at the point (or exactly without parameters)
            d = stopped + 1
            while len(indices) < k and d <= bound:
                new = ref.dim(d) - sum(max(0, d - e + 1) for e in indices)
                indices += [d] * max(0, min(new, k - len(indices)))
                d += 1
        return rows, sorted(indices)

    def _absorb_private_factors(self, rows_w: list, degs: list[int], C: list) -> tuple[list, list[int]]:
        """Rows ``f^M w_i`` for the factors ``f`` that only row *i* of a column of ``W G`` has in its denominator.

        ``e_j`` divides ``sum_k a_k n_kj`` and ``f^M`` (its power in ``e_j``) divides every ``n_kj`` but ``n_ij``,
        which it does not meet: so ``f^M`` divides ``a_i`` in every generator, and the generators are the same on the
        basis rows ``f^M w_i`` (still row reduced: the leading row is scaled by ``f``'s leading coefficient), with
        ``f^M`` gone from ``e_j``.  The systems then lose those unknowns and the factor's equations, whose
        coefficients (``n_kj`` at the root of ``f``) are the largest of a symbolic plant with a time constant per
        output.  *C* (the columns of ``W G``) is updated in place."""
        rows_w, degs = list(rows_w), list(degs)
        cache = self.__dict__.setdefault("_den_factor_lists", {})

        def factors(den) -> dict:
            if den not in cache:
                cache[den] = {(f if self.leading_sign(f) > 0 else -f): m for f, m in den.factor_list()[1]
                              if self.s_degree(f) > 0}
            return cache[den]
        while True:                                  # each pass takes a factor out of a denominator: it ends
            hit = None
            for Cj in C:
                owners: dict[Any, list[tuple[int, int]]] = {}
                for i, x in enumerate(Cj):
                    if x:
                        for f, m in factors(x.denom).items():
                            owners.setdefault(f, []).append((i, m))
                hit = next(((f, own[0]) for f, own in owners.items() if len(own) == 1), None)
                if hit is not None:
                    break
            if hit is None:
                break
            f, (i, m) = hit
            fm = self.poly(f ** m)
            rows_w[i] = [x * f ** m if x else x for x in rows_w[i]]
            degs[i] += m * self.s_degree(f)
            for Cj in C:
                if Cj[i]:
                    Cj[i] = Cj[i] * fm
        return rows_w, degs

    def _at_point(self, rows_w: list, degs: list[int], cols: list):
        """The generator system at a random integer point of the parameters where no ``e_j`` loses degree, and the
        map of ring elements to that point; None when three points fail."""
        ring = self.ring
        rng = _random.Random(20261217)
        alg0 = RationalAlgebra(self.s)
        for _ in range(3):
            at = _specializer(alg0, [rng.randint(1_000, 1_000_000) for _ in ring.gens[1:]])
            cols0 = [(at(e), [at(x) for x in n]) for e, n, *_ in cols]
            if all(alg0.s_degree(e0) == self.s_degree(e) for (e0, _), (e, *_) in zip(cols0, cols)):
                rows0 = [[at(x) for x in w] for w in rows_w]
                return _GeneratorSystem(alg0, rows0, degs, cols0), at
        return None  # pragma: no cover

    def _extends(self, leads: list[list], lead: list) -> bool:
        Pdom = self.P
        K = Pdom.get_field()
        rows = leads + [lead]
        M = DomainMatrix(rows, (len(rows), len(lead)), Pdom).convert_to(K)
        return M.rank() == len(rows)

    # ------------------------------------------------------------------ stability
    def is_hurwitz(self, p) -> bool | None:
        """Whether a ring element (polynomial in s) has all roots in Re s < 0."""
        cache = self.__dict__.setdefault("_hurwitz_cache", {})
        if p not in cache:                           # the plant's denominators recur in every residual
            cache[p] = hurwitz(sp.Poly(self.to_sympy(p), self.s) if p else sp.Poly(0, self.s), self.s)
        return cache[p]


def _primitive_int(row: list) -> list:
    """An integer row (ZZ elements) divided by the gcd of its entries."""
    g = 0
    for x in row:
        if x:
            g = math.gcd(g, int(x))
            if g == 1:
                return row
    return [ZZ(int(x) // g) if x else x for x in row] if g > 1 else row


def _univariate_at(p, v: int, values: Sequence[int]) -> dict[int, int]:
    """*p* (a multivariate ring element) as ``{exponent of generator v: integer}`` with every other generator at
    its integer value (*values* indexed by generator)."""
    out: dict[int, int] = {}
    for m, c in p.terms():
        x = int(c)
        for i, e in enumerate(m):
            if e and i != v:
                x *= values[i] ** e
        out[m[v]] = out.get(m[v], 0) + x
    return {k: x for k, x in out.items() if x}


def _constant_gcd(ring, a, b):
    """``a.gcd(b)`` where it is proven an integer (the gcd of the contents), else None (then sympy's gcd decides).

    For multivariate ``a, b``: a common factor ``g`` of positive degree in a generator ``v`` stays a common factor of
    positive degree in ``v`` after every other generator is set to integers where ``a``'s leading coefficient in
    ``v`` does not vanish (``g``'s divides it).  So if those univariate gcds are constant for every generator in
    which both have positive degree, ``g`` has degree 0 in all of them.  Most gcds of a design are of coprime
    polynomials, for which sympy's heuristic multivariate gcd takes about a millisecond each."""
    n = ring.ngens
    if n < 2 or not a or not b or a.is_ground or b.is_ground:
        return None
    R1 = _univariate_ring()
    rng = _random.Random(len(a) * 1_000_003 + len(b))
    for v in range(n):
        da, db = a.degree(v), b.degree(v)
        if da <= 0 or db <= 0:
            continue
        values = [rng.randint(2, 1_000_003) for _ in range(n)]
        ua, ub = _univariate_at(a, v, values), _univariate_at(b, v, values)
        if max(ua, default=-1) != da or max(ub, default=-1) != db:
            return None                              # a leading coefficient vanished there: let sympy decide
        if R1.from_dict({(k,): x for k, x in ua.items()}).gcd(R1.from_dict({(k,): x for k, x in ub.items()})).degree() > 0:
            return None
    c = 0
    for p in (a, b):
        for x in p.itercoeffs():
            c = math.gcd(c, int(x))
    return ring.ground_new(c)


@functools.lru_cache(maxsize=1)
def _univariate_ring():
    """``ZZ[x]``, built once."""
    from sympy.polys.rings import ring as _ring

    return _ring("x", ZZ)[0]


def _nullspace(rows: list[list], ncols: int, P) -> list[list]:
    """A basis of the right null space of a matrix over *P* (rows of *ncols* entries): for an integer matrix the
    reduced echelon form over QQ on sparse rows (sympy's ``sdm_irref``, without ``DomainMatrix``'s conversions),
    each vector cleared of its denominators; the vectors are positive multiples of ``DomainMatrix.nullspace``'s,
    one per free column in increasing order."""
    if P != ZZ:
        return DomainMatrix(rows, (len(rows), ncols), P).nullspace().to_list()
    A = {}
    for i, r in enumerate(rows):
        d = {j: QQ(int(x)) for j, x in enumerate(r) if x}
        if d:
            A[i] = d
    if not A:
        return [[ZZ(1) if a == b else ZZ(0) for a in range(ncols)] for b in range(ncols)]
    rref, _, _ = sdm_irref(A)
    prow = {min(r): r for r in rref.values()}        # each row's pivot: its first column (a 1 there)
    out = []
    for j in range(ncols):
        if j in prow:
            continue
        v = {j: QQ(1)}
        for piv, row in prow.items():
            x = row.get(j)
            if x:
                v[piv] = -x
        den = 1
        for x in v.values():
            den = math.lcm(den, int(x.denominator))
        vec = [ZZ(0)] * ncols
        for c, x in v.items():
            vec[c] = ZZ(int(x.numerator) * (den // int(x.denominator)))
        out.append(vec)
    return out


def _rank_mod_p(rows: list[list], p: int) -> int:
    """The rank of an integer matrix modulo the prime *p* (Gaussian elimination on machine-size residues, the rows
    kept sparse: the generator systems have a few non-zero entries per equation): at most its rational rank."""
    pivots: dict[int, dict[int, int]] = {}          # column -> row with 1 there and nothing in earlier columns
    for r in rows:
        v = {c: int(x) % p for c, x in enumerate(r) if x}
        v = {c: x for c, x in v.items() if x}
        while v:
            c = min(v)
            pr = pivots.get(c)
            if pr is None:
                inv = pow(v[c], p - 2, p)
                pivots[c] = {k: x * inv % p for k, x in v.items()}
                break
            f = v[c]
            for k, x in pr.items():
                y = (v.get(k, 0) - f * x) % p
                if y:
                    v[k] = y
                else:
                    v.pop(k, None)
    return len(pivots)


def _specializer(alg0: RationalAlgebra, values: list[int]):
    """The map of ring elements of ``ZZ[s, params]`` to ``ZZ[s]`` (*alg0*'s ring) at integer parameter *values*, by
    one pass over the terms (sympy's ``evaluate`` builds a ring per parameter dropped)."""
    ring0 = alg0.ring
    pows: list[dict[int, int]] = [{} for _ in values]

    def power(i: int, e: int) -> int:
        p = pows[i].get(e)
        if p is None:
            p = pows[i][e] = values[i] ** e
        return p

    def at(p):
        if not p:
            return ring0.zero
        out: dict[tuple[int], int] = {}
        for m, c in p.terms():
            v = int(c)
            for i, e in enumerate(m[1:]):
                if e:
                    v *= power(i, e)
            out[(m[0],)] = out.get((m[0],), 0) + v
        return ring0.from_dict({k: v for k, v in out.items() if v}) if any(out.values()) else ring0.zero
    return at


class _SylvesterSystem:
    """The block-Toeplitz (Sylvester) systems of :meth:`RationalAlgebra.left_minimal_basis`: per degree ``d``, the
    coefficients of rows ``w`` of degree at most ``d`` with ``w N = 0``, over the parameters' polynomial ring."""

    def __init__(self, alg: RationalAlgebra, cols: Sequence[Sequence], ny: int, degs: list[int] | None = None) -> None:
        self.alg, self.ny = alg, ny
        self.coeffs = [[alg.s_coeffs(p) if p else {} for p in c] for c in cols]
        self.degs = degs if degs is not None else [max((alg.s_degree(p) for p in c), default=-1) for c in cols]
        self.bound = sum(max(d, 0) for d in self.degs) + 1
        self.nulls: dict[int, list] = {}

    def _null(self, d: int) -> list:
        if d in self.nulls:
            return self.nulls[d]
        P, ny = self.alg.P, self.ny
        zero = P.zero
        nunk = (d + 1) * ny
        rows = []
        for c, cc in enumerate(self.coeffs):
            for k in range(d + self.degs[c] + 1):
                row = [zero] * nunk
                for j in range(d + 1):
                    e = k - j
                    if 0 <= e <= self.degs[c]:
                        for i in range(ny):
                            v = cc[i].get(e)
                            if v:
                                row[j * ny + i] = v
                if any(row):
                    rows.append(row)
        if rows:
            null = _nullspace(rows, nunk, P)
        else:
            null = [[P.one if a == b else zero for a in range(nunk)] for b in range(nunk)]
        self.nulls[d] = null
        return null

    def dim(self, d: int) -> int:
        """The dimension of the null rows of degree at most *d*."""
        return len(self._null(d))

    def rows(self, d: int) -> list[list]:
        """Null rows of degree at most *d* spanning them, those of degree exactly *d* (a non-zero lead) only."""
        ny = self.ny
        out = []
        for x in self._null(d):
            if any(x[d * ny:(d + 1) * ny]):
                zero = self.alg.ring.zero
                row = []
                for i in range(ny):
                    cf = {j: x[j * ny + i] for j in range(d + 1) if x[j * ny + i]}
                    row.append(self.alg.from_s_coeffs(cf) if cf else zero)
                out.append(row)
        return out


class _Echelon:
    """Vectors over a field kept in reduced echelon form, to test whether one more is independent of them in one
    pass (instead of a rank of the whole set each time)."""

    def __init__(self, P) -> None:
        self.P = P
        self.K = P.get_field() if not P.is_Field else P
        self.rows: list[tuple[int, list]] = []           # (pivot column, row with 1 at the pivot)

    def _reduce(self, vec: list) -> list:
        K = self.K
        v = [K.convert_from(x, self.P) if x else K.zero for x in vec]
        for piv, row in self.rows:
            c = v[piv]
            if c:
                v = [a - c * b if b else a for a, b in zip(v, row)]
        return v

    def independent(self, vec: list) -> bool:
        """Whether *vec* is independent of the vectors added."""
        return any(self._reduce(vec))

    def add(self, vec: list) -> bool:
        """Add *vec* if it is independent of the vectors added; whether it was."""
        v = self._reduce(vec)
        piv = next((i for i, x in enumerate(v) if x), None)
        if piv is None:
            return False
        inv = self.K.one / v[piv]
        self.rows.append((piv, [x * inv if x else x for x in v]))
        return True


class _Numerators:
    """The numerators ``n_i = x_i e`` of a column of field elements *x* over their common denominator *e*, each
    computed when first read (a generator system reads few of them: the linear factors of ``e`` need only the
    rows whose own denominator carries the factor)."""

    def __init__(self, alg: RationalAlgebra, e, xs: list, known: set | None = None,
                 factored: tuple[int, dict] | None = None) -> None:
        self.alg, self.e, self.xs = alg, e, xs
        self.known, self.factored = known, factored
        self.partial: dict[Any, Any] = {}            # H_f(e / f) per linear factor f
        self.cache: dict[int, Any] = {}

    def __len__(self) -> int:
        return len(self.xs)

    def __getitem__(self, i: int):
        if i not in self.cache:
            x = self.xs[i]
            self.cache[i] = x.numer * self.e.exquo(x.denom) if x else self.alg.ring.zero
        return self.cache[i]

    def __iter__(self):
        return (self[i] for i in range(len(self.xs)))

    def degree(self, i: int) -> int:
        """The degree in s of ``n_i`` (-1 for zero) without computing it."""
        x = self.xs[i]
        if not x:
            return -1
        if i in self.cache:
            return self.alg.s_degree(self.cache[i])
        return self.alg.s_degree(x.numer) + self.alg.s_degree(self.e) - self.alg.s_degree(x.denom)

    def _index(self) -> tuple[dict, set]:
        """``{factor: rows whose denominator has it}`` (factors of positive leading sign) and the rows whose
        denominator's factors are not known (:meth:`RationalAlgebra.lcm_all` keeps those of small denominators)."""
        if not hasattr(self, "_idx"):
            cache = self.alg.__dict__.get("_factored", {})
            idx: dict[Any, set[int]] = {}
            unknown: set[int] = set()
            for i, x in enumerate(self.xs):
                if not x:
                    continue
                fl = cache.get(x.denom)
                if fl is None:
                    unknown.add(i)
                    continue
                for g, _ in fl[1]:
                    idx.setdefault(g, set()).add(i)
            self._idx = (idx, unknown)
        return self._idx

    def rows_with(self, f) -> set[int] | None:
        """The rows whose denominator may have the factor *f*, one of the irreducible factors *known* (a set with
        both signs of each): those that have it and those whose factors are not known; None where *f* is not one
        of the known factors."""
        if self.known is None or f not in self.known:
            return None
        idx, unknown = self._index()
        fn = f if self.alg.leading_sign(f) > 0 else -f
        return idx.get(fn, set()) | unknown

    def carries(self, i: int, f) -> bool | None:
        """Whether the denominator of row *i* has the known factor *f*; None where that is not known."""
        if not self.xs[i]:
            return False
        if self.known is None or f not in self.known:
            return None
        idx, unknown = self._index()
        if i in unknown:
            return None
        return i in idx.get(f if self.alg.leading_sign(f) > 0 else -f, ())

    def hval(self, i: int, f, b, a, P):
        """The homogenized value ``a^deg n_i * n_i(-b/a)`` at the linear factor ``f = a s + b`` of ``e`` (one of the
        *known* factors, of multiplicity one, carried by the row's denominator) from the factors of ``e`` and of
        the denominator, without ``n_i``; None where those factors are not known."""
        if self.factored is None or self.carries(i, f) is not True:
            return None
        alg, x = self.alg, self.xs[i]
        c_i, fl = alg._factored[x.denom]
        coef, powers = self.factored
        fn = f if alg.leading_sign(f) > 0 else -f
        hcache = alg.__dict__.setdefault("_hvals", {})

        def H(g):                                   # a^deg g * g(-b/a), cached per (f, g)
            key = (f, g)
            if key not in hcache:
                cf = alg.s_coeffs(g)
                hcache[key] = _GeneratorSystem._homogenized([cf.get(t, P.zero) for t in range(alg.s_degree(g) + 1)],
                                                            b, a, P.zero)
            return hcache[key]
        if f not in self.partial:                   # H_f(e / f) = coef * prod_{g != f} H_f(g)^k
            v = P.convert(coef)
            for g, k in powers.items():
                if g != fn:
                    v *= H(g) ** k
            self.partial[f] = v
        v = self.partial[f]
        den = P.one * c_i                           # H_f(den / f) with den = sign * c_i * prod g^m
        for g, m in fl:
            if g != fn:
                den *= H(g) ** m
        if alg.leading_sign(x.denom) < 0:
            den = -den
        v = P.exquo(v, den)
        cf = alg.s_coeffs(x.numer)
        return v * _GeneratorSystem._homogenized([cf.get(t, P.zero) for t in range(alg.s_degree(x.numer) + 1)],
                                                 b, a, P.zero)


class _GeneratorSystem:
    """The linear systems of :meth:`RationalAlgebra.generator_minimal_basis`: per degree ``d``, the vectors ``a``
    (``deg a_i <= d - deg w_i``) with ``e_j | sum_i a_i n_ij`` and ``deg(sum_i a_i n_ij) <= d + deg e_j``, in the
    coefficients of the ``a_i`` over the parameters' polynomial ring.  ``e_j`` is split into coprime factors where
    they are known (*cols* entries ``(e, n, factors)``): a linear factor ``a s + b`` gives one equation, the
    homogenized value at ``s = -b/a``; others the remainder by fraction-free pseudo-division, each equation scaled
    by powers of the factor's leading coefficient."""

    def __init__(self, alg: RationalAlgebra, rows_w: list, degs: list[int], cols: list) -> None:
        self.alg, self.rows_w, self.degs = alg, rows_w, degs
        self.cols = [(c[0], c[1]) for c in cols]
        P = alg.P
        self.P = P

        self.edeg = [alg.s_degree(c[0]) for c in cols]
        self.factors = [[f for f in (c[2] if len(c) > 2 else [c[0]]) if alg.s_degree(f) > 0] for c in cols]
        self.mods = [[self._coeffs(f) for f in fs] for fs in self.factors]
        # len(coefficients of n_ij), without computing n_ij where the column knows its degree
        self.nlen = [[(n.degree(i) if isinstance(n, _Numerators) else alg.s_degree(n[i])) + 1 for i in range(len(n))]
                     for _, n in self.cols]
        self.ncoefs: dict[tuple[int, int], list] = {}
        self.mays: dict[tuple[int, int], set[int] | None] = {}
        self.hvals: dict[tuple[int, int, int], Any] = {}
        self.rems: dict[tuple[int, int, int], list] = {}
        self.eqs: dict[int, tuple[list, list]] = {}
        self.nulls: dict[int, tuple[list, list]] = {}

    def _coeffs(self, p) -> list:
        cf = self.alg.s_coeffs(p) if p else {}
        return [cf.get(t, self.P.zero) for t in range(self.alg.s_degree(p) + 1)]

    def _nc(self, j: int, i: int) -> list:
        """The coefficients of ``n_ij`` in s, lowest first."""
        key = (j, i)
        if key not in self.ncoefs:
            self.ncoefs[key] = self._coeffs(self.cols[j][1][i])
        return self.ncoefs[key]

    @staticmethod
    def _homogenized(n: list, b, a, zero):
        dn = len(n) - 1
        return sum((c * (-b) ** t * a ** (dn - t) for t, c in enumerate(n) if c), zero)

    def _hval(self, i: int, j: int, f: int):
        """``a^deg n * n_ij(-b/a)`` for the linear factor ``a s + b`` (a factor of ``e_j`` of multiplicity one: the
        value is zero where the row's own denominator does not vanish there, for ``e_j / den`` then carries it)."""
        key = (i, j, f)
        if key not in self.hvals:
            b, a = self.mods[j][f]
            n = self.cols[j][1]
            h = None
            if isinstance(n, _Numerators):
                fac = self.factors[j][f]
                h = self.P.zero if n.carries(i, fac) is False else n.hval(i, fac, b, a, self.P)
            self.hvals[key] = h if h is not None else self._homogenized(self._nc(j, i), b, a, self.P.zero)
        return self.hvals[key]

    def _reduce(self, p: list, e: list, k: int) -> tuple[list, int]:
        """``lc^steps * p mod e`` (fraction-free), with the power of ``lc`` it carries."""
        de = len(e) - 1
        lc = e[de]
        p = list(p)
        for t in range(len(p) - 1, de - 1, -1):
            c = p[t]
            if c:
                p = [lc * x for x in p]
                for r in range(de + 1):
                    p[t - de + r] -= c * e[r]
                k += 1
        return (p[:de] + [self.P.zero] * de)[:de], k

    def _rem(self, i: int, j: int, f: int, m: int) -> tuple[list, int]:
        lst = self.rems.setdefault((i, j, f), [])
        e = self.mods[j][f]
        while len(lst) <= m:
            if not lst:
                lst.append(self._reduce(self._nc(j, i), e, 0))
            else:
                prev, k = lst[-1]
                lst.append(self._reduce([self.P.zero] + prev, e, k))
        return lst[m]

    def _may(self, j: int, f: int) -> set[int] | None:
        """The rows whose value at the linear factor *f* of ``e_j`` may be non-zero (the others' own denominator
        lacks the factor, and ``e_j / den`` carries it); None for all."""
        key = (j, f)
        if key not in self.mays:
            n = self.cols[j][1]
            self.mays[key] = n.rows_with(self.factors[j][f]) if isinstance(n, _Numerators) else None
        return self.mays[key]

    def _equations(self, d: int) -> tuple[list, list]:
        if d in self.eqs:
            return self.eqs[d]
        P, k, degs = self.P, len(self.rows_w), self.degs
        unknowns = [(i, m) for i in range(k) for m in range(d - degs[i] + 1)]
        if not unknowns:
            self.eqs[d] = ([], [])
            return self.eqs[d]
        eqs = []
        pos: dict[int, list[tuple[int, int]]] = {}   # row i -> (place of its unknown, power m)
        for idx, (i, m) in enumerate(unknowns):
            pos.setdefault(i, []).append((idx, m))
        for j in range(len(self.cols)):
            nl = self.nlen[j]
            D = max(m + nl[i] - 1 for i, m in unknowns)
            for f, e in enumerate(self.mods[j]):       # each factor of e_j divides sum a_i n_ij
                if len(e) == 2:
                    b, a = e
                    eq = [P.zero] * len(unknowns)
                    may = self._may(j, f)
                    for i in pos if may is None else may:
                        if i in pos and nl[i]:
                            h = self._hval(i, j, f)
                            if h:
                                for idx, m in pos[i]:
                                    eq[idx] = h * (-b) ** m * a ** (D - m - nl[i] + 1)
                    eqs.append(eq)
                    continue
                rem = [self._rem(i, j, f, m) for i, m in unknowns]
                top = max(kk for _, kk in rem)
                lc = e[-1]
                scale = [lc ** (top - kk) for _, kk in rem]
                for t in range(len(e) - 1):
                    eqs.append([r[t] * sc if r[t] else P.zero for (r, _), sc in zip(rem, scale)])
            de = self.edeg[j]
            top = max((nl[i] - 1 + d - degs[i] for i in range(k)), default=-1)
            for t in range(d + de + 1, top + 1):     # and the quotient has degree at most d
                eqs.append([self._nc(j, i)[t - m] if 0 <= t - m < nl[i] else P.zero for i, m in unknowns])
        eqs = [r for r in eqs if any(r)]
        if P == ZZ:                                  # each equation over its integer content: smaller numbers
            eqs = [_primitive_int(r) for r in eqs]
        self.eqs[d] = (unknowns, eqs)
        return self.eqs[d]

    def _null(self, d: int) -> tuple[list, list]:
        if d in self.nulls:
            return self.nulls[d]
        P = self.P
        unknowns, eqs = self._equations(d)
        if eqs:
            null = _nullspace(eqs, len(unknowns), P)
        else:
            null = [[P.one if a == b else P.zero for a in range(len(unknowns))] for b in range(len(unknowns))]
        self.nulls[d] = (unknowns, null)
        return self.nulls[d]

    def dim(self, d: int) -> int:
        """An upper bound of the dimension of the generators of degree at most *d*: over the integers, the nullity
        modulo a 31-bit prime (the rank can only drop modulo a prime, and equals the rational one but for primes
        dividing some minor), else exactly."""
        if d in self.nulls or self.P != ZZ:
            return len(self._null(d)[1])
        unknowns, eqs = self._equations(d)
        if not eqs:
            return len(unknowns)
        return len(unknowns) - _rank_mod_p(eqs, _P)

    def rows(self, d: int) -> list[list]:
        """Generator rows ``[a W, -a W G]`` of degree at most *d* spanning them (a null-space basis)."""
        alg, ring, k, ny = self.alg, self.alg.ring, len(self.rows_w), len(self.rows_w[0])
        unknowns, null = self._null(d)
        out = []
        for x in null:
            a: list = [{} for _ in range(k)]
            for (i, m), v in zip(unknowns, x):
                if v:
                    a[i][m] = v
            a = [alg.from_s_coeffs(ai) if ai else ring.zero for ai in a]
            used = [i for i in range(k) if a[i]]
            qy = [ring.zero] * ny
            for i in used:
                for r, x in enumerate(self.rows_w[i]):
                    if x:
                        qy[r] = qy[r] + a[i] * x
            qu = []
            for e, n in self.cols:
                if isinstance(n, _Numerators) and sum(1 for i in used if n.xs[i]) <= 2:   # over the rows' denominators
                    v = _polynomial_sum(ring, [(a[i], n.xs[i]) for i in used if n.xs[i]])
                    if v is not None:
                        qu.append(-v)
                        continue
                p = sum((a[i] * n[i] for i in used if n[i]), ring.zero)
                qq, rr = p.div(e)
                if rr:                               # e_j | p over QQ(params)[s] only: e_j's content is not 1
                    v = alg.field.new(p, e)
                    if alg.s_degree(v.denom) > 0:
                        raise InternalError(f"generator system: w G column {len(qu) + 1} is not polynomial at "
                                            f"degree {d} (its denominator keeps {alg.to_sympy(v.denom)})")
                    qu.append(-v)
                    continue
                qu.append(-qq)
            out.append(_integral_row(alg, qy + qu))
        return out


def _polynomial_sum(ring, terms: list):
    """``sum a x`` for ring elements ``a`` and at most two field elements ``x`` where it is a ring element, by one
    exact division by the product of the distinct denominators (no gcd: the cancellation of a field sum takes
    multivariate gcds); None where it is not (then the caller divides by the column's own denominator)."""
    if not terms:
        return ring.zero
    dens = []
    for _, x in terms:
        if x.denom not in dens:
            dens.append(x.denom)
    L = reduce(lambda p, q: p * q, dens, ring.one)
    num = ring.zero
    for a, x in terms:
        rest = reduce(lambda p, q: p * q, [d for d in dens if d != x.denom], ring.one)
        num += a * x.numer * rest
    if L == ring.one:
        return num
    q, r = num.div(L)
    return None if r else q


def _integral_row(alg: RationalAlgebra, row: list) -> list:
    """A row of ring elements and field elements whose denominators are free of s (constants, or polynomials of the
    parameters) times the lcm of those denominators: a row of ring elements, the same generator up to that factor.

    By Gauss's lemma ``e_j`` divides ``sum a_i n_ij`` over ``ZZ[params][s]`` exactly where its content in s does;
    a plant entry ``1/(2 s + 2)`` (or ``1/(T s + T)``) gives ``e_j`` a content other than 1, and the quotient then
    has that content as a denominator."""
    dens = [x.denom for x in row if hasattr(x, "denom") and x.denom != alg.ring.one]
    if not dens:
        return [x.numer if hasattr(x, "denom") else x for x in row]
    L = alg.lcm_all(dens)
    out = []
    for x in row:
        if hasattr(x, "denom"):
            out.append(x.numer * L.exquo(x.denom) if x else alg.ring.zero)
        else:
            out.append(x * L if x else x)
    return out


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
    key = (poly.as_expr(), s)
    if key not in _HURWITZ:
        if len(_HURWITZ) > 4096:
            _HURWITZ.clear()
        _HURWITZ[key] = _hurwitz(poly, s)
    return _HURWITZ[key]


#: the verdicts of :func:`hurwitz` (a pure function of the polynomial, its symbols' assumptions included): a design
#: asks the same plant denominators several times
_HURWITZ: dict = {}


def _hurwitz(poly: sp.Poly, s: sp.Symbol) -> bool | None:
    if poly.degree() == 1:                      # a s + b: Hurwitz when a and b have the same strict sign
        a, b = poly.all_coeffs()
        return _sign_positive(b / a)
    _, factors = sp.factor_list(poly.as_expr(), s)
    result: bool | None = True
    for f, _mult in factors:
        fp = sp.Poly(f, s)
        if fp.degree() <= 0:
            continue
        verdict = routh_hurwitz(fp.all_coeffs())
        if verdict is False:
            return False
        if verdict is None:
            result = None
    return result


def routh_hurwitz(coeffs: Sequence) -> bool | None:
    """The Routh-Hurwitz test: whether the polynomial with these coefficients (highest power first) has every root
    strictly in the left half-plane, from the signs of the first column of its Routh array.

    The one Routh test of the toolkit: exact when the coefficients are exact (integers, sympy rationals, or floats
    turned into rationals with ``sympy.Rational(x)``, which is exact), and symbolic coefficients are decided through
    sympy's assumptions.  A zero in the first column is a root on or right of the imaginary axis: not Hurwitz.

    Parameters
    ----------
    coeffs : sequence
        The coefficients, highest power first (the leading one non-zero); numbers or sympy expressions.

    Returns
    -------
    True, False, or None when a sign cannot be decided.

    Examples
    --------
    >>> routh_hurwitz([1, 3, 3, 1]), routh_hurwitz([1, 0, 1]), routh_hurwitz([-1, -2, -5])    # (s+1)^3, s^2+1
    (True, False, True)
    >>> import sympy as sp
    >>> k = sp.Symbol("k", positive=True)
    >>> routh_hurwitz([1, k, 1]), routh_hurwitz([1, sp.Symbol("a"), 1])
    (True, None)
    """
    coeffs = list(coeffs)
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
