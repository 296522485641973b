"""What every emitter reads from a filter: the input checks (filter, precision and form), the coefficients of a
filter with runtime parameters and the square-free factors of its characteristic polynomial (CasADi/sympy), and
the one-line rule of its poles written into headers and manifests, and the declared signal ranges the generated
code checks each sample against.

Owns: the filter as the generators see it.  May import: :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.modelfile`,
:mod:`fdi_symbolic.realize`, :mod:`fdi_symbolic.codegen.precision` and :mod:`fdi_symbolic.codegen.names`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..errors import CodegenError
from ..modelfile import DEFAULT_SIGNAL_LIMIT
from ..realize import DiscreteResidualFilter
from .names import _num
from .precision import check_precision

__all__ = ["pole_rule"]


def _check_filter(filt: DiscreteResidualFilter) -> None:
    if not isinstance(filt, DiscreteResidualFilter):
        raise CodegenError(f"expected a DiscreteResidualFilter, got {type(filt).__name__}")
    if filt.runtime_parameters:
        return
    for what, M in (("A", filt.A), ("B", filt.B), ("C", filt.C), ("D", filt.D)):
        if not np.all(np.isfinite(M)):
            raise CodegenError(f"filter matrix {what} holds NaN or inf")


def _check_single_runtime(precision: object, runtime_parameters: Iterable[str]) -> None:
    """Single precision needs the parameters baked in (checked before any design by the CLI)."""
    runtime_parameters = list(runtime_parameters)
    if precision == "single" and runtime_parameters:
        raise CodegenError("single precision needs the parameters baked in: computing the coefficients from "
                           f"{list(runtime_parameters)} in float on the target loses the digits of poles near "
                           "z = 1; generate without --runtime-parameters (regenerate for new values), or use double")


def _check_form(filt: DiscreteResidualFilter, precision: object, form: object) -> tuple[str, str]:
    """Validated (precision, form) for this filter: single precision needs the parameters baked in."""
    precision, form = check_precision(precision, form)
    _check_single_runtime(precision, filt.runtime_parameters)
    return precision, form


def _coefficients(filt: DiscreteResidualFilter):
    """Runtime-parameter filters: SX of the non-zero coefficients of [A B; C D] and of the characteristic
    polynomial of A (monic, highest power first, leading 1 left out), as functions of p."""
    import casadi as ca

    from ..realize import sympy_to_sx

    p = ca.SX.sym("p", len(filt.runtime_parameters))
    table = {n: p[k] for k, n in enumerate(filt.runtime_parameters)}
    entries = filt.coefficient_entries()
    mats = dict(zip("ABCD", filt.symbolic))
    exprs = [sympy_to_sx(mats[m][i, j], table) for m, i, j in entries]
    factors = _stability_factors(filt)
    charpoly = [sympy_to_sx(a, table) for f in factors for a in f]
    return p, entries, exprs, charpoly, [len(f) for f in factors]


def _stability_factors(filt: DiscreteResidualFilter) -> list[list]:
    """The square-free factors of det(zI - A(p)) that depend on the parameters, each monic, as lists of sympy
    coefficients (highest power first, the leading 1 left out).

    A Schur test on the whole characteristic polynomial is ill-conditioned when poles repeat (a pole of multiplicity
    m moves by eps^(1/m) under rounding, across the unit circle for filters with poles near z = 1); on square-free
    factors it is not.  Factors without parameters are checked here, once.
    """
    import sympy as sp
    from sympy.polys.matrices import DomainMatrix

    filt = filt.__dict__.get("_direct", filt)        # the poles are those of the direct form's A
    A = filt.symbolic[0]
    if A.shape[0] == 0:
        return []
    dm = DomainMatrix.from_Matrix(sp.Matrix(A))
    z = sp.Dummy("z")
    poly = sp.Poly(sum(dm.domain.to_sympy(c) * z ** k for k, c in enumerate(reversed(dm.charpoly()))), z)
    out = []
    for f, _ in poly.sqf_list()[1]:
        coeffs = [sp.cancel(c / f.LC()) for c in f.all_coeffs()][1:]
        if all(c.is_number for c in coeffs):
            roots = np.roots([1.0, *[float(c) for c in coeffs]]) if coeffs else []
            if len(roots) and np.max(np.abs(roots)) >= 1:  # pragma: no cover - realize() refuses unstable filters
                raise CodegenError("the filter has a pole on or outside the unit circle for every parameter value")
            continue
        out.append(coeffs)
    return out


def _positive_indices(filt: DiscreteResidualFilter) -> list[int]:
    """Indices of the runtime parameters declared positive in the model."""
    if filt.design is None:
        return []
    return [k for k, n in enumerate(filt.runtime_parameters) if filt.design.model.parameter(n).is_positive]


def _coefficient_grid(filt: DiscreteResidualFilter, fill) -> dict[str, list[list]]:
    """A, B, C, D as nested lists with ``fill(k)`` at the k-th non-zero coefficient and 0 elsewhere."""
    grids = {m: [[0] * M.shape[1] for _ in range(M.shape[0])] for m, M in zip("ABCD", filt.symbolic)}
    for k, (m, i, j) in enumerate(filt.coefficient_entries()):
        grids[m][i][j] = fill(k)
    return grids


def operating_point(filt: DiscreteResidualFilter) -> tuple[list[float], str]:
    """The operating point the filter's inputs are taken about (``[runtime] operating_point`` of the design's model,
    0 for the signals it does not name) and one line saying so, written into the headers: the generated code
    subtracts nothing, so its caller passes ``z - z0``.

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.

    Returns
    -------
    (list of float, str)
        ``z0``, one number per filter input, and the sentence (one line).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> z0, line = operating_point(realize(design_structured_residuals(m, normalize="paper"), params=m.nominal))
    >>> z0, line.startswith("z is the measurement less the operating point z0")
    ([0.0, 0.0, 0.00426], True)
    """
    model = getattr(filt.design, "model", None)
    op = {} if model is None else model.operating_point
    z0 = [float(op.get(n, 0.0)) for n in filt.inputs]
    named = [f"{n} = {_num(v)}" for n, v in zip(filt.inputs, z0) if v != 0.0]
    if not named:
        return z0, ("z is used as given (z0 = 0): the model declares no operating point ([runtime] operating_point), "
                    "so nothing is subtracted")
    others = ", 0 for the others" if len(named) < len(z0) else ""
    return z0, ("z is the measurement less the operating point z0 ([runtime] operating_point: " + ", ".join(named)
                + others + "): the code subtracts nothing, pass z - z0")


def _declared_bounds(filt: DiscreteResidualFilter) -> tuple[list[float], list[float]] | None:
    """The bounds the generated code checks every sample's z against: per filter input the model's declared range
    (``signal_ranges``, from the model file's ``[signals]`` table; +-``DEFAULT_SIGNAL_LIMIT`` for a signal without
    one, as :class:`~fdi_symbolic.monitor.ResidualMonitor` takes it) less the operating point z0 (the code takes
    ``z - z0``); None where the model declares no range (a filter without its design too): the code then checks
    only that z is finite."""
    model = getattr(filt.design, "model", None)
    ranges = dict(getattr(model, "signal_ranges", {}) or {})
    default = (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT)
    declared = [tuple(float(v) for v in ranges.get(n, default)) for n in filt.inputs]
    if all(r == default for r in declared):
        return None
    z0, _ = operating_point(filt)
    return [lo - o for (lo, _), o in zip(declared, z0)], [hi - o for (_, hi), o in zip(declared, z0)]


def pole_rule(filt: DiscreteResidualFilter) -> str:
    """How the filter's poles were chosen, and at which parameter values (one line, written into the headers and the
    manifest): a pole that follows the plant follows it at the design's nominal values, not at the values baked in
    or given at run time.

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.

    Returns
    -------
    str
        The sentence, one line.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> print(pole_rule(realize(design_structured_residuals(m), params=m.nominal)))   # doctest: +NORMALIZE_WHITESPACE
    filter poles at s = -0.0454 (the plant's slowest stable pole, to 3 digits; pass poles= to choose), at Ar = 1.5, c13 = 0.5,
    c32 = 0.4, c20 = 0.3
    """
    design = filt.design
    if design is None:
        return "filter poles: not recorded (a filter without its design)"
    model = design.model
    at = ", ".join(f"{k} = {_num(v)}" for k, v in model.nominal.items())
    if design.normalize == "paper":
        return "filter denominators: the plant's own (normalize = paper), as the parameters give them"
    if design.poles == "plant":
        return "filter poles: the plant's stable poles (poles = plant), as the parameters give them"
    if design.poles is not None:
        return f"filter poles: given ({design.poles}), fixed for every parameter value"
    from ..design import PoleRule

    note = design.pole_note or "filter poles: the default"
    follows = getattr(design, "pole_rule", None) is PoleRule.SLOWEST_STABLE
    return note + (f", at {at}" if at and follows else "")
