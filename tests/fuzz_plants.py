"""Random plants from every family a user may bring, and a check of a design that does not use the design code.

The families (:data:`FAMILIES`):

* ``nonmonic``: entries ``k / (a s + b)`` with ``a`` not 1, poles stable or not;
* ``shared-root``: a few roots per plant, each written in several forms across entries (``s + 1``, ``2 s + 2``,
  ``3 s + 3``) and at times non-primitive (``4 s + 6``);
* ``repeated``: repeated roots ``(a s + b)^2`` beside simple ones;
* ``second-order``: lightly damped modes ``p s^2 + q s + r`` (damping 0.02-0.2), non-monic;
* ``near-zero``: numerator zeros 1/50 away from a pole;
* ``unstable``: poles in the right half plane and at the origin;
* ``sym-entry``: ``K_ij / (T_ij s + 1)``, a positive gain and time constant per entry;
* ``sym-rowcol``: ``K_ij / ((a_i s + 1)(b_j s + 1))``, time constants per row and per column;
* ``sym-shared``: ``c_i k_j / (T_j s + 1)``, shared gains;
* ``sym-mixed``: symbolic time constants per row beside non-monic numeric entries.

Each plant may carry a disturbance or a process fault, and is designed with the default options, given poles, or
a given ``structure=`` (blind sets).

:func:`check_design` checks a design at random rational points with sympy alone, from the model's own ``G``,
``Gd`` and the fault columns built here (unit columns for sensors, ``G``'s columns for actuators, the process
fault's own column): ``Q_y G + Q_u = 0``, ``Q_y Gd = 0``, each signature entry 0 exactly where the residual is
blind, proper filters, stable poles at the nominal (and random positive) parameter values.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import sympy as sp
from hypothesis import strategies as st

s = sp.Symbol("s")

NUMERIC = ("nonmonic", "shared-root", "repeated", "second-order", "near-zero", "unstable")
SYMBOLIC = ("sym-entry", "sym-rowcol", "sym-shared", "sym-mixed")
FAMILIES = NUMERIC + SYMBOLIC


@dataclass
class Case:
    """A drawn plant and the options it is designed with."""

    family: str
    G: sp.Matrix
    Gd: sp.Matrix | None = None
    process: list | None = None          # a process fault's column
    params: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    def model(self):
        from fdi_symbolic import TransferMatrixModel

        ny, nu = self.G.shape
        return TransferMatrixModel(self.G, Gd=self.Gd, params=self.params or None, inputs=None if nu else [])

    def kwargs(self) -> dict:
        out = dict(self.options)
        if self.process is not None:
            out["extra_faults"] = {"f_p": list(self.process)}
        return out

    def __repr__(self) -> str:          # what hypothesis prints for a failing example: enough to rebuild it
        return (f"Case({self.family!r}, G={self.G.tolist()}, Gd={None if self.Gd is None else self.Gd.tolist()}, "
                f"process={self.process}, params={self.params}, options={self.options})")


# ------------------------------------------------------------------------------------------------ numeric entries
def _linear(draw, root: Fraction | None = None, stable: bool = True) -> sp.Expr:
    """``m (a s + b)``: a root written non-monic and at times non-primitive."""
    if root is None:
        a = draw(st.integers(1, 9))
        b = draw(st.integers(1, 9) if stable else st.integers(-4, 9))
        root = Fraction(-b, a)
    m = draw(st.sampled_from([1, 1, 2, 3]))
    a, b = root.denominator, -root.numerator
    return m * (a * s + b)


def _quadratic(draw) -> sp.Expr:
    """A lightly damped mode ``p s^2 + q s + r`` (damping 0.02-0.2), scaled by an integer."""
    w = draw(st.integers(1, 6))
    z = sp.Rational(draw(st.integers(1, 10)), 50)
    m = draw(st.sampled_from([1, 2, 5]))
    return sp.expand(m * sp.denom(z) * (s**2 + 2 * z * w * s + w**2))


def _numeric_entry(draw, family: str, roots: list[Fraction]) -> sp.Expr:
    if draw(st.integers(0, 5)) == 0:
        return sp.Integer(0)
    k = draw(st.sampled_from([k for k in range(-9, 10) if k]))
    if family == "shared-root":
        den = _linear(draw, draw(st.sampled_from(roots)))
        if draw(st.booleans()):
            den *= _linear(draw, draw(st.sampled_from(roots)))
    elif family == "repeated":
        den = _linear(draw, draw(st.sampled_from(roots))) ** draw(st.integers(1, 2))
    elif family == "second-order":
        den = _quadratic(draw) if draw(st.integers(0, 2)) else _linear(draw, draw(st.sampled_from(roots)))
    elif family == "near-zero":
        den = _linear(draw, draw(st.sampled_from(roots)))
        if draw(st.booleans()):
            r = Fraction(-int(sp.Poly(den, s).all_coeffs()[1]), int(sp.Poly(den, s).all_coeffs()[0]))
            return sp.cancel(k * (s - sp.Rational(r.numerator, r.denominator) + sp.Rational(1, 50)) / den)
    elif family == "unstable":
        den = _linear(draw, draw(st.sampled_from(roots)), stable=False)
        if draw(st.integers(0, 3)) == 0:
            den = s * _linear(draw, draw(st.sampled_from(roots)))
    else:                               # nonmonic
        den = _linear(draw, None, stable=draw(st.integers(0, 4)) > 0)
    return sp.cancel(k / den)


def _roots(draw, stable: bool) -> list[Fraction]:
    lo = 1 if stable else -3
    return [Fraction(-draw(st.sampled_from([b for b in range(lo, 10) if b])), draw(st.integers(1, 4)))
            for _ in range(draw(st.integers(2, 3)))]


# ---------------------------------------------------------------------------------------------- symbolic entries
def _pos(name: str) -> sp.Symbol:
    return sp.Symbol(name, positive=True)


def _symbolic_G(draw, family: str, ny: int, nu: int) -> tuple[sp.Matrix, dict]:
    params: dict[str, float] = {}

    def par(name: str, lo: int, hi: int) -> sp.Symbol:
        if name not in params:                      # distinct nominal values: no coincidence at the nominal point
            params[name] = draw(st.integers(lo, hi)) / 4 + len(params) / 1000
        return _pos(name)
    G = sp.zeros(ny, nu)
    for i in range(ny):
        for j in range(nu):
            if (i + j) and draw(st.integers(0, 6)) == 0:
                continue
            if family == "sym-entry":
                G[i, j] = par(f"K{i + 1}{j + 1}", 2, 40) / (par(f"T{i + 1}{j + 1}", 1, 40) * s + 1)
            elif family == "sym-rowcol":
                G[i, j] = par(f"K{i + 1}{j + 1}", 2, 40) / ((par(f"a{i + 1}", 1, 40) * s + 1)
                                                             * (par(f"b{j + 1}", 1, 40) * s + 1))
            elif family == "sym-shared":
                G[i, j] = par(f"c{i + 1}", 2, 40) * par(f"k{j + 1}", 2, 40) / (par(f"T{j + 1}", 1, 40) * s + 1)
            else:                                   # sym-mixed: a time constant per row, numeric non-monic elsewhere
                if i + j == 0 or draw(st.booleans()):       # the first entry symbolic: the family is symbolic
                    G[i, j] = draw(st.integers(1, 9)) / (par(f"T{i + 1}", 1, 40) * s + 1)
                else:
                    G[i, j] = sp.Integer(draw(st.integers(1, 9))) / _linear(draw)
    return G, params


# ---------------------------------------------------------------------------------------------------- the cases
@st.composite
def cases(draw, families=FAMILIES, max_ny: int = 6, max_nu: int = 3, max_symbolic: tuple[int, int] = (3, 2)) -> Case:
    """A plant of one of *families*, at most *max_ny* x *max_nu* (symbolic ones at most *max_symbolic*), with a
    disturbance or a process fault at times, and the options it is designed with."""
    family = draw(st.sampled_from(families))
    sym = family in SYMBOLIC
    ny = draw(st.integers(2, max_symbolic[0] if sym else max_ny))
    nu = draw(st.integers(1, min(max_symbolic[1] if sym else max_nu, ny - 1)))
    if sym:
        G, params = _symbolic_G(draw, family, ny, nu)
        roots = _roots(draw, True)
    else:
        roots = _roots(draw, family != "unstable")
        G = sp.Matrix(ny, nu, lambda i, j: _numeric_entry(draw, family, roots))
        params = {}
    if G.is_zero_matrix:
        G[0, 0] = sp.Integer(3) / (2 * s + 2)
    extra = draw(st.sampled_from(["plain", "plain", "disturbance", "process"])) if ny > nu + 1 else "plain"
    col = None
    if extra != "plain":
        col = sp.Matrix(ny, 1, lambda i, j: _numeric_entry(draw, "shared-root", roots) if draw(st.booleans()) else 0)
        if col.is_zero_matrix:
            col[ny - 1] = sp.Integer(1) / _linear(draw, roots[0])
    option = draw(st.sampled_from(["default", "default", "poles", "structure"]))
    case = Case(family, G, Gd=col if extra == "disturbance" else None,
                process=list(col) if extra == "process" else None, params=params)
    if option == "poles":
        case.options["poles"] = draw(st.sampled_from([-2, [-1, -3], sp.Rational(-1, 2)]))
    elif option == "structure":
        names = [f"f_y{i + 1}" for i in range(ny)] + ([f"f_u{j + 1}" for j in range(nu)] if nu > 1 else ["f_u"])
        k = draw(st.integers(1, 3))
        case.options["structure"] = [set(draw(st.lists(st.sampled_from(names), min_size=1, max_size=2, unique=True)))
                                     for _ in range(k)]
    return case


# ------------------------------------------------------------------------------------------------ the check
def _rational_point(symbols, rng: random.Random, nominal: dict | None = None) -> dict:
    out = {}
    for x in symbols:
        if nominal and str(x) in nominal:
            out[x] = sp.Rational(str(nominal[str(x)]))
        else:
            out[x] = sp.Rational(rng.randint(1_000, 99_999), rng.randint(1_000, 9_999))
    return out


def _at(expr, point: dict) -> sp.Rational:
    v = sp.sympify(expr).xreplace(point)
    if not v.is_Rational:
        raise AssertionError(f"{expr} is not a rational number at {point}: {v}")
    return v


def fault_columns(case: Case, model) -> list[tuple[str, sp.Matrix]]:
    """The fault columns built from the plant alone: unit columns, ``G``'s columns, the process column."""
    ny, nu = case.G.shape
    cols = [(f"f_{y}", sp.Matrix([1 if r == i else 0 for r in range(ny)])) for i, y in enumerate(model.outputs)]
    cols += [(f"f_{u}", case.G[:, j]) for j, u in enumerate(model.inputs)]
    if case.process is not None:
        cols.append(("f_p", sp.Matrix(case.process)))
    return cols


def check_design(case: Case, model, d, points: int = 2, seed: int = 0) -> None:
    """Raise AssertionError where the design *d* of *case* is wrong (see the module's docstring)."""
    rng = random.Random(seed)
    ny, nu = case.G.shape
    syms = sorted((case.G.free_symbols | (case.Gd.free_symbols if case.Gd is not None else set())) - {s}, key=str)
    cols = dict(fault_columns(case, model))
    if set(d.faults) - set(cols):
        raise AssertionError(f"the design names faults {sorted(set(d.faults) - set(cols))} the plant does not have")
    Q = d.Q
    for _ in range(points):
        pt = _rational_point(syms, rng)
        pt[s] = sp.Rational(rng.randint(1_000, 99_999), rng.randint(1_000, 9_999))
        Gp = case.G.xreplace(pt)
        for i, r in enumerate(d.residuals):
            qy = [_at(Q[i, k], pt) for k in range(ny)]
            qu = [_at(Q[i, ny + j], pt) for j in range(nu)]
            for j in range(nu):
                v = sum(qy[k] * Gp[k, j] for k in range(ny)) + qu[j]
                if v != 0:
                    raise AssertionError(f"{r} is not decoupled from input {j + 1}: Q_y G + Q_u = {v} at {pt}")
            if case.Gd is not None:
                v = sum(qy[k] * _at(case.Gd[k, 0], pt) for k in range(ny))
                if v != 0:
                    raise AssertionError(f"{r} sees the disturbance: Q_y Gd = {v} at {pt}")
            for kf, fname in enumerate(d.faults):
                v = sum(qy[k] * _at(cols[fname][k], pt) for k in range(ny))
                sig = int(d.signature.matrix[i, kf])
                if (v != 0) != bool(sig):
                    raise AssertionError(f"signature[{r}, {fname}] = {sig} but Q_y g = {v} at {pt}")
                if fname in d.specs[i].blind and v != 0:
                    raise AssertionError(f"{r} must be blind to {fname} but Q_y g = {v}")
    nominal = {x: sp.Rational(str(case.params[str(x)])) if str(x) in case.params else
               sp.Rational(rng.randint(100, 9_999), rng.randint(100, 999)) for x in syms}
    for i, r in enumerate(d.residuals):
        for k in range(ny + nu):
            q = sp.cancel(Q[i, k])
            if q == 0:
                continue
            num, den = sp.fraction(q)
            if sp.degree(num, s) > sp.degree(den, s):
                raise AssertionError(f"{r} entry {k} is improper: {q}")
            dn = sp.Poly(den.xreplace(nominal), s)
            if dn.degree() > 0:
                roots = np.roots([float(c) for c in dn.all_coeffs()])
                if not np.all(roots.real < 0):
                    raise AssertionError(f"{r} entry {k} has poles {roots} at {nominal}")
