"""Minimal state-space realization and discretization of residual filters.

:func:`realize` turns a :class:`~fdi_symbolic.design.ResidualDesign` into one joint
discrete-time filter ``x[k+1] = A x[k] + B z[k]``, ``r[k] = C x[k] + D z[k]`` on
``z = [y; u]`` producing all residuals at once.  The continuous-time realization is
built column by column (controllable form of each column's common denominator) and
then reduced to a minimal one (its order is the McMillan degree of ``Q(s)``) by
removing the unobservable and uncontrollable subspaces with orthogonal bases (no
powers of ``A``).  Discretization is Tustin (bilinear) or zero-order hold, as in
``scipy.signal.cont2discrete``.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import sympy as sp
from scipy.signal import cont2discrete

from .design import ResidualDesign
from .errors import ModelError, RealizationError

__all__ = ["realize", "DiscreteResidualFilter", "continuous_realization", "minimal_realization"]

METHODS = {"tustin": "bilinear", "zoh": "zoh"}


@dataclass
class DiscreteResidualFilter:
    """A discrete-time residual filter on ``z = [y; u]``.

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        ``x[k+1] = A x[k] + B z[k]``, ``r[k] = C x[k] + D z[k]``.
    Ts : float
        Sample time in seconds.
    method : str
        ``"tustin"`` or ``"zoh"``.
    inputs : tuple of str
        Names of ``z`` (outputs then inputs of the model).
    residuals : tuple of str
    params : dict
        Parameter values used.
    continuous : tuple of numpy.ndarray
        The minimal continuous-time ``(A, B, C, D)`` it was discretized from.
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
        return float(max(abs(np.linalg.eigvals(self.A)))) if self.nx else 0.0

    def simulate(self, Z: Any, x0: Any = None) -> np.ndarray:
        """Residuals of a whole record ``Z`` (N x nz) from state *x0* (default zero)."""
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

    def __repr__(self) -> str:
        return (f"DiscreteResidualFilter(nx={self.nx}, nz={self.nz} {list(self.inputs)}, nr={self.nr} "
                f"{list(self.residuals)}, Ts={self.Ts}, method={self.method!r})")


def _numeric_rows(design: ResidualDesign, values: Mapping[str, float]) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Each entry of Q as (numerator, denominator) float coefficient arrays (highest power first)."""
    alg = design.algebra
    s = alg.s
    sub = {p: sp.Rational(repr(float(values[p.name]))) for p in design.model.parameters}
    rows = []
    for row in design.Q_rows:
        out = []
        for q in row:
            if not q:
                out.append((np.zeros(1), np.ones(1)))
                continue
            num = sp.Poly(q.numer.as_expr().subs(sub), s)
            den = sp.Poly(q.denom.as_expr().subs(sub), s)
            g = sp.gcd(num, den)
            num, den = sp.div(num, g)[0], sp.div(den, g)[0]
            if den.is_zero or den.degree() < num.degree():
                raise RealizationError(f"entry of Q becomes improper or undefined for these parameter values: {values}")
            lc = den.LC()
            out.append((np.array([float(c / lc) for c in num.all_coeffs()]),
                        np.array([float(c / lc) for c in den.all_coeffs()])))
        rows.append(out)
    return rows


def continuous_realization(rows: list[list[tuple[np.ndarray, np.ndarray]]]) -> tuple[np.ndarray, ...]:
    """Column-wise controllable-form realization (not minimal) of a numeric rational matrix."""
    nr, nz = len(rows), len(rows[0])
    blocks_A, blocks_B, blocks_C, D = [], [], [], np.zeros((nr, nz))
    for j in range(nz):
        dens = [rows[i][j][1] for i in range(nr)]
        common = np.array([1.0])
        for d in dens:  # numeric lcm through products of distinct monic factors (exact inputs are cancelled)
            common = _poly_lcm(common, d)
        n = len(common) - 1
        Aj = np.zeros((n, n))
        if n:
            Aj[0, :] = -common[1:]
            Aj[1:, :-1] = np.eye(n - 1)
        Bj = np.zeros((n, 1))
        if n:
            Bj[0, 0] = 1.0
        Cj = np.zeros((nr, n))
        for i in range(nr):
            num, den = rows[i][j]
            full = np.polymul(num, np.polydiv(common, den)[0])  # numerator over the common denominator
            full = np.concatenate([np.zeros(max(0, n + 1 - len(full))), full])[-(n + 1):]
            D[i, j] = full[0]
            Cj[i, :] = full[1:] - full[0] * common[1:]
        blocks_A.append(Aj)
        blocks_B.append(Bj)
        blocks_C.append(Cj)
    A = sla.block_diag(*blocks_A) if any(b.size for b in blocks_A) else np.zeros((0, 0))
    B = sla.block_diag(*blocks_B) if A.size else np.zeros((0, nz))
    if A.size:
        B = B.reshape(A.shape[0], nz)
    C = np.hstack([c for c in blocks_C]) if A.size else np.zeros((nr, 0))
    return A, B, C, D


def _poly_lcm(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """lcm of two monic real polynomials through their roots (grouped with a tolerance)."""
    ra, rb = list(np.roots(a)), list(np.roots(b))
    out = list(ra)
    pool = list(ra)
    for r in rb:
        match = next((k for k, x in enumerate(pool) if abs(x - r) <= tol * max(1.0, abs(r))), None)
        if match is None:
            out.append(r)
        else:
            pool.pop(match)
    return np.real(np.poly(out)) if out else np.array([1.0])


def _orth_null(M: np.ndarray, tol: float) -> np.ndarray:
    if M.size == 0:
        return np.eye(M.shape[1])
    u, sv, vt = np.linalg.svd(M)
    rank = int(np.sum(sv > tol * max(1.0, sv[0] if sv.size else 1.0)))
    return vt[rank:].T


def _unobservable_basis(A: np.ndarray, C: np.ndarray, tol: float) -> np.ndarray:
    n = A.shape[0]
    K = _orth_null(C, tol)
    for _ in range(n):
        if K.shape[1] == 0:
            return K
        P = np.eye(n) - K @ K.T
        inner = _orth_null(P @ A @ K, tol)
        if inner.shape[1] == K.shape[1]:
            return K
        K = np.linalg.qr(K @ inner)[0] if inner.shape[1] else np.zeros((n, 0))
    return K


def _reduce_unobservable(A, B, C, tol):
    n = A.shape[0]
    K = _unobservable_basis(A, C, tol)
    if K.shape[1] == 0:
        return A, B, C
    V = _orth_null(K.T, 1e-12) if K.shape[1] < n else np.zeros((n, 0))
    return V.T @ A @ V, V.T @ B, C @ V


def minimal_realization(A, B, C, D, tol: float = 1e-8):
    """Remove unobservable, then uncontrollable, subspaces (orthogonal bases, no powers of A)."""
    A, B, C = _reduce_unobservable(A, B, C, tol)
    At, Ct, Bt = _reduce_unobservable(A.T, C.T, B.T, tol)
    return At.T, Bt.T, Ct.T, D


def realize(design: ResidualDesign, params: Mapping[str, float] | None = None, Ts: float = 0.001,
            method: str = "tustin") -> DiscreteResidualFilter:
    """Minimal joint discrete-time realization of all residual filters of *design*.

    Parameters
    ----------
    design : ResidualDesign
    params : mapping, optional
        Values of every model parameter (missing ones fall back to the model's nominal values).
    Ts : float
        Sample time, > 0.
    method : {"tustin", "zoh"}

    Returns
    -------
    DiscreteResidualFilter

    Raises
    ------
    RealizationError
        Unbound parameters, non-finite values, ``Ts <= 0``, unknown method, an unstable filter.
    """
    if not isinstance(design, ResidualDesign):
        raise RealizationError(f"design must be a ResidualDesign, got {type(design).__name__}")
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or Ts <= 0:
        raise RealizationError(f"Ts must be a positive finite number of seconds, got {Ts!r}")
    if method not in METHODS:
        raise RealizationError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    model = design.model
    values = dict(model.nominal)
    if params is not None:
        try:
            values.update(model.validate_params(params))
        except ModelError as exc:
            raise RealizationError(str(exc)) from None
    missing = [p.name for p in model.parameters if p.name not in values]
    if missing:
        raise RealizationError(f"unbound parameters {missing}: give their values in params")
    rows = _numeric_rows(design, values)
    Ac, Bc, Cc, Dc = minimal_realization(*continuous_realization(rows))
    if Ac.size and np.max(np.real(np.linalg.eigvals(Ac))) >= 0:
        raise RealizationError("the residual filter is not stable for these parameter values "
                               f"(continuous poles {np.linalg.eigvals(Ac)})")
    if Ac.size:
        Ad, Bd, Cd, Dd, _ = cont2discrete((Ac, Bc, Cc, Dc), Ts, method=METHODS[method])
    else:
        Ad, Bd, Cd, Dd = Ac, Bc.reshape(0, Dc.shape[1]), Cc.reshape(Dc.shape[0], 0), Dc
    z = (*model.outputs, *model.inputs)
    return DiscreteResidualFilter(np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd), float(Ts), method,
                                  z, design.residuals, values, (Ac, Bc, Cc, Dc), design)
