"""Interval arithmetic with outward rounding: guaranteed enclosures of the range of a rational expression over a box.

The model-error bounds (:mod:`fdi_symbolic.modelerror`, :func:`fdi_symbolic.modelerror.steady_state_error_bound`) need
``max |c(theta)|`` over the declared parameter box for coefficients ``c`` that are rational functions of the
parameters.  Sampling the box gives a value that is reached, not a bound.  Here every operation is evaluated on
intervals and rounded outwards (``numpy.nextafter``; IEEE operations are correctly rounded, so one ulp each way
suffices), on a grid of sub-boxes, with the monotonicity test: the result contains every value the expression takes
in the box.  No library is added for this: mpmath's ``iv`` context evaluates one interval at a time, while these
enclosures are evaluated on thousands of sub-boxes at once with numpy.

Examples
--------
>>> import sympy as sp
>>> k, b = sp.symbols("k b", positive=True)
>>> lo, hi = interval_range(k / (2.71 * b + k**2), {k: (0.0477, 0.0583), b: (3.24e-4, 3.96e-4)})
>>> round(lo, 3), round(hi, 3)          # the range of the gain k / (R b + k^2): its two corners
(13.037, 15.127)
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import sympy as sp

from .errors import DesignError

__all__ = ["interval_range", "MAX_BOXES"]

#: sub-boxes of the parameter box on which interval arithmetic encloses each coefficient's range
MAX_BOXES = 4096


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -np.inf)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, np.inf)


def _const(v: sp.Expr, n: int) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(v, sp.Rational):
        f = float(v.p) / float(v.q) if v.q != 1 else float(v.p)
        exact = isinstance(v, sp.Integer) and abs(v.p) < 2 ** 53
    else:
        f = float(v)
        exact = isinstance(v, sp.Float)
    if exact:
        return np.full(n, f), np.full(n, f)
    w = 4 * np.finfo(float).eps * abs(f) + np.finfo(float).tiny     # a few ulps: conversion and division rounding
    return np.full(n, f - w), np.full(n, f + w)


def _mul(a, b):
    p = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return _down(p.min(axis=0)), _up(p.max(axis=0))


def _inv(a):
    if np.any((a[0] <= 0) & (a[1] >= 0)):
        raise ZeroDivisionError
    return _down(1.0 / a[1]), _up(1.0 / a[0])


def _pow(a, k: int):
    if k == 0:
        return np.ones_like(a[0]), np.ones_like(a[0])
    if k < 0:
        return _inv(_pow(a, -k))
    out = a
    for _ in range(k - 1):
        out = _mul(out, a)
    if k % 2 == 0:                                   # even powers of an interval holding 0 start at 0
        lo = np.where((a[0] <= 0) & (a[1] >= 0), 0.0, out[0])
        return np.maximum(lo, 0.0), out[1]
    return out


def _eval(expr: sp.Expr, box: Mapping[sp.Symbol, tuple[np.ndarray, np.ndarray]], n: int):
    if expr.is_Number:
        return _const(expr, n)
    if expr.is_Symbol:
        if expr not in box:
            raise DesignError(f"no interval for {expr}")
        return box[expr]
    if expr.is_Add:
        lo, hi = np.zeros(n), np.zeros(n)
        for a in expr.args:
            x = _eval(a, box, n)
            lo, hi = _down(lo + x[0]), _up(hi + x[1])
        return lo, hi
    if expr.is_Mul:
        out = (np.ones(n), np.ones(n))
        for a in expr.args:
            out = _mul(out, _eval(a, box, n))
        return out
    if expr.is_Pow and expr.exp.is_Integer:
        return _pow(_eval(expr.base, box, n), int(expr.exp))
    raise DesignError(f"interval arithmetic supports rational expressions only, got {expr}")


#: expressions up to this many operations are factored before interval evaluation (fewer repeated symbols)
FACTOR_MAX_OPS = 400


def _factored(expr: sp.Expr) -> sp.Expr:
    """*expr* over one denominator with numerator and denominator factored: interval arithmetic overestimates
    with every repeated occurrence of a symbol (``a k - a g k`` is far wider than ``a k (1 - g)``)."""
    e = sp.cancel(expr)
    if sp.count_ops(e) <= FACTOR_MAX_OPS:
        num, den = sp.fraction(e)
        e = sp.factor(num) / sp.factor(den)
    return e


def interval_range(expr: sp.Expr, bounds: Mapping[sp.Symbol, tuple[float, float]],
                   max_boxes: int = MAX_BOXES) -> tuple[float, float]:
    """An enclosure ``(lo, hi)`` of the range of the rational expression *expr* over the box *bounds*.

    Interval arithmetic with outward rounding on a uniform grid of at most *max_boxes* sub-boxes, with the
    monotonicity test (a parameter whose partial derivative keeps its sign on a sub-box is fixed at the end that
    lowers, or raises, the expression): every value the expression takes in the box lies in ``[lo, hi]``, and the
    enclosure is exact, up to rounding, where the expression is monotone in each parameter.

    Parameters
    ----------
    expr : sympy.Expr
        A rational expression of the parameters in *bounds*.
    bounds : mapping of sympy.Symbol to (float, float)
        Each parameter's interval ``(lo, hi)``.
    max_boxes : int
        The most sub-boxes the box is cut into (default ``MAX_BOXES``, 4096).

    Returns
    -------
    (float, float)
        ``(lo, hi)``, an outward-rounded enclosure of the range.

    Examples
    --------
    >>> import sympy as sp
    >>> x, y = sp.symbols("x y")
    >>> lo, hi = interval_range(x / (x + y), {x: (1.0, 2.0), y: (1.0, 2.0)})
    >>> round(lo, 6), round(hi, 6)                 # monotone in x and y: the exact range [1/3, 2/3]
    (0.333333, 0.666667)
    """
    expr = _factored(sp.sympify(expr))
    syms = [p for p in bounds if p in expr.free_symbols]
    if not syms:
        if not expr.is_Number:
            raise DesignError(f"{expr} depends on symbols without bounds")
        v = _const(expr, 1)
        return float(v[0][0]), float(v[1][0])
    per = max(1, int(max_boxes ** (1.0 / len(syms))))
    edges = [np.linspace(*bounds[p], per + 1) for p in syms]
    grids = np.meshgrid(*[np.arange(per)] * len(syms), indexing="ij")
    idx = [g.reshape(-1) for g in grids]
    n = idx[0].size
    box = {p: (e[i], e[i + 1]) for p, e, i in zip(syms, edges, idx)}
    where = ", ".join(f"{p} in [{bounds[p][0]:g}, {bounds[p][1]:g}]" for p in syms)
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
            # monotonicity test: where a partial derivative keeps its sign on a sub-box, the extremes lie on the face
            # where that parameter is at the end that lowers (raises) the expression; fixing it there is exact
            low, high = dict(box), dict(box)
            for p in syms:
                g = _eval(_factored(sp.diff(expr, p)), box, n)
                up, down = g[0] >= 0, g[1] <= 0
                a, b = box[p]
                low[p] = (np.where(up, a, np.where(down, b, a)), np.where(up, a, np.where(down, b, b)))
                high[p] = (np.where(up, b, np.where(down, a, a)), np.where(up, b, np.where(down, a, b)))
            lo = _eval(expr, low, n)[0]
            hi = _eval(expr, high, n)[1]
    except ZeroDivisionError:
        raise DesignError(f"{_short(expr)} has a pole inside the parameter box ({where}), or its denominator "
                          "underflows double precision there") from None
    except FloatingPointError:
        raise DesignError(f"the range of {_short(expr)} over the parameter box ({where}) overflows double precision: "
                          "narrow the box or rescale the model's units") from None
    lo, hi = float(lo.min()), float(hi.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise DesignError(f"the range of {_short(expr)} over the parameter box ({where}) overflows double precision: "
                          "narrow the box or rescale the model's units")
    return lo, hi


def _short(expr: sp.Expr, limit: int = 120) -> str:
    text = str(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."

