"""Minimal state-space realization and discretization of residual filters.

:func:`realize` turns a :class:`~fdi_symbolic.design.ResidualDesign` into one joint
discrete-time filter ``x[k+1] = A x[k] + B z[k]``, ``r[k] = C x[k] + D z[k]`` on
``z = [y; u]`` producing all residuals at once.  The continuous-time realization is
built exactly over the rationals at the given parameter values, column by column
(controllable form of each column's common denominator), then reduced to a minimal
one (its order is the McMillan degree of ``Q(s)``) by exact observable and
controllable projections.  Tustin is applied exactly (scipy's bilinear formulas in
rational arithmetic), so generated code is bit-for-bit reproducible; zero-order
hold uses ``scipy.signal.cont2discrete`` on the float matrices.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
>>> from fdi_symbolic.realize import realize
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> d = design_structured_residuals(m, normalize="paper")
>>> realize(d, params={"K1": 300.0, "T1": 0.5, "K2": 310.0, "T2": 0.6}, Ts=0.001).nx
4
>>> realize(d, Ts=0.001, params=m.nominal).nx        # T1 = T2: two states suffice
2
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp
from scipy.signal import cont2discrete
from sympy import QQ
from sympy.polys.matrices import DomainMatrix

from .design import ResidualDesign, check_design
from .errors import ModelError, NumericsWarning, RealizationError
from .numerics import check_sample_time, schur_stable, spectral_radius
from .progress import note as _note

__all__ = ["realize", "DiscreteResidualFilter", "continuous_realization", "minimal_realization", "sympy_to_sx", "affine_terms",
           "MAX_REALIZATION_STATES", "parameter_trace", "near_cancellations", "balanced_realization",
           "BALANCE_CONDITION", "NEAR_CANCELLATION"]

METHODS = {"tustin": "bilinear", "zoh": "zoh"}


@dataclass
class DiscreteResidualFilter:
    """A discrete-time residual filter on ``z = [y; u]``.

    Built by :func:`realize`; the constructor's parameters are also its attributes.

    Parameters
    ----------
    A, B, C, D : numpy.ndarray
        ``x[k+1] = A x[k] + B z[k]``, ``r[k] = C x[k] + D z[k]`` (NaN where runtime parameters have no values).
    Ts : float
        Sample time in seconds.
    method : str
        ``"tustin"`` or ``"zoh"``.
    inputs : tuple of str
        Names of ``z`` (outputs then inputs of the model).
    residuals : tuple of str
        Names of the residuals, the rows of ``r``.
    params : dict
        Parameter values used.
    continuous : tuple of numpy.ndarray
        The minimal continuous-time ``(A, B, C, D)`` it was discretized from.
    design : ResidualDesign or None, default None
        The design it realizes (``None``: not kept).
    runtime_parameters : tuple of str, default ()
        The parameters the coefficients are functions of, given at run time (empty: all baked in).
    symbolic : tuple of sympy.Matrix or None, default None
        The discrete ``(A, B, C, D)`` as rational functions of the runtime parameters (``None`` without them).
    exact : tuple or None, default None
        The discrete ``(A, B, C, D)`` exactly, as lists of rows of ``fractions.Fraction``, where the
        discretization is exact (Tustin with the parameters baked in): the reference of the measured
        double-precision error (:func:`fdi_symbolic.codegen.accuracy.extended_reference`).
    balancing : numpy.ndarray or None, default None
        The similarity ``x = T x_balanced`` that balanced an ill-conditioned realization
        (:func:`balanced_realization`); None where the realization was kept.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> f.nx, f.nz, f.nr, f.spectral_radius() < 1
    (2, 3, 3, True)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ts: float
    method: str
    inputs: tuple[str, ...]
    residuals: tuple[str, ...]
    params: dict[str, float]
    continuous: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    design: ResidualDesign | None = field(default=None, repr=False)
    runtime_parameters: tuple[str, ...] = ()
    symbolic: tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Matrix] | None = field(default=None, repr=False)
    #: the discrete (A, B, C, D) exactly (lists of rows of ``fractions.Fraction``), where the discretization is exact
    #: (Tustin with the parameters baked in): the reference of the measured double-precision error
    exact: tuple | None = field(default=None, repr=False)
    #: the similarity that balanced the realization (``x = T x_balanced``), None where it was well conditioned
    balancing: np.ndarray | None = field(default=None, repr=False)

    def __getstate__(self) -> dict:
        # the compiled library a CompiledFilter.shared keeps on the filter is a ctypes handle: built again on use;
        # the numpy evaluator of the coefficients likewise
        return {k: v for k, v in self.__dict__.items() if k not in ("_compiled_base", "_numeric_fn")}

    @property
    def numeric(self) -> bool:
        """False when the matrices hold NaN because runtime parameters have no values (use :meth:`at`)."""
        return bool(np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.D)))

    def at(self, params: Mapping[str, float] | None = None) -> DiscreteResidualFilter:
        """A numeric copy of a filter with runtime parameters, at *params* (default: the nominal values)."""
        if not self.runtime_parameters:
            if params:
                raise RealizationError("this filter has its parameters baked in; realize the design again")
            return self
        values = _bind(self.design.model, params, self.params)
        mats = _evaluate(self.symbolic, self.design.model, values)
        return DiscreteResidualFilter(*mats, self.Ts, self.method, self.inputs, self.residuals, values,
                                      self.continuous, self.design)

    def schedule(self, params: Mapping[str, Any] | None, t: Any) -> np.ndarray:
        """``N x len(runtime_parameters)``: the value of each runtime parameter at each time of *t* (seconds from
        the record's first sample), from *params*: per name a number, an array of one value per sample, or a
        callable of ``t`` (an array of times, or one time); names not given keep the filter's value (nominal).

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_strings([["1/(T*s + 1)"], ["2/(T*s + 1)"]], params={"T": 0.5},
        ...                                      positive=["T"])
        >>> f = realize(design_structured_residuals(m), Ts=0.01)
        >>> f.schedule({"T": lambda t: 0.5 + t}, [0.0, 0.01]).ravel().tolist()
        [0.5, 0.51]
        """
        if not self.runtime_parameters:
            raise RealizationError("this filter has its parameters baked in: it takes no parameters per sample "
                                   "(realize the design with params=None for runtime parameters)")
        model = self.design.model if self.design is not None else None
        positive = {p.name for p in model.parameters if p.is_positive} if model is not None else set()
        return parameter_trace(self.runtime_parameters, params, self.params, t, positive, RealizationError)

    def matrices_at(self, p: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` in double precision at the runtime parameter values *p* (in ``runtime_parameters``
        order), from the coefficients' rational functions compiled once with numpy (fast enough for every sample
        of a record; :meth:`at` evaluates them exactly but slowly)."""
        if not self.runtime_parameters:
            return self.A, self.B, self.C, self.D
        fn = self.__dict__.get("_numeric_fn")
        if fn is None:
            by_name = {s.name: s for M in self.symbolic for s in M.free_symbols}
            args = [by_name.get(n, sp.Symbol(n)) for n in self.runtime_parameters]
            fn = sp.lambdify(args, [sp.Matrix(M) for M in self.symbolic], modules="numpy")
            self.__dict__["_numeric_fn"] = fn
        with np.errstate(all="ignore"):
            mats = fn(*[float(v) for v in p])
        return tuple(np.asarray(M, dtype=float).reshape(S.shape) for M, S in zip(mats, self.symbolic))

    def simulate_scheduled(self, Z: Any, P: Any, x0: Any = None, return_state: bool = False) -> Any:
        """Residuals of a record ``Z`` (N x nz) with the runtime parameters changing per sample (``P``: N x np, see
        :meth:`schedule`): a linear parameter-varying filter, the state carries over and the coefficients are those
        of each sample's parameter values (computed once per distinct row).  Rows of ``Z`` holding NaN or inf, and
        samples whose parameters make the filter undefined or unstable, give NaN residuals and leave the state
        unchanged (as the generated C's ``_step``).  With *return_state*, ``(R, x)``: also the final state."""
        Z = np.asarray(Z, dtype=float)
        if Z.ndim != 2 or Z.shape[1] != self.nz:
            raise RealizationError(f"Z must have shape (N, {self.nz}) (columns {list(self.inputs)}), got {Z.shape}")
        P = np.asarray(P, dtype=float).reshape(Z.shape[0], -1)
        if P.shape[1] != len(self.runtime_parameters):
            raise RealizationError(f"P must have {len(self.runtime_parameters)} columns {list(self.runtime_parameters)}")
        x = np.zeros(self.nx) if x0 is None else np.asarray(x0, dtype=float).reshape(self.nx)
        R = np.full((Z.shape[0], self.nr), np.nan)
        cache: dict[tuple, Any] = {}
        last_key, mats = None, None
        for k in range(Z.shape[0]):
            key = tuple(P[k])
            if key != last_key:
                mats = cache.get(key)
                if mats is None:
                    mats = self.matrices_at(key)
                    ok = all(np.all(np.isfinite(M)) for M in mats) and schur_stable(mats[0])
                    mats = mats if ok else False
                    if len(cache) > 4096:
                        cache.clear()
                    cache[key] = mats
                last_key = key
            z = Z[k]
            if mats is False or not np.all(np.isfinite(z)):
                continue
            A, B, C, D = mats
            r = C @ x + D @ z
            xn = A @ x + B @ z
            if np.all(np.isfinite(xn)):
                R[k] = r
                x = xn
        return (R, x) if return_state else R

    def coefficient_entries(self) -> list[tuple[str, int, int]]:
        """Structurally non-zero entries of A, B, C, D (those the generated code computes)."""
        mats = self.symbolic if self.symbolic is not None else (self.A, self.B, self.C, self.D)
        out = []
        for name, M in zip("ABCD", mats):
            rows, cols = M.shape
            for i in range(rows):
                for j in range(cols):
                    if M[i, j] != 0:
                        out.append((name, i, j))
        return out

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nz(self) -> int:
        return self.B.shape[1]

    @property
    def nr(self) -> int:
        return self.C.shape[0]

    def spectral_radius(self) -> float:
        return spectral_radius(self.A)

    @property
    def settling_time(self) -> float:
        """Seconds until the filter's transients from rest have decayed to 1 %: ``4.6`` time constants of its
        slowest pole (0 for a static filter), what a monitor's start-up mask must cover.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> round(realize(design_structured_residuals(m, normalize="paper"), params=m.nominal).settling_time, 2)
        3.63
        """
        if not self.numeric or self.nx == 0:
            return 0.0
        rho = spectral_radius(self.A)
        return 0.0 if rho == 0 else float(-math.log(100.0) * self.Ts / math.log(rho))

    def simulate(self, Z: Any, x0: Any = None) -> np.ndarray:
        """Residuals of a whole record ``Z`` (N x nz) from state *x0* (default zero)."""
        if not self.numeric:
            raise RealizationError(f"runtime parameters {list(self.runtime_parameters)} have no values: use .at(params)")
        Z = np.asarray(Z, dtype=float)
        if Z.ndim != 2 or Z.shape[1] != self.nz:
            raise RealizationError(f"Z must have shape (N, {self.nz}) (columns {list(self.inputs)}), got {Z.shape}")
        if not np.all(np.isfinite(Z)):
            raise RealizationError("Z holds NaN or inf")
        x = np.zeros(self.nx) if x0 is None else np.asarray(x0, dtype=float).reshape(self.nx)
        R = np.empty((Z.shape[0], self.nr))
        A, B, C, D = self.A, self.B, self.C, self.D
        for k, z in enumerate(Z):
            R[k] = C @ x + D @ z
            x = A @ x + B @ z
        return R

    def to_control(self) -> Any:
        """The discrete filter as a python-control ``StateSpace`` with ``dt = Ts`` and the signal names.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
        >>> sys = f.to_control()
        >>> sys.dt, sys.input_labels, sys.output_labels
        (0.001, ['y1', 'y2', 'u'], ['r1', 'r2', 'r3'])
        """
        import control

        if not self.numeric:
            raise RealizationError(f"runtime parameters {list(self.runtime_parameters)} have no values: use .at(params)")
        return control.ss(self.A, self.B, self.C, self.D, self.Ts, inputs=list(self.inputs),
                          outputs=list(self.residuals), name=f"{self.name}_filter")

    @property
    def name(self) -> str:
        """The model name (used for generated code)."""
        return self.design.model.name if self.design is not None else "filter"

    def to_casadi(self):
        """``casadi.Function("residual_step", [x, z], [x_next, r])`` built from SX (no callbacks).

        Zero entries of ``A, B, C, D`` are dropped, so the generated code touches only the non-zero terms.
        """
        import casadi as ca

        x = ca.SX.sym("x", self.nx)
        z = ca.SX.sym("z", self.nz)
        if not self.runtime_parameters:
            x_next = _sx_affine(self.A, self.B, x, z)
            r = _sx_affine(self.C, self.D, x, z)
            return ca.Function("residual_step", [x, z], [x_next, r], ["x", "z"], ["x_next", "r"])
        p = ca.SX.sym("p", len(self.runtime_parameters))
        table = {name: p[k] for k, name in enumerate(self.runtime_parameters)}
        A, B, C, D = ([[sympy_to_sx(M[i, j], table) for j in range(M.shape[1])] for i in range(M.shape[0])]
                      for M in self.symbolic)
        x_next = _sx_affine(A, B, x, z)
        r = _sx_affine(C, D, x, z)
        return ca.Function("residual_step", [x, z, p], [x_next, r], ["x", "z", "p"], ["x_next", "r"])

    def to_casadi_batch(self, N: int):
        """``mapaccum`` of :meth:`to_casadi` over *N* samples: ``(x0, Z[nz x N]) -> (X[nx x N], R[nr x N])``.

        Feed long records chunk by chunk (build it for N of about 10**3-10**4, not for a whole record).
        """
        if isinstance(N, bool) or not isinstance(N, int) or N < 1:
            raise RealizationError(f"N must be a positive integer, got {N!r}")
        return self.to_casadi().mapaccum("residual_batch", N, 1)

    def _repr_html_(self) -> str:
        kind = (f"runtime parameters {', '.join(self.runtime_parameters)}" if self.runtime_parameters
                else "parameters baked in")
        rows = "".join(f"<tr><th>{n}</th><td>{M.shape[0]} x {M.shape[1]}</td></tr>"
                       for n, M in zip("ABCD", (self.A, self.B, self.C, self.D)))
        return (f"<p><b>DiscreteResidualFilter</b> {self.name}: {self.nx} states, z = [{', '.join(self.inputs)}] "
                f"&rarr; r = [{', '.join(self.residuals)}], Ts = {self.Ts} s ({self.method}), {kind}, "
                f"spectral radius {self.spectral_radius() if self.numeric else float('nan'):.6f}</p>"
                f"<table>{rows}</table>")

    def __str__(self) -> str:
        with np.printoptions(precision=6, suppress=False):
            return (f"{self!r}\nA =\n{self.A}\nB =\n{self.B}\nC =\n{self.C}\nD =\n{self.D}")

    def __repr__(self) -> str:
        return (f"DiscreteResidualFilter(nx={self.nx}, nz={self.nz} {list(self.inputs)}, nr={self.nr} "
                f"{list(self.residuals)}, Ts={self.Ts}, method={self.method!r})")


def parameter_trace(names: Sequence[str], params: Mapping[str, Any] | None, defaults: Mapping[str, float], t: Any,
                    positive: Any = (), error: type[Exception] = RealizationError) -> np.ndarray:
    """``N x len(names)``: each parameter's value at each time of *t*, from *params* (per name a number, an array of
    one value per sample, or a callable of ``t``), else from *defaults*; finite, and > 0 where declared positive.

    Parameters
    ----------
    names : sequence of str
        The parameters, the columns of the result.
    params : mapping or None
        Per name a number, an array of one value per sample, or a callable of ``t`` (``None``: all from *defaults*).
    defaults : mapping name -> float
        The value of a parameter *params* does not give.
    t : array_like
        The sample times, seconds (one row per time).
    positive : collection of str, default ()
        Names whose values must be > 0.
    error : type of Exception, default RealizationError
        The exception raised on a bad value.

    Returns
    -------
    numpy.ndarray
        ``N x len(names)`` values.

    Examples
    --------
    >>> parameter_trace(["vx", "m"], {"vx": lambda t: 15.0 + 10.0 * t}, {"m": 1500.0}, [0.0, 0.5, 1.0], {"vx"})
    array([[  15., 1500.],
           [  20., 1500.],
           [  25., 1500.]])
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    n = t.shape[0]
    names = list(names)
    if params is None:
        params = {}
    if not isinstance(params, Mapping):
        raise error(f"params must be a mapping name -> number, array (one value per sample) or callable of t, "
                    f"got {type(params).__name__}")
    unknown = [k for k in params if k not in names]
    if unknown:
        raise error(f"params names unknown parameters {unknown}; the parameters given per sample are {names}")
    P = np.empty((n, len(names)))
    for j, name in enumerate(names):
        v = params.get(name, defaults.get(name))
        if v is None:
            raise error(f"parameter {name!r} has no value: give it in params (a number, an array or a callable of t)")
        if callable(v):
            try:
                with np.errstate(all="ignore"):
                    try:                # a function of the array of times, else of one time
                        col = np.asarray(v(t), dtype=float)
                    except (TypeError, ValueError):
                        col = None
                    if col is not None and col.shape == ():
                        col = np.broadcast_to(col, (n,))
                    if col is None or col.shape != (n,):
                        col = np.array([float(v(float(tk))) for tk in t])
            except (TypeError, ValueError, ArithmeticError) as exc:
                raise error(f"parameter {name!r}: the callable failed on the sample times ({exc})") from None
        elif isinstance(v, bool) or isinstance(v, (str, bytes)):
            raise error(f"parameter {name!r} must be a number, an array or a callable of t, got {v!r}")
        else:
            try:
                col = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise error(f"parameter {name!r} must be a number, an array or a callable of t, got {v!r}") from None
            if col.ndim == 0:
                col = np.broadcast_to(col, (n,))
            elif col.ndim != 1 or col.shape[0] != n:
                raise error(f"parameter {name!r}: an array of one value per sample ({n}) is needed, got shape "
                            f"{col.shape}")
        if not np.all(np.isfinite(col)):
            raise error(f"parameter {name!r} must be finite at every sample (NaN or inf in its values)")
        if name in set(positive) and not np.all(col > 0):
            raise error(f"parameter {name!r} is declared positive, got {float(col.min())!r} at some sample")
        P[:, j] = col
    return P


def affine_terms(M, N, group: bool = False) -> list[list[tuple[Any, list[tuple[int, str, int]]]]]:
    """The terms of each row of ``M x + N z`` in the order generated code computes them: ``(coefficient,
    [(sign, "x" or "z", index), ...])``, the x terms first, zero entries left out.

    Entries are numbers (baked in) or symbolic coefficients (CasADi SX or names, for runtime parameters).  With
    *group* (numbers only), inputs whose coefficients are equal or opposite share one product, ``c * (z_a - z_b)``:
    a residual that compares two sensors then rounds their difference (exact when they are close) instead of two
    large products whose rounding errors, the same sample after sample for a slowly varying signal, add up in the
    filter state (what single precision needs; see :mod:`fdi_symbolic.codegen.precision`).

    Parameters
    ----------
    M : sequence of sequences
        The coefficients of ``x``, row by row (numbers, CasADi SX or names).
    N : sequence of sequences
        The coefficients of ``z``, row by row, as *M*.
    group : bool, default False
        Let inputs with equal or opposite numeric coefficients share one product.

    Returns
    -------
    list of lists of (coefficient, list of (int, str, int))
        Per row, its terms: a coefficient and the ``(sign, "x" or "z", index)`` it multiplies.

    Examples
    --------
    >>> affine_terms([[0.5]], [[2.0, -2.0]], group=True)
    [[(0.5, [(1, 'x', 0)]), (2.0, [(1, 'z', 0), (-1, 'z', 1)])]]
    """
    import casadi as ca

    def number(v) -> bool:
        return isinstance(v, (int, float, np.floating))

    def nonzero(v) -> bool:
        return (v != 0) if number(v) else not (isinstance(v, ca.SX) and v.is_zero())

    def coef(v):
        return float(v) if number(v) else v
    rows = []
    for i in range(len(M)):
        terms = [(coef(M[i][j]), [(1, "x", j)]) for j in range(len(M[i])) if nonzero(M[i][j])]
        zs = [(coef(N[i][j]), j) for j in range(len(N[i])) if nonzero(N[i][j])]
        while zs:
            c, j = zs.pop(0)
            members = [(1, "z", j)]
            if group and number(c):
                for other in [t for t in zs if number(t[0]) and abs(t[0]) == abs(c)]:
                    members.append((1 if other[0] == c else -1, "z", other[1]))
                    zs.remove(other)
            terms.append((c, members))
        rows.append(terms)
    return rows


def _sx_affine(M, N, x, z, group: bool = False):
    """``M x + N z`` as SX over the terms of :func:`affine_terms` (in their fixed order).

    Entries are numbers (baked in) or SX expressions (runtime parameters).
    """
    import casadi as ca

    out = []
    for terms in affine_terms(M, N, group):
        acc = None
        for c, members in terms:
            v = None
            for sign, kind, j in members:
                e = x[j] if kind == "x" else z[j]
                v = (e if sign > 0 else -e) if v is None else (v + e if sign > 0 else v - e)
            term = v if isinstance(c, float) and c == 1.0 else c * v
            acc = term if acc is None else acc + term
        out.append(ca.SX(0) if acc is None else acc)
    return ca.vertcat(*out) if out else ca.SX(0, 1)


def sympy_to_sx(expr: sp.Expr, table: dict):
    """Convert a rational sympy expression in named symbols to CasADi SX (no callbacks, no eval).

    Parameters
    ----------
    expr : sympy.Expr
        A rational expression (sums, products, integer powers) in named symbols.
    table : dict str -> casadi.SX
        The SX expression of each symbol, by name; an unknown symbol raises :class:`RealizationError`.

    Returns
    -------
    casadi.SX

    Examples
    --------
    >>> import casadi as ca, sympy as sp
    >>> K = ca.SX.sym("K")
    >>> float(ca.Function("f", [K], [sympy_to_sx(sp.Symbol("K") ** 2 / 2, {"K": K})])(3.0))
    4.5
    """
    import casadi as ca

    expr = sp.sympify(expr)
    if expr.is_Number:
        return ca.SX(float(expr))
    if expr.is_Symbol:
        if expr.name not in table:
            raise RealizationError(f"unknown symbol {expr.name!r} in a filter coefficient")
        return table[expr.name]
    args = [sympy_to_sx(a, table) for a in expr.args]
    if expr.is_Add:
        out = args[0]
        for a in args[1:]:
            out = out + a
        return out
    if expr.is_Mul:
        out = args[0]
        for a in args[1:]:
            out = out * a
        return out
    if expr.is_Pow and expr.exp.is_Integer:
        n = int(expr.exp)
        base = args[0]
        return ca.power(base, n) if n >= 0 else 1 / ca.power(base, -n)
    raise RealizationError(f"cannot convert {expr} to CasADi: not a rational expression")


def _bind(model, params: Mapping[str, float] | None, defaults: Mapping[str, float]) -> dict[str, float]:
    try:
        values, missing = model.parameter_values(params, defaults)
    except ModelError as exc:
        raise RealizationError(str(exc)) from None
    if missing:
        raise RealizationError(f"unbound parameters {missing}: give their values (params= in Python, value = in the "
                               "model file's [parameters])")
    return values


def _evaluate(mats, model, values: Mapping[str, float]) -> tuple[np.ndarray, ...]:
    sub = {p: sp.Rational(repr(float(values[p.name]))) for p in model.parameters}
    out = []
    for M in mats:
        arr = np.zeros(M.shape)
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                v = sp.sympify(M[i, j]).subs(sub)
                if not v.is_finite:
                    raise RealizationError(f"a filter coefficient is undefined at the parameter values {dict(values)}")
                arr[i, j] = float(v)
                if not math.isfinite(arr[i, j]):
                    raise RealizationError(f"a filter coefficient overflows double precision at the parameter values "
                                           f"{dict(values)}: rescale the model's units or its parameters")
        out.append(arr)
    return tuple(out)


def _exact_rows(design: ResidualDesign, values: Mapping[str, float] | None, dom=QQ) -> list[list[tuple[sp.Poly, sp.Poly]]]:
    """Each entry of Q as exact (numerator, monic denominator) Polys in s over *dom*.

    With *values*, the parameters are substituted (``dom = QQ``); without, *dom* is ``QQ(params)``.
    """
    s = design.algebra.s
    sub = {} if values is None else {p: sp.Rational(repr(float(values[p.name]))) for p in design.model.parameters}
    rows = []
    for row in design.Q_rows:
        out = []
        for q in row:
            if not q:
                out.append((sp.Poly(0, s, domain=dom), sp.Poly(1, s, domain=dom)))
                continue
            num = sp.Poly(q.numer.as_expr().subs(sub), s, domain=dom)
            den = sp.Poly(q.denom.as_expr().subs(sub), s, domain=dom)
            if den.is_zero:
                raise RealizationError(f"an entry of Q has a zero denominator for the parameter values {dict(values)}")
            g = num.gcd(den)
            num, den = num.quo(g), den.quo(g)
            if den.degree() < num.degree():
                raise RealizationError(f"an entry of Q becomes improper for the parameter values {dict(values)}")
            lc = den.LC()
            out.append((num.quo_ground(lc), den.quo_ground(lc)))
        rows.append(out)
    return rows


def _dm(rows: list[list], shape: tuple[int, int], dom=QQ) -> DomainMatrix:
    return DomainMatrix([[dom.convert(v) for v in r] for r in rows], shape, dom)


def continuous_realization(rows: list[list[tuple[sp.Poly, sp.Poly]]], dom=QQ) -> tuple[DomainMatrix, ...]:
    """Exact column-wise controllable-form realization (not minimal) of a rational matrix over *dom*.

    Parameters
    ----------
    rows : list of lists of (sympy.Poly, sympy.Poly)
        The rational matrix, row by row: each entry a proper ``(num, den)`` pair of polynomials in ``s``.
    dom : sympy domain, default QQ
        The field of the coefficients (``QQ``, or a fraction field of the parameters).

    Returns
    -------
    tuple of DomainMatrix
        ``(A, B, C, D)``, one controllable block per column.

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s")
    >>> A, B, C, D = continuous_realization([[(sp.Poly(2, s, domain="QQ"), sp.Poly(s + 3, s, domain="QQ"))]])
    >>> A.to_Matrix(), C.to_Matrix()
    (Matrix([[-3]]), Matrix([[2]]))
    """
    nr, nz = len(rows), len(rows[0])
    blocks = []
    QQ = dom  # noqa: N806 - the field the realization lives in
    D = [[QQ(0)] * nz for _ in range(nr)]
    for j in range(nz):
        common = rows[0][j][1]
        for i in range(1, nr):
            common = common.lcm(rows[i][j][1])
        common = common.monic()
        c = [QQ.convert(x) for x in common.all_coeffs()]  # highest power first, c[0] = 1
        n = len(c) - 1
        Cj = [[QQ(0)] * n for _ in range(nr)]
        for i in range(nr):
            num, den = rows[i][j]
            full = (num * common.quo(den)).all_coeffs()
            full = [QQ(0)] * (n + 1 - len(full)) + [QQ.convert(x) for x in full]
            D[i][j] = full[0]
            for k in range(n):
                Cj[i][k] = full[k + 1] - full[0] * c[k + 1]
        blocks.append((n, c, Cj))
    n = sum(b[0] for b in blocks)
    A = [[QQ(0)] * n for _ in range(n)]
    B = [[QQ(0)] * nz for _ in range(n)]
    C = [[QQ(0)] * n for _ in range(nr)]
    off = 0
    for j, (nj, c, Cj) in enumerate(blocks):
        for k in range(nj):
            A[off][off + k] = -c[k + 1]
            if k:
                A[off + k][off + k - 1] = QQ(1)
            for i in range(nr):
                C[i][off + k] = Cj[i][k]
        if nj:
            B[off][j] = QQ(1)
        off += nj
    return _dm(A, (n, n), dom), _dm(B, (n, nz), dom), _dm(C, (nr, n), dom), _dm(D, (nr, nz), dom)


def _row_basis(M: DomainMatrix) -> DomainMatrix:
    rref, pivots = M.rref()
    return rref[: len(pivots), :] if pivots else DomainMatrix.zeros((0, M.shape[1]), M.domain)


def _observable_part(A: DomainMatrix, B: DomainMatrix, C: DomainMatrix):
    """Exact observable quotient: R spans the row space of the observability matrix, A_r = R A R^+."""
    n = A.shape[0]
    if n == 0:
        return A, B, C
    # the row space of [C; C A; C A^2; ...]: the smallest space V with C in it and V A in V, grown V <- V + V A
    # until its rank stops growing (a few steps, not n blocks of C A^k: the same reduced echelon basis R)
    R = _row_basis(C)
    for _ in range(n):
        if R.shape[0] in (0, n):
            break
        grown = _row_basis(R.vstack(R * A))
        if grown.shape[0] == R.shape[0]:
            break
        R = grown
    r = R.shape[0]
    if r == n:
        return A, B, C
    if r == 0:
        K = A.domain
        return DomainMatrix.zeros((0, 0), K), DomainMatrix.zeros((0, B.shape[1]), K), DomainMatrix.zeros((C.shape[0], 0), K)
    Rp = R.transpose() * (R * R.transpose()).inv()
    return R * A * Rp, R * B, C * Rp


def minimal_realization(A: DomainMatrix, B: DomainMatrix, C: DomainMatrix, D: DomainMatrix):
    """Exact minimal realization over QQ: observable quotient, then controllable part (by duality).

    Parameters
    ----------
    A, B, C, D : DomainMatrix
        A continuous-time realization (e.g. from :func:`continuous_realization`), exact over one field.

    Returns
    -------
    tuple of DomainMatrix
        The minimal ``(A, B, C, D)`` (``D`` unchanged).

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s")
    >>> one = (sp.Poly(1, s, domain="QQ"), sp.Poly(s + 1, s, domain="QQ"))
    >>> A, B, C, D = minimal_realization(*continuous_realization([[one, one]]))
    >>> A.shape                       # two columns with the same pole: one state
    (1, 1)
    """
    A, B, C = _observable_part(A, B, C)
    At, Ct, Bt = _observable_part(A.transpose(), C.transpose(), B.transpose())
    return At.transpose(), Bt.transpose(), Ct.transpose(), D


def _tustin_exact(A, B, C, D, Ts: sp.Rational):
    """scipy's bilinear formulas (alpha = 1/2) in exact rational arithmetic."""
    n = A.shape[0]
    K = A.domain
    I = DomainMatrix.eye(n, K)
    h = K.convert(Ts) / 2
    ima_inv = (I - A * h).inv()
    Ad = ima_inv * (I + A * h)
    Bd = ima_inv * B * K.convert(Ts)
    Cd = C * ima_inv
    Dd = D + C * Bd * (K.one / 2)
    return Ad, Bd, Cd, Dd


#: a realization is balanced when the similarity that balances it has a condition number above this: its states are
#: then amplified and read back at scales far apart (single precision, and double on slow plants, lose the difference)
BALANCE_CONDITION = 1e3
#: a filter pole within this relative distance of an uncancelled zero of its own entry is reported by name
NEAR_CANCELLATION = 1e-6


def _pow2_scaling(Ac: np.ndarray, Bc: np.ndarray, Cc: np.ndarray) -> np.ndarray:
    """Diagonal powers of two that bring each state's input gain and output weight to the same size (exact in
    binary floating point)."""
    b = np.max(np.abs(Bc), axis=1) if Bc.size else np.ones(Ac.shape[0])
    c = np.max(np.abs(Cc), axis=0) if Cc.size else np.ones(Ac.shape[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where((b > 0) & (c > 0), np.round(0.5 * np.log2(np.where(b > 0, b, 1.0) / np.where(c > 0, c, 1.0))),
                     0.0)
    return np.diag(2.0 ** e)


def _gramian_balancing(Ac: np.ndarray, Bc: np.ndarray, Cc: np.ndarray) -> np.ndarray | None:
    """The square-root balancing similarity ``T`` (``x = T x_b``: equal, diagonal Gramians), None where the
    Gramians are not positive definite in double precision."""
    from scipy.linalg import LinAlgError, cholesky, solve_continuous_lyapunov, svd

    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")         # scipy's notes on nearly singular Lyapunov equations
            Wc = solve_continuous_lyapunov(Ac, -Bc @ Bc.T)
            Wo = solve_continuous_lyapunov(Ac.T, -Cc.T @ Cc)
            Lc = cholesky((Wc + Wc.T) / 2, lower=True)
            Lo = cholesky((Wo + Wo.T) / 2, lower=True)
            U, S, Vt = svd(Lo.T @ Lc)
            if not np.all(S > 0):
                return None
            T = Lc @ Vt.T @ np.diag(S ** -0.5)
    except (LinAlgError, ValueError):
        return None
    return T if np.all(np.isfinite(T)) else None


def balanced_realization(A: DomainMatrix, B: DomainMatrix, C: DomainMatrix, D: DomainMatrix
                         ) -> tuple[tuple[DomainMatrix, ...], np.ndarray | None]:
    """The exact minimal continuous realization in balanced coordinates where its own are ill-conditioned.

    A similarity ``x = T x_b`` leaves the filter's transfer function unchanged.  ``T`` is found in double
    precision (diagonal powers of two that equalize each state's input and output gains, then square-root balancing
    of the Gramians), rounded to a rational matrix and applied exactly, so the realization stays exact and the
    transfer function is the designed one.  Where ``cond(T) <= BALANCE_CONDITION`` the realization is kept as it is
    (the generated code of well-conditioned filters does not change).  Balanced coordinates mix the states: a
    response that is exactly zero (a residual blind to a signal) is then zero only to the rounding of the
    coefficients (about 1e-16 of the residual's other gains).

    Parameters
    ----------
    A, B, C, D : DomainMatrix
        A stable minimal continuous-time realization over QQ.

    Returns
    -------
    ((A, B, C, D), T)
        The realization (balanced or as given) and ``T`` (None where it was kept).

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s")
    >>> row = [(sp.Poly(1, s, domain="QQ"), sp.Poly((90*s + 1)**3, s, domain="QQ"))]   # time constants of 90 s
    >>> (A, B, C, D), T = balanced_realization(*minimal_realization(*continuous_realization([row])))
    >>> T is not None                       # the companion form reads its states back by 1/90^3
    True
    """
    n = A.shape[0]
    if n == 0:
        return (A, B, C, D), None
    try:
        Ac, Bc, Cc = (_to_float(M) for M in (A, B, C))
    except RealizationError:                        # coefficients beyond double precision: refused later
        return (A, B, C, D), None
    with np.errstate(all="ignore"):
        if not (np.all(np.isfinite(Ac)) and np.all(np.isfinite(Bc)) and np.all(np.isfinite(Cc))
                and np.max(np.real(np.linalg.eigvals(Ac))) < 0):
            return (A, B, C, D), None
        S = _pow2_scaling(Ac, Bc, Cc)
        Si = np.diag(1.0 / np.diag(S))
        Tb = _gramian_balancing(Si @ Ac @ S, Si @ Bc, Cc @ S)
        T = S @ Tb if Tb is not None else S
        if not np.all(np.isfinite(T)) or np.linalg.cond(T) <= BALANCE_CONDITION:
            return (A, B, C, D), None
    K = A.domain
    Tq = DomainMatrix([[K.convert(sp.Rational(f"{v:.15g}")) for v in row] for row in T], (n, n), K)
    try:
        Ti = Tq.inv()
    except Exception:                               # pragma: no cover - a rounded T that is singular
        return (A, B, C, D), None
    return (Ti * A * Tq, Ti * B, C * Tq, D), T


def near_cancellations(design: ResidualDesign, params: Mapping[str, float] | None = None,
                       rel: float = NEAR_CANCELLATION) -> list[tuple[str, str, complex, complex, float]]:
    """The filter poles that nearly cancel a zero of their own entry of ``Q`` (uncancelled: the exact entries are in
    lowest terms), at the parameter values *params* (default nominal).

    Parameters
    ----------
    design : ResidualDesign
        The design.
    params : mapping, optional
        Parameter values (default: the model's nominal values).
    rel : float
        The relative distance ``|pole - zero| / |pole|`` at or below which a pair is reported (default 1e-6).

    Returns
    -------
    list of (residual, signal, pole, zero, distance)
        The pairs, closest first.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_strings([["1/(90*s + 1)"], ["2/(90*s + 1)"]])
    >>> d = design_structured_residuals(m, poles=[-0.0111])
    >>> sorted({r for r, *_ in near_cancellations(d, rel=1e-2)})
    ['r1', 'r2']
    """
    check_design(design, error=RealizationError)
    if isinstance(rel, bool) or not isinstance(rel, (int, float)) or not (0 < rel < 1):
        raise RealizationError(f"rel must be a number in (0, 1), got {rel!r}")
    values = _bind(design.model, params, design.model.nominal)
    return _near_cancellations(design, _exact_rows(design, values), rel)


def _near_cancellations(design: ResidualDesign, rows: list, rel: float) -> list[tuple[str, str, complex, complex, float]]:
    """:func:`near_cancellations` on the exact entries *rows* (``_exact_rows``) already at hand."""
    z = (*design.model.outputs, *design.model.inputs)
    out = []
    for name, row in zip(design.residuals, rows):
        for sig, (num, den) in zip(z, row):
            if den.degree() < 1 or num.degree() < 1:
                continue
            with np.errstate(all="ignore"):
                dc, nc = [float(c) for c in den.all_coeffs()], [float(c) for c in num.all_coeffs()]
                if not (np.all(np.isfinite(dc)) and np.all(np.isfinite(nc))):
                    continue
                poles, zeros = np.roots(dc), np.roots(nc)
            for p in poles:
                dist = float(np.min(np.abs(zeros - p))) / max(abs(p), 1e-300)
                if dist <= rel:
                    zz = zeros[int(np.argmin(np.abs(zeros - p)))]
                    out.append((name, sig, complex(p), complex(zz), dist))
    return sorted(out, key=lambda c: c[4])


def _fractions(M: DomainMatrix) -> list[list]:
    from fractions import Fraction

    return [[Fraction(int(v.numerator), int(v.denominator)) for v in row] for row in M.to_list()]


def _to_float(M: DomainMatrix) -> np.ndarray:
    rows, cols = M.shape
    out = np.zeros((rows, cols))
    for i, row in enumerate(M.to_list()):
        for j, v in enumerate(row):
            if not v:
                continue
            try:
                out[i, j] = float(v.numerator) / float(v.denominator)
            except OverflowError:            # numerator or denominator beyond 1e308: divide exactly, then round
                try:
                    out[i, j] = int(v.numerator) / int(v.denominator)
                except OverflowError:
                    e = len(str(abs(int(v.numerator)))) - len(str(int(v.denominator)))
                    raise RealizationError(f"a filter coefficient (about 1e{e}) overflows double precision at these "
                                           "parameter values: rescale the model's units or its parameters") from None
    return out


#: smallest |pole| * Ts accepted: below it the discrete filter's poles round to z = 1 and its input gains to
#: nothing, so the residuals would stop responding
MIN_POLE_TS = 1e-9


def _check_sampling(Ac: np.ndarray, Ts: float) -> None:
    if not Ac.size:
        return
    slow = float(np.min(np.abs(np.linalg.eigvals(Ac))))
    if slow * Ts < MIN_POLE_TS:
        raise RealizationError(f"Ts = {Ts:g} s is too small for the filter's slowest pole ({slow:.3g} rad/s): "
                               f"|pole| * Ts = {slow * Ts:.3g} < {MIN_POLE_TS:g}, the discrete coefficients would lose "
                               f"all precision; use Ts >= {MIN_POLE_TS / slow:.3g} s")


#: largest column-wise realization (the sum of the degrees of each input's common denominator, the McMillan degree's
#: upper bound) that is reduced exactly: the exact reduction's cost grows like the sixth power of the states (2-core
#: machine, ``[1/(s+1)^n; 1/(s+2)]``: 30 states 2 s, 42 states 14 s, 48 states 32 s, 96 states hours)
MAX_REALIZATION_STATES = 40
#: from this many states on, a line on stderr says how long the reduction may take (in a terminal, or when asked)
_NOTE_STATES = 24


def _reduction_seconds(n: int) -> float:
    """The worst time measured for the exact reduction of *n* states (2-core machine), for the progress line."""
    return 32.0 * (n / 48) ** 6


def _check_states(full: tuple, progress: bool | None) -> None:
    n = full[0].shape[0]
    if n > MAX_REALIZATION_STATES:
        raise RealizationError(
            f"the residual filters need a realization of {n} states before reduction: at most "
            f"{MAX_REALIZATION_STATES} are reduced exactly (realize.MAX_REALIZATION_STATES), because the exact "
            f"reduction's time grows like the sixth power of the states (48 states take about 30 s, {n} about "
            f"{_reduction_seconds(n):.0f} s); lower the plant's order or design fewer residuals")
    if n >= _NOTE_STATES:
        _note(f"realize: reducing {n} states exactly (up to about {_reduction_seconds(n):.0f} s)", show=progress)


def _check_discrete(Ad: np.ndarray, Ac: np.ndarray, Ts: float) -> None:
    """The discrete filter in double precision must be finite and keep its poles inside the unit circle (a pole
    far faster than the sampling, ``|pole| * Ts`` near 1e16, rounds onto ``z = -1`` under Tustin)."""
    if not Ad.size:
        return
    if not np.all(np.isfinite(Ad)):
        raise RealizationError("the discrete filter's coefficients overflow double precision at these parameter "
                               "values: rescale the model's units or its parameters")
    if not schur_stable(Ad):
        fast = float(np.max(np.abs(np.linalg.eigvals(Ac))))
        raise RealizationError(f"Ts = {Ts:g} s is too long for the filter's fastest pole ({fast:.3g} rad/s): "
                               f"|pole| * Ts = {fast * Ts:.3g}, the discrete pole rounds onto the unit circle; use a "
                               "shorter Ts or slower filter poles")


def _refuse_conditions(design: ResidualDesign, values: Mapping[str, Any], where: str) -> None:
    """Refuse values at which the symbolic design does not hold as its signature says (its conditions)."""
    try:
        bad = design.conditions_at({k: float(v) for k, v in values.items()})
    except (TypeError, ValueError):
        return                               # values that are not numbers: _bind says so
    if bad:
        raise RealizationError(f"the design of {design.model.name!r} does not hold at {where}: "
                               + "; ".join(c.sentence() for c in bad)
                               + "; design the model with these values substituted (model.substitute) instead")


def realize(design: ResidualDesign, params: Mapping[str, float] | None = None, Ts: float | None = None,
            method: str = "tustin", progress: bool | None = None) -> DiscreteResidualFilter:
    """Minimal joint discrete-time realization of all residual filters of *design*.

    Parameters
    ----------
    design : ResidualDesign
        The design whose residual filters are realized.
    params : mapping, optional
        Values of the model parameters (missing ones fall back to the model's nominal values): they are
        baked into the filter.  ``None`` keeps every parameter symbolic: the filter's coefficients are then
        rational functions of the parameters, evaluated at runtime by the generated code (Tustin only), so a
        re-identified plant needs no regeneration.
    Ts : float, optional
        Sample time in seconds, > 0.  Default: the model file's ``[runtime] Ts``, else its ``[codegen] Ts``; a model
        without either needs it (there is no sample time that fits every plant).
    method : {"tustin", "zoh"}
        The discretization (default ``"tustin"``; runtime parameters need Tustin).
    progress : bool or None
        A line on stderr before a long exact reduction (24 states or more) with an estimate of its time: ``None`` in
        a terminal or a notebook, ``True`` always, ``False`` never.

    Returns
    -------
    DiscreteResidualFilter

    Raises
    ------
    RealizationError
        Unbound parameters, non-finite values, ``Ts <= 0``, unknown method, an unstable filter; a realization of
        more than ``MAX_REALIZATION_STATES`` states before reduction (refused before it is reduced).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> d = design_structured_residuals(m, normalize="paper")
    >>> realize(d, params=m.nominal, Ts=0.001, method="zoh").nx
    2
    >>> realize(d, Ts=0.001).runtime_parameters     # params=None: symbolic, evaluated at run time
    ('K1', 'K2', 'T1', 'T2')
    """
    check_design(design, error=RealizationError)
    if Ts is None:
        Ts = design.model.sample_time
        if Ts is None:
            raise RealizationError(f"model {design.model.name!r} has no sample time: give Ts= (seconds), or [runtime] "
                                   "Ts in the model file")
    check_sample_time(Ts, error=RealizationError)
    if method not in METHODS:
        raise RealizationError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    if progress is not None and not isinstance(progress, bool):
        raise RealizationError(f"progress must be True, False or None, got {progress!r}")
    design.check()                           # a design changed or loaded since it was made is refused here
    model = design.model
    if params is None and model.parameters:
        _refuse_conditions(design, model.nominal, "the nominal values (the generated code's defaults)")
        return _realize_symbolic(design, float(Ts), method, progress)
    values = _bind(model, params, model.nominal)
    _refuse_conditions(design, values, "these parameter values")
    rows = _exact_rows(design, values)
    full = continuous_realization(rows)
    _check_states(full, progress)
    exact = minimal_realization(*full)
    Ac, Bc, Cc, Dc = (_to_float(M) for M in exact)
    if Ac.size and np.max(np.real(np.linalg.eigvals(Ac))) >= 0:
        raise RealizationError("the residual filter is not stable for these parameter values "
                               f"(continuous poles {np.linalg.eigvals(Ac)})")
    _check_sampling(Ac, Ts)
    close = _near_cancellations(design, rows, NEAR_CANCELLATION)
    if close:
        r, sig, p, zz, dist = close[0]
        warnings.warn(f"residual {r}: its filter pole s = {_fmt_root(p)} is within {dist:.1e} (relative) of the zero "
                      f"s = {_fmt_root(zz)} of its {sig} entry, which it does not cancel: the realization nearly "
                      "cancels them and loses precision; choose poles that are the plant's exact values or farther "
                      "from them (poles=...)", NumericsWarning, stacklevel=2)
    exact, T = balanced_realization(*exact)
    if T is not None:
        Ac, Bc, Cc, Dc = (_to_float(M) for M in exact)
    disc_exact = None
    if Ac.size and method == "tustin":
        disc = _tustin_exact(*exact, sp.Rational(repr(float(Ts))))
        Ad, Bd, Cd, Dd = (_to_float(M) for M in disc)
        disc_exact = tuple(_fractions(M) for M in disc)
    elif Ac.size:
        Ad, Bd, Cd, Dd, _ = cont2discrete((Ac, Bc, Cc, Dc), Ts, method=METHODS[method])
    else:
        Ad, Bd, Cd, Dd = Ac, Bc.reshape(0, Dc.shape[1]), Cc.reshape(Dc.shape[0], 0), Dc
    _check_discrete(np.asarray(Ad), Ac, Ts)
    z = (*model.outputs, *model.inputs)
    return DiscreteResidualFilter(np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd), float(Ts), method,
                                  z, design.residuals, values, (Ac, Bc, Cc, Dc), design, exact=disc_exact, balancing=T)


def _fmt_root(p: complex) -> str:
    return f"{p.real:.6g}" if abs(p.imag) <= 1e-12 * max(abs(p), 1e-300) else f"{p.real:.6g} {p.imag:+.6g}j"


#: largest non-minimal realization that runtime-parameter realization reduces exactly over QQ(params); above it the
#: column-wise realization is kept (same transfer function and poles, a few more states)
SYMBOLIC_REDUCTION_MAX_STATES = 6


def _generic_point(model) -> dict[str, float]:
    """Nominal values where given, else fixed 'random' rationals (positive for positive parameters)."""
    out = {}
    for k, p in enumerate(model.parameters):
        out[p.name] = model.nominal.get(p.name, (1.0 + 0.37 * (k + 1)) * (1 if p.is_positive else -1) ** k)
    return out


def _no_new_divisions(full, reduced, K, model) -> bool:
    """True when every denominator of the *reduced* realization's entries (elements of ``K = QQ(params)``) divides
    a power of the product of the *full* realization's denominators (the leading coefficients of Q's denominators,
    which the model requires non-zero), up to factors that cannot vanish: polynomials with coefficients of one sign
    in parameters declared positive (``J*R + b``)."""
    positive = {K.symbols.index(p) for p in model.parameters if p.is_positive}
    allowed = K.one.denom
    for M in full:
        for row in M.to_list():
            for v in row:
                allowed = allowed.lcm(v.denom)

    def harmless(d) -> bool:
        while not d.is_ground:
            g = d.gcd(allowed)
            if g.is_ground:
                break
            d = d.exquo(g)
        if d.is_ground:
            return True
        signs = {c > 0 for c in d.coeffs()}
        used = {k for monom in d.monoms() for k, e in enumerate(monom) if e}
        return len(signs) == 1 and used <= positive
    return all(harmless(v.denom) for M in reduced for row in M.to_list() for v in row)


def _realize_symbolic(design: ResidualDesign, Ts: float, method: str, progress: bool | None = None
                      ) -> DiscreteResidualFilter:
    """Generic minimal realization over QQ(params) and exact Tustin, coefficients left symbolic."""
    model = design.model
    if method != "tustin":
        raise RealizationError(f"method {method!r} needs numeric parameters (the matrix exponential is not rational): "
                               "give params, or use method='tustin' for runtime parameters")
    K = QQ.frac_field(*model.parameters)
    full = continuous_realization(_exact_rows(design, None, K), K)
    _check_states(full, progress)
    n_full = full[0].shape[0]
    # the McMillan degree, from an exact realization at a (generic) rational point: cheap over QQ
    n_min = minimal_realization(*continuous_realization(_exact_rows(design, _generic_point(model))))[0].shape[0]
    if n_full == n_min:
        exact = full
    elif n_full <= SYMBOLIC_REDUCTION_MAX_STATES:
        exact = minimal_realization(*full)
        if not _no_new_divisions(full, exact, K, model):
            # the reduction divides by a parameter-dependent quantity that can vanish for valid parameter values
            # (its pivots): the coefficients would be undefined there and lose their digits near it, so keep the
            # column-wise realization, which divides only by the leading coefficients of Q's denominators
            exact = full
    else:
        # the exact reduction over QQ(params) swells beyond practical sizes: keep the column-wise realization, which
        # has the same transfer function and only the filter's own (stable) poles, with n_full - n_min extra states
        exact = full
    disc = _tustin_exact(*exact, sp.Rational(repr(Ts))) if exact[0].shape[0] else exact
    to_sym = [sp.Matrix(M.shape[0], M.shape[1], [K.to_sympy(v) for row in M.to_list() for v in row]) for M in disc]
    cont = [sp.Matrix(M.shape[0], M.shape[1], [K.to_sympy(v) for row in M.to_list() for v in row]) for M in exact]
    names = tuple(p.name for p in model.parameters)
    values = dict(model.nominal)
    if all(n in values for n in names):
        Ad, Bd, Cd, Dd = _evaluate(to_sym, model, values)
        Ac, Bc, Cc, Dc = _evaluate(cont, model, values)
        if Ac.size and np.max(np.real(np.linalg.eigvals(Ac))) >= 0:
            raise RealizationError("the residual filter is not stable at the nominal parameter values")
        _check_sampling(Ac, Ts)
    else:
        Ad, Bd, Cd, Dd = (np.full(M.shape, np.nan) for M in to_sym)
        Ac, Bc, Cc, Dc = (np.full(M.shape, np.nan) for M in cont)
    z = (*model.outputs, *model.inputs)
    return DiscreteResidualFilter(Ad, Bd, Cd, Dd, Ts, method, z, design.residuals, values, (Ac, Bc, Cc, Dc),
                                  design, runtime_parameters=names, symbolic=tuple(to_sym))
