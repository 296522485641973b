"""Model error: how a plant that differs from its model moves the residuals, derived exactly.

A design on the nominal parameters ``theta0`` filters the measurements with ``Q(theta0) = [W, -W G(theta0)]``.
On a fault-free plant ``y = G(theta) u`` the residual is then not zero but the *model-error response*

    r_delta = W(theta0) [G(theta) - G(theta0)] u,

and its first-order part is ``sum_k (theta_k - theta0_k) S_k(s) u`` with the sensitivity transfer functions

    S_k(s) = W(theta0) dG/dtheta_k (theta0)         (nr x nu, one per parameter).

They are computed here with exact symbolic differentiation.  A residual whose every ``S_k`` is identically zero for
a parameter is immune to that parameter's error to every order (its ``W G(theta)`` does not depend on it), which
:func:`immune_parameters` checks exactly on ``W(theta0) G(theta)`` itself, not only on the derivative.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
>>> m = TransferMatrixModel.from_file("models/servo_physical.toml")
>>> d = design_structured_residuals(m, normalize="paper")
>>> sorted(immune_parameters(d)["r3"])          # the sensor comparison does not see J, b, k or R
['J', 'R', 'b', 'k', 'vmax']
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import sympy as sp

from .design import ResidualDesign, check_design
from .errors import DesignError
from .parsing import exact_number
from .polyalg import RationalAlgebra

__all__ = ["model_error_response", "sensitivities", "immune_parameters"]


def _nominal(design: ResidualDesign, params: Mapping[str, float] | None) -> dict[sp.Symbol, sp.Expr]:
    model = design.model
    if params is not None and not isinstance(params, Mapping):
        raise DesignError(f"params must be a mapping name -> value, got {type(params).__name__}")
    values, missing = model.parameter_values(params)
    if missing:
        raise DesignError(f"parameters {missing} have no nominal value: give them in params")
    return {model.parameter(k): exact_number(v, f"parameter {k!r}", DesignError) for k, v in values.items()}


def _parameters(design: ResidualDesign, names: Iterable[str] | None) -> list[sp.Symbol]:
    model = design.model
    if names is None:
        return list(model.parameters)
    if isinstance(names, str):
        names = [names]
    out = []
    for n in names:
        try:
            out.append(model.parameter(n))
        except Exception:
            raise DesignError(f"unknown parameter {n!r}; the model's parameters are "
                              f"{[p.name for p in model.parameters]}") from None
    return out


def model_error_response(design: ResidualDesign, params: Mapping[str, float] | None = None) -> sp.Matrix:
    """``W(theta0) G(theta) - W(theta0) G(theta0)`` (nr x nu): residuals of a fault-free plant ``theta`` per input.

    The plant parameters stay symbols; the filter is at the nominal values (or *params*).

    Parameters
    ----------
    design : ResidualDesign
        The symbolic design (its ``W`` and its model's ``G``).
    params : mapping, optional
        Values of the filter's design point that replace the model's nominal ones (every parameter needs a value).

    Returns
    -------
    sympy.Matrix
        ``nr x nu`` rational functions of ``s`` and of the plant parameters.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    >>> d = design_structured_residuals(m, poles=[-3])
    >>> d.residuals, [sp.factor(e) for e in model_error_response(d)]
    (('r1', 'r2', 'r3'), [0, 3*(K - 2)/(s + 3), 3*(K - 2)/(s + 3)])
    """
    check_design(design)
    nominal = _nominal(design, params)
    model = design.model
    key = ("model_error_response", tuple(sorted((str(k), v) for k, v in nominal.items())))
    cache = design.__dict__.setdefault("_cache", {})
    if key not in cache:                   # in the exact algebra: sympy's cancel of these products takes minutes
        alg = RationalAlgebra(model.s, model.parameters)
        W0 = sp.Matrix(design.W).subs(nominal)
        W = [[alg.to_field(x) for x in W0.row(i)] for i in range(W0.rows)]
        G = [[alg.to_field(x) for x in model.G.row(i)] for i in range(model.ny)]
        G0 = [[alg.to_field(x) for x in model.G.subs(nominal).row(i)] for i in range(model.ny)]
        D = [[a - b for a, b in zip(r, r0)] for r, r0 in zip(G, G0)]
        cache[key] = sp.ImmutableMatrix(W0.rows, model.nu, lambda i, j: alg.to_sympy(
            alg.dot(W[i], [D[k][j] for k in range(model.ny)])))
    return sp.Matrix(cache[key])


def sensitivities(design: ResidualDesign, parameters: Iterable[str] | None = None,
                  params: Mapping[str, float] | None = None) -> dict[str, sp.Matrix]:
    """``{name: S_k(s)}``: ``W(theta0) dG/dtheta_k (theta0)``, an nr x nu matrix of transfer functions in ``s``.

    Parameters
    ----------
    design : ResidualDesign
        The symbolic design (its ``W`` and its model's ``G``).
    parameters : iterable of str, optional
        Which parameters (default: all of the model's).
    params : mapping, optional
        Nominal values overriding the model's.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    >>> d = design_structured_residuals(m, poles=[-3])
    >>> sensitivities(d)["K"].T
    Matrix([[0, 3/(s + 3), 3/(s + 3)]])
    """
    check_design(design)
    syms = _parameters(design, parameters)
    nominal = _nominal(design, params)
    W0 = sp.Matrix(design.W).subs(nominal)
    G = sp.Matrix(design.model.G)
    return {p.name: (W0 * G.diff(p).subs(nominal)).applyfunc(sp.cancel) for p in syms}


def immune_parameters(design: ResidualDesign, params: Mapping[str, float] | None = None) -> dict[str, set[str]]:
    """``{residual: parameters whose error it cannot see}``, exactly.

    A residual is immune to parameter ``theta_k`` when ``W(theta0) G(theta)`` with every other parameter at its
    nominal value does not depend on ``theta_k`` at all: no error of that parameter alone, of any size, moves
    the fault-free residual.

    Parameters
    ----------
    design : ResidualDesign
        The symbolic design (its ``W`` and its model's ``G``).
    params : mapping, optional
        Nominal values overriding the model's (the filter's design point and the other parameters' values).

    Returns
    -------
    dict
        Residual name -> set of parameter names (every residual present, possibly with an empty set).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> sorted(immune_parameters(design_structured_residuals(m, normalize="paper"))["r1"])
    ['K1', 'T1']
    """
    check_design(design)
    nominal = _nominal(design, params)
    W0 = sp.Matrix(design.W).subs(nominal)
    G = sp.Matrix(design.model.G)
    out: dict[str, set[str]] = {r: set() for r in design.residuals}
    for p in design.model.parameters:
        others = {q: v for q, v in nominal.items() if q != p}
        WG = (W0 * G.subs(others)).applyfunc(sp.cancel)
        for i, r in enumerate(design.residuals):
            if not any(e.has(p) for e in WG.row(i)):
                out[r].add(p.name)
    return out
