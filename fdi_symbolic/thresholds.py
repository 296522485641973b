"""Thresholds that follow from what is known about the plant: sensor noise, a stated false-alarm rate, model error.

The paper's eq. 10 leaves the threshold ``theta_i`` to the engineer.  Here it is computed:

* **Noise part.**  Each sensor's noise is taken as white, Gaussian, independent of the others, with standard
  deviation ``sigma_j`` (declared in the model file's ``[signals.NAME] noise`` or estimated from a fault-free
  commissioning record by :func:`estimate_noise`).  Through the realized filter the residual noise is Gaussian with
  ``std(r_i) = sqrt(sum_j sigma_j^2 ||H_ij||_2^2)``, the exact H2 norms of the discrete filter from ``y_j`` to ``r_i``
  (:func:`noise_gains`, from the discrete Lyapunov equation).  The residuals are correlated in time, so no
  independence between samples is assumed: with ``p`` the probability that one sample of one residual exceeds its
  threshold, the expected number of samples per hour with any exceedance is at most ``3600 / Ts * nr * p``
  (linearity of expectation and the union bound, valid for any correlation), and every alarm onset is such a sample.
  :func:`noise_thresholds` chooses ``p`` so that this bound equals the stated false-alarm rate: the actual rate is
  lower (correlated samples cluster their exceedances into fewer onsets).
* **Model-error part** at an operating point (constant inputs): :func:`model_error_bound` bounds the steady-state
  residual of every plant in the declared parameter box.
* :func:`minimal_detectable_faults` turns thresholds into the smallest step fault that crosses them for certain at
  steady state.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> noise_thresholds(f, {"y1": 0.21, "y2": 0.2}, false_alarms_per_hour=0.1).round(2)
array([  1.15,   1.21, 134.63])
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import sympy as sp

from .design import ResidualDesign
from .errors import DesignError, SimulationError
from .realize import DiscreteResidualFilter

__all__ = ["noise_gains", "residual_noise_std", "noise_thresholds", "estimate_noise", "model_error_bound",
           "minimal_detectable_faults", "GRID_POINTS"]

#: points per parameter of the grid that model_error_bound adds to the vertices of the parameter box
GRID_POINTS = 5
_MAX_GRID = 20_000


def _check_filter(filt: Any) -> DiscreteResidualFilter:
    if not isinstance(filt, DiscreteResidualFilter):
        raise SimulationError(f"expected a DiscreteResidualFilter, got {type(filt).__name__}")
    if not filt.numeric:
        raise SimulationError("the filter has runtime parameters without values: pass filter.at(params)")
    return filt


def _outputs(filt: DiscreteResidualFilter) -> list[str]:
    model = getattr(filt.design, "model", None)
    return list(model.outputs) if model is not None else list(filt.inputs)


def noise_gains(filt: DiscreteResidualFilter) -> np.ndarray:
    """``nr x ny``: the H2 norm of the discrete filter from each measured output ``y_j`` to each residual ``r_i``.

    For white noise of unit variance on ``y_j`` alone, ``std(r_i)`` is this gain.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> noise_gains(f).round(2)      # r1 = y2 - G2 u, r2 = y1 - G1 u, r3 = K2 y1/(T2 s+1) - K1 y2/(T1 s+1)
    array([[ 0.  ,  1.  ],
           [ 1.  ,  0.  ],
           [80.83, 80.83]])
    """
    from scipy.linalg import solve_discrete_lyapunov

    filt = _check_filter(filt)
    ny = len(_outputs(filt))
    A, B, C, D = filt.A, filt.B, filt.C, filt.D
    out = np.zeros((filt.nr, ny))
    for j in range(ny):
        b = B[:, j:j + 1]
        P = solve_discrete_lyapunov(A, b @ b.T) if filt.nx else np.zeros((0, 0))
        out[:, j] = np.sqrt(np.maximum(np.einsum("ik,kl,il->i", C, P, C) + D[:, j] ** 2, 0.0))
    return out


def _named_vector(values: Any, names: list[str], what: str, kind: str, error: type[Exception],
                  default: float | None = None) -> np.ndarray:
    """Finite floats, one per name, from a mapping (missing names take *default*) or a sequence in *names* order."""
    if isinstance(values, Mapping):
        unknown = set(values) - set(names)
        if unknown:
            raise error(f"{what} given for unknown {kind} {sorted(unknown)}; the {kind} are {names}")
        missing = [n for n in names if n not in values]
        if missing and default is None:
            raise error(f"no {what} for {kind} {missing}: give one for each")
        vals = [values.get(n, default) for n in names]
    else:
        vals = list(np.atleast_1d(values)) if not isinstance(values, (str, bytes)) else [values]
        if len(vals) != len(names):
            raise error(f"{len(vals)} values of {what} for {len(names)} {kind} {names}")
    try:
        out = np.array([float(v) for v in vals])
    except (TypeError, ValueError):
        raise error(f"{what} must be numbers, got {vals!r}") from None
    if not np.all(np.isfinite(out)):
        raise error(f"{what} must be finite, got {out.tolist()}")
    return out


def _sigma_vector(filt: DiscreteResidualFilter, sigma: Any) -> np.ndarray:
    out = _named_vector(sigma, _outputs(filt), "noise level", "outputs", SimulationError)
    if np.any(out < 0):
        raise SimulationError(f"noise levels must be >= 0, got {out.tolist()}")
    return out


def residual_noise_std(filt: DiscreteResidualFilter, sigma: Any) -> np.ndarray:
    """``std(r_i)`` for independent white sensor noise of standard deviations *sigma* (mapping or sequence).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> residual_noise_std(f, [0.0, 0.2]).round(2)
    array([ 0.2 ,  0.  , 16.17])
    """
    g = noise_gains(filt)
    s = _sigma_vector(filt, sigma)
    return np.sqrt((g ** 2) @ (s ** 2))


def noise_thresholds(filt: DiscreteResidualFilter, sigma: Any, false_alarms_per_hour: float) -> np.ndarray:
    """Thresholds whose expected false-alarm onsets per hour are at most *false_alarms_per_hour* (see the module).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> th = noise_thresholds(f, {"y1": 0.21, "y2": 0.2}, false_alarms_per_hour=1.0)
    >>> bool(th[0] > 5 * 0.2)                  # about 5.3 sigma at 1 kHz and three residuals
    True
    """
    from scipy.stats import norm

    filt = _check_filter(filt)
    lam = false_alarms_per_hour
    if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not (math.isfinite(lam) and lam > 0):
        raise SimulationError(f"false_alarms_per_hour must be a positive number, got {lam!r}")
    std = residual_noise_std(filt, sigma)
    samples_per_hour = 3600.0 / filt.Ts
    p = min(lam / (samples_per_hour * filt.nr), 1.0)
    z = float(norm.isf(p / 2.0))
    return np.maximum(std * z, np.finfo(float).tiny)   # no absolute floor: residuals have any scale


def estimate_noise(Y: Any, names: Sequence[str] | None = None) -> dict[str, float] | np.ndarray:
    """Robust sensor-noise standard deviations from a fault-free record ``Y`` (N x ny, one column per sensor).

    Uses the median absolute deviation of the second differences: for white noise of standard deviation sigma on
    a signal that changes slowly over three samples, ``y[k+1] - 2 y[k] + y[k-1]`` has standard deviation
    ``sqrt(6) sigma``; steps and ramps of the signal cancel or show up as a few outliers, which the median ignores.
    Returns a dict when *names* are given.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(20000) * 1e-3
    >>> Y = np.column_stack([30 + 10 * (t > 5) + 0.2 * rng.standard_normal(t.size), 3 * t])
    >>> round(estimate_noise(Y, ["y2", "ramp"])["y2"], 2)
    0.2
    """
    try:
        A = np.asarray(Y, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError("Y must be an array of numbers (N x sensors)") from None
    if A.ndim == 1:
        A = A[:, None]
    if A.ndim != 2 or A.shape[0] < 10:
        raise SimulationError(f"Y must be an N x sensors array with N >= 10, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise SimulationError("Y holds NaN or inf: cut the gaps out of the commissioning record first")
    d2 = A[2:] - 2 * A[1:-1] + A[:-2]
    med = np.median(d2, axis=0)
    sigma = np.median(np.abs(d2 - med), axis=0) / (0.6744897501960817 * math.sqrt(6.0))
    if names is None:
        return sigma
    names = list(names)
    if len(names) != A.shape[1]:
        raise SimulationError(f"{len(names)} names for {A.shape[1]} columns")
    return {n: float(v) for n, v in zip(names, sigma)}


def _check_design(design: Any) -> ResidualDesign:
    if not isinstance(design, ResidualDesign):
        raise DesignError(f"design must be a ResidualDesign, got {type(design).__name__}")
    return design


def _operating_point(design: ResidualDesign, u: Any) -> np.ndarray:
    return _named_vector(u, list(design.model.inputs), "operating-point inputs", "inputs", DesignError, default=0.0)


def model_error_bound(design: ResidualDesign, u: Any, params: Mapping[str, float] | None = None) -> np.ndarray:
    """Largest steady-state ``|r_i|`` of a fault-free plant in the declared parameter box, at constant inputs *u*.

    The steady-state residual is ``W(theta0, 0) [G(theta, 0) - G(theta0, 0)] u``, a rational function of the
    parameters (exact, from the symbolic design).  Its maximum over the box ``model.parameter_bounds`` is taken over
    every vertex and a grid of ``GRID_POINTS`` per parameter (at most 20000 points).  This is the exact maximum
    when the function is monotone in each parameter over the box (gains and time constants of first-order
    channels, products and quotients of positive parameters); for other shapes it is the grid's maximum.  Only the
    static gain matters at steady state: time constants drop out, transients are not bounded here.  Plus the
    effect of the declared input offsets, ``|W(theta0, 0) G(theta0, 0)| offsets``.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> m.declare_uncertainty(parameters={"K1": 0.1, "K2": 0.1})
    >>> [round(float(v), 1) for v in model_error_bound(design_structured_residuals(m, normalize="paper"), [0.01])]
    [3.2, 3.2, 20604.3]
    """
    from .uncertainty import model_error_response

    design = _check_design(design)
    model = design.model
    u0 = _operating_point(design, u)
    s = model.s
    resp = model_error_response(design, params).subs(s, 0)
    bounds = dict(model.parameter_bounds)
    syms = [model.parameter(k) for k in sorted(bounds)]
    free = {x for e in resp for x in e.free_symbols}
    syms = [p for p in syms if p in free]
    nominal = {model.parameter(k): v for k, v in model.nominal.items()}
    rest = {p: v for p, v in nominal.items() if p not in syms}
    static = resp.subs(rest) * sp.Matrix(u0.tolist())
    out = np.zeros(design.W.shape[0])
    if syms:
        n = GRID_POINTS if GRID_POINTS ** len(syms) <= _MAX_GRID else max(2, int(_MAX_GRID ** (1 / len(syms))))
        axes = [np.unique(np.concatenate([np.linspace(*bounds[p.name], n), bounds[p.name]])) for p in syms]
        f = sp.lambdify(syms, list(static), "numpy")
        for point in itertools.product(*axes):
            vals = np.abs(np.array(f(*point), dtype=float).reshape(-1))
            out = np.maximum(out, vals)
    offsets = np.array([model.input_offsets.get(n, 0.0) for n in model.inputs])
    if np.any(offsets):
        Q0 = sp.Matrix(design.W).subs(nominal) * sp.Matrix(model.G).subs(nominal)
        gain = np.abs(np.array(Q0.subs(s, 0).evalf(), dtype=float))
        out = out + gain @ offsets
    return out


def minimal_detectable_faults(design: ResidualDesign, thresholds: Any,
                              params: Mapping[str, float] | None = None) -> dict[str, dict[str, float]]:
    """``{fault: {residual: size}}``: the smallest constant (step) fault that makes each residual cross its
    threshold for certain at steady state, ``theta_i / |Rf_ij(0)|`` (``inf`` when the residual does not see the
    fault at steady state).  ``"detect"`` is the smallest over the residuals, ``"isolate"`` the size at which every
    residual of the fault's signature fires.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
    >>> t = minimal_detectable_faults(d, [1.0, 1.0, 100.0])
    >>> round(t["f_y2"]["detect"], 3), round(t["f_y2"]["isolate"], 3)     # r3 first, r1 at 1 rpm
    (0.031, 1.0)
    """
    design = _check_design(design)
    th = np.asarray(thresholds, dtype=float).reshape(-1)
    nr = design.W.shape[0]
    if th.size != nr or not np.all(np.isfinite(th)) or np.any(th <= 0):
        raise DesignError(f"thresholds must be {nr} positive finite numbers, got {th.tolist()}")
    model = design.model
    values = dict(model.nominal)
    if params:
        values.update(model.validate_params(params))
    sub = {model.parameter(k): v for k, v in values.items()}
    Rf0 = sp.Matrix(design.Rf).subs(sub).subs(model.s, 0)
    sig = design.signature.matrix
    out: dict[str, dict[str, float]] = {}
    for j, f in enumerate(design.faults):
        row: dict[str, float] = {}
        for i, r in enumerate(design.residuals):
            g = complex(sp.N(Rf0[i, j]))
            row[r] = float(th[i] / abs(g)) if abs(g) > 0 else math.inf
        seen = [row[r] for i, r in enumerate(design.residuals) if sig[i, j]]
        row["detect"] = min(seen) if seen else math.inf
        row["isolate"] = max(seen) if seen else math.inf
        out[f] = row
    return out
