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

from .design import ResidualDesign, _float_tf, _numeric_Rf
from .errors import DesignError, SimulationError
from .intervals import interval_range
from .realize import DiscreteResidualFilter

__all__ = ["noise_gains", "residual_noise_std", "noise_thresholds", "estimate_noise", "model_error_bound",
           "minimal_detectable_faults", "ModelErrorEnvelope", "response_times", "GRID_POINTS"]

#: points per parameter of the grid that the model-error envelope adds to the vertices of the parameter box
GRID_POINTS = 3
#: quasi-random interior points the model-error envelope adds to the vertices and the grid
RANDOM_POINTS = 64
_MAX_GRID = 20_000


#: points per runtime parameter (the ends included) of the grid over its declared range [min, max] on which the
#: noise gains of a filter with runtime parameters are taken at their worst; fewer per parameter when several
#: parameters have ranges, so that the grid holds at most SCHEDULE_GRID_MAX points
SCHEDULE_GRID_POINTS = 9
SCHEDULE_GRID_MAX = 729


def _check_filter(filt: Any) -> DiscreteResidualFilter:
    if not isinstance(filt, DiscreteResidualFilter):
        raise SimulationError(f"expected a DiscreteResidualFilter, got {type(filt).__name__}")
    if not filt.numeric:
        raise SimulationError("the filter has runtime parameters without values: pass filter.at(params)")
    return filt


def _schedule_grid(filt: DiscreteResidualFilter) -> list[tuple[float, ...]]:
    """The runtime parameter values (in ``runtime_parameters`` order) over which a filter's noise gains are taken:
    a grid over each declared range ``[min, max]`` (ends included), the filter's value for parameters without a
    range; empty for a filter with its parameters baked in, or without a value for a parameter lacking a range."""
    names = filt.runtime_parameters
    if not names:
        return []
    bounds = dict(getattr(getattr(filt.design, "model", None), "parameter_bounds", {}) or {})
    ranged = [n for n in names if n in bounds and bounds[n][0] < bounds[n][1]]
    if not ranged:
        return []
    k = max(2, min(SCHEDULE_GRID_POINTS, int(math.floor(SCHEDULE_GRID_MAX ** (1.0 / len(ranged)) + 1e-9))))
    axes = []
    for n in names:
        if n in ranged:
            axes.append(np.linspace(bounds[n][0], bounds[n][1], k))
        elif n in filt.params and math.isfinite(filt.params[n]):
            axes.append(np.array([filt.params[n]]))
        else:
            return []
    return [tuple(float(v) for v in p) for p in itertools.product(*axes)]


def _outputs(filt: DiscreteResidualFilter) -> list[str]:
    model = getattr(filt.design, "model", None)
    return list(model.outputs) if model is not None else list(filt.inputs)


def noise_gains(filt: DiscreteResidualFilter) -> np.ndarray:
    """``nr x ny``: the H2 norm of the discrete filter from each measured output ``y_j`` to each residual ``r_i``.

    For white noise of unit variance on ``y_j`` alone, ``std(r_i)`` is this gain.  A filter with runtime parameters
    that have a declared range (``[parameters] min``/``max``, e.g. a speed scheduled while driving): the largest
    gain over a grid of that range (``SCHEDULE_GRID_POINTS`` per parameter, the ends included), so the noise
    thresholds built on it hold wherever the parameters are scheduled.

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
    grid = _schedule_grid(filt) if isinstance(filt, DiscreteResidualFilter) else []
    if not grid:
        filt = _check_filter(filt)
    else:
        out = None
        for p in grid:
            where = f" at {dict(zip(filt.runtime_parameters, p))}"
            g = _gains_of(filt, *filt.matrices_at(p), where=where)
            out = g if out is None else np.maximum(out, g)
        return out
    return _gains_of(filt, filt.A, filt.B, filt.C, filt.D)


def _gains_of(filt: DiscreteResidualFilter, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
              where: str = "") -> np.ndarray:
    from scipy.linalg import solve_discrete_lyapunov

    ny = len(_outputs(filt))
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
        raise SimulationError(f"the filter is undefined{where}: its noise gains cannot be computed")
    out = np.zeros((filt.nr, ny))
    if filt.nx and not float(np.max(np.abs(np.linalg.eigvals(A)))) < 1.0:
        raise SimulationError(f"the filter has a pole on or outside the unit circle{where}: its noise gains are "
                              "unbounded")
    with np.errstate(all="ignore"):
        for j in range(ny):
            b = B[:, j:j + 1]
            try:
                P = solve_discrete_lyapunov(A, b @ b.T) if filt.nx else np.zeros((0, 0))
            except (np.linalg.LinAlgError, ValueError):
                raise SimulationError(f"the noise gains from {_outputs(filt)[j]} cannot be computed: the discrete "
                                      "Lyapunov equation is singular (a filter pole next to the unit circle)") from None
            out[:, j] = np.sqrt(np.maximum(np.einsum("ik,kl,il->i", C, P, C) + D[:, j] ** 2, 0.0))
    if not np.all(np.isfinite(out)):
        raise SimulationError(f"the filter's noise gains overflow double precision{where}: rescale the model's units "
                              "or its parameters")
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
    with np.errstate(all="ignore"):
        std = np.sqrt((g ** 2) @ (s ** 2))
    if not np.all(np.isfinite(std)):
        raise SimulationError(f"the residuals' noise std overflows double precision for the sensor noise {s.tolist()}: "
                              "rescale the model's units")
    return std


def noise_thresholds(filt: DiscreteResidualFilter, sigma: Any, false_alarms_per_hour: float,
                     allowance: Any = None) -> np.ndarray:
    """Thresholds whose expected false-alarm onsets per hour are at most *false_alarms_per_hour* (see the module).

    Parameters
    ----------
    filt : DiscreteResidualFilter
    sigma : mapping or sequence
        White-noise standard deviation per measured output.
    false_alarms_per_hour : float
    allowance : array, optional
        ``nr x m`` standard deviations of further Gaussian terms each residual's test must stand (the noise a
        :class:`~fdi_symbolic.modelerror.ModelErrorBound` picks up from the measured outputs:
        ``bound.noise_terms(sigma)``).  Residual ``i`` then gets ``z (std(r_i) + sum_t allowance_it)``, and the
        union bound counts one event per residual and per non-zero term, so the stated rate still holds.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> th = noise_thresholds(f, {"y1": 0.21, "y2": 0.2}, false_alarms_per_hour=1.0)
    >>> bool(th[0] > 5 * 0.2)                  # about 5.3 sigma at 1 kHz and three residuals
    True

    A filter with runtime parameters that have a declared range gets the thresholds of its worst noise gains over
    that range (:func:`noise_gains`): they hold wherever the parameters are scheduled.
    """
    from scipy.stats import norm

    if not (isinstance(filt, DiscreteResidualFilter) and _schedule_grid(filt)):
        filt = _check_filter(filt)
    lam = false_alarms_per_hour
    if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not (math.isfinite(lam) and lam > 0):
        raise SimulationError(f"false_alarms_per_hour must be a positive number, got {lam!r}")
    std = residual_noise_std(filt, sigma)
    events = filt.nr
    if allowance is not None:
        try:
            extra = np.asarray(allowance, dtype=float)
        except (TypeError, ValueError):
            raise SimulationError("allowance must be an nr x terms array of standard deviations") from None
        if extra.ndim != 2 or extra.shape[0] != filt.nr or not np.all(np.isfinite(extra)) or np.any(extra < 0):
            raise SimulationError(f"allowance must be a {filt.nr} x terms array of standard deviations >= 0, "
                                  f"got shape {extra.shape}")
        std = std + extra.sum(axis=1)
        events += int(np.count_nonzero(extra))
    samples_per_hour = 3600.0 / filt.Ts
    p = min(lam / (samples_per_hour * events), 1.0)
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


#: points per parameter (at most) of the grid on which the plants of a declared box are tested for stability
STABILITY_GRID = 11


def _hurwitz_exact(coeffs) -> bool:
    """True when the polynomial with these (float) coefficients, highest power first, has every root in the open
    left half-plane: the Routh array in exact rational arithmetic, every first-column entry of one strict sign."""
    from fractions import Fraction

    c = [Fraction(float(v)) for v in coeffs]
    if c[0] < 0:
        c = [-v for v in c]
    rows = [c[0::2], c[1::2]]
    while len(rows) < len(c):
        a, b = rows[-2], rows[-1]
        if not b or b[0] <= 0:
            return False
        b = b + [Fraction(0)] * (len(a) - len(b))
        rows.append([a[j + 1] - a[0] * b[j + 1] / b[0] for j in range(len(a) - 1)] or [Fraction(0)])
    return all(r and r[0] > 0 for r in rows)


def _unstable_plants(design: ResidualDesign, resp: sp.Matrix, syms: list, bounds: Mapping[str, tuple]) -> str | None:
    """Where the model-error response ``W(theta0) [G(theta) - G(theta0)]`` has a pole with ``Re >= 0`` (an unstable
    plant) in the declared box, on a grid (vertices included, ``STABILITY_GRID`` points per parameter at most) and
    ``RANDOM_POINTS`` Sobol points: a description of the unstable part (ranges and an example), or None."""
    s = design.model.s
    if not syms:
        return None
    n = max(2, min(STABILITY_GRID, int(2000 ** (1.0 / len(syms)))))
    axes = [np.unique(np.concatenate([np.linspace(*bounds[p.name], n), bounds[p.name]])) for p in syms]
    pts = np.array(list(itertools.product(*axes)), dtype=float)
    from scipy.stats import qmc

    lo = np.array([bounds[p.name][0] for p in syms])
    hi = np.array([bounds[p.name][1] for p in syms])
    if np.all(hi > lo):
        pts = np.vstack([pts, qmc.scale(qmc.Sobol(len(syms), seed=0).random(RANDOM_POINTS), lo, hi)])
    bad = np.zeros(len(pts), dtype=bool)
    undefined = np.zeros(len(pts), dtype=bool)
    factors = set()
    for e in resp:
        e = sp.cancel(e)
        den = sp.fraction(e)[1]
        if e != 0 and den.has(s):
            factors |= {f for f, _ in sp.factor_list(den)[1] if f.has(s)}
    for fac in sorted(factors, key=sp.default_sort_key):
        coeffs = sp.Poly(fac, s).all_coeffs()
        f = sp.lambdify(syms, coeffs, "numpy")
        with np.errstate(all="ignore"):
            c = np.array([np.broadcast_to(np.asarray(v, dtype=float), (len(pts),))
                          for v in f(*pts.T)]).T                    # points x (degree + 1), highest power first
            ok = np.isfinite(c).all(axis=1) & (c[:, 0] != 0)
            # Hurwitz needs coefficients of one strict sign (necessary; sufficient up to degree 2): a sign test,
            # robust to any scaling, instead of roots of coefficients that span hundreds of decades
            same = np.all(c > 0, axis=1) | np.all(c < 0, axis=1)
            unstable = ok & ~same
            d = c.shape[1] - 1
            if d > 2:
                # roots of the polynomial in s / sigma, sigma = |c_d / c_0|^(1/d): roots of magnitude about 1
                sigma = np.abs(c[:, -1] / c[:, 0]) ** (1.0 / d)
                cs = c / c[:, :1] * sigma[:, None] ** -np.arange(d + 1)
                good = ok & same & np.isfinite(cs).all(axis=1)
                comp = np.zeros((len(pts), d, d))
                comp[:, 0, :] = -cs[:, 1:]
                comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
                comp[~good] = 0.0
                re = np.max(np.real(np.linalg.eigvals(comp)), axis=1)
                # roots in float lose their digits when their magnitudes span many decades: confirm each unstable
                # verdict by the Routh test in exact arithmetic on the float coefficients
                suspect = np.flatnonzero(good & (re >= 0))
                for k in suspect:
                    re[k] = 0.0 if not _hurwitz_exact(c[k]) else -1.0
                unstable |= good & (re >= 0)
                ok &= good | ~same
        undefined |= ~ok
        bad |= unstable
    box = ", ".join(f"{p} in [{bounds[p.name][0]:g}, {bounds[p.name][1]:g}]" for p in syms)
    if undefined.any() and not bad.any():
        example = ", ".join(f"{p} = {v:g}" for p, v in zip(syms, pts[np.argmax(undefined)]))
        return (f"the model error cannot be evaluated over the declared box ({box}): the plant's denominator "
                f"overflows, underflows or loses its degree (e.g. at {example}); narrow the parameter bounds or rescale "
                "the model's units")
    if not bad.any():
        return None
    where = ", ".join(f"{p} in [{pts[bad, k].min():g}, {pts[bad, k].max():g}]" for k, p in enumerate(syms))
    example = ", ".join(f"{p} = {v:g}" for p, v in zip(syms, pts[np.argmax(bad)]))
    return (f"the declared box ({box}) contains unstable plants, about {where} (e.g. {example}): their model error "
            "grows without bound; narrow the parameter bounds to stable plants")


def model_error_bound(design: ResidualDesign, u: Any, params: Mapping[str, float] | None = None) -> np.ndarray:
    """Largest steady-state ``|r_i|`` of a fault-free plant in the declared parameter box, at constant inputs *u*.

    The steady-state residual is ``W(theta0, 0) [G(theta, 0) - G(theta0, 0)] u``, a rational function of the
    parameters (exact, from the symbolic design).  Its largest magnitude over the box ``model.parameter_bounds`` is
    enclosed by interval arithmetic (:func:`fdi_symbolic.intervals.interval_range`): a bound for every plant in the
    box, exact where the function is monotone in each parameter (gains of first-order channels, products and
    quotients of positive parameters).  Only the static gain matters at steady state: time constants drop out,
    transients are not bounded here (:class:`~fdi_symbolic.modelerror.ModelErrorBound` bounds them).  Plus the
    effect of the declared input offsets, ``max over the box |W(theta0, 0) G(theta, 0)| offsets``.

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
    full = model_error_response(design, params)
    resp = full.subs(s, 0)
    bounds = dict(model.parameter_bounds)
    syms = [model.parameter(k) for k in sorted(bounds)]
    free = {x for e in full for x in e.free_symbols}
    nominal = {model.parameter(k): v for k, v in model.nominal.items()}
    unstable = _unstable_plants(design, full.subs({p: v for p, v in nominal.items() if p not in syms or p not in free}),
                                [p for p in syms if p in free], bounds)
    if unstable:
        raise DesignError(unstable)
    free = {x for e in resp for x in e.free_symbols}
    syms = [p for p in syms if p in free]
    rest = {p: v for p, v in nominal.items() if p not in syms}
    static = resp.subs(rest) * sp.Matrix(u0.tolist())
    box = {p: bounds[p.name] for p in syms}
    out = np.zeros(design.W.shape[0])
    for i, e in enumerate(static):
        e = sp.cancel(e)
        if e != 0:
            lo, hi = interval_range(e, box) if e.free_symbols else (float(e), float(e))
            out[i] = max(abs(lo), abs(hi))
    offsets = np.array([model.input_offsets.get(n, 0.0) for n in model.inputs])
    if np.any(offsets):
        WG = (sp.Matrix(design.W).subs(nominal) * sp.Matrix(model.G).subs(rest)).subs(s, 0)
        for i in range(WG.rows):
            for j in range(WG.cols):
                e = sp.cancel(WG[i, j])
                if offsets[j] and e != 0:
                    lo, hi = interval_range(e, box) if e.free_symbols else (float(e), float(e))
                    out[i] += max(abs(lo), abs(hi)) * offsets[j]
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
    Rf0 = _numeric_Rf(design, params).subs(model.s, 0)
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


class ModelErrorEnvelope:
    """A time-varying bound on the model-error part of every residual, from the inputs: ``J(t)``.

    For a plant ``theta`` in the declared box the fault-free residual is ``r_i = sum_j (e_ij,theta * u_j)``, with
    ``e_ij,theta`` the impulse response of ``W(theta0) [G(theta) - G(theta0)]`` (discretized with Tustin at the
    filter's sample time).  With ``ebar_ij(k) = max over theta |e_ij,theta(k)|`` (taken over the vertices, a grid
    of the box (``GRID_POINTS`` per parameter) and ``RANDOM_POINTS`` Sobol points inside it: a sampled maximum, exact
    where the response is monotone in each parameter, not a proof in general; the provable bound is
    :class:`~fdi_symbolic.modelerror.ModelErrorBound`), ``|r_i(t)| <= sum_j sum_k ebar_ij(k)
    |u_j(t - k)|``.  The envelope is then
    dominated by one exponential, ``ebar_ij(k) <= c_ij rho_ij^k`` (``rho`` a little above the slowest discrete pole
    of the box, ``c`` the smallest constant that covers the computed envelope) or, for the double poles a model
    error of a filtered residual has, by ``c_ij (k + 1) rho_ij^k`` (whichever bound is smaller), so that

        J_i(t) = offset_i + sum_j c_ij s_ij(t),    s_ij = |u_j| filtered by 1 / (1 - rho_ij z^-1)^order_ij,

    one or two first-order filters per input that the online monitor runs at no cost, and the offline run computes
    identically.  ``points="vertices"`` samples the 2^n vertices only: enough where the response is monotone in
    each parameter (what :func:`fdi_symbolic.intervals.interval_range` shows when its enclosure equals the
    vertices' values), and many times faster.  It covers the transient after any input change and decays with the plant.
    ``offset`` is the steady effect of the declared input offsets; ``gain = c / (1 - rho)^order`` is the bound per
    unit constant input.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> m.declare_uncertainty(parameters={"K2": 0.1})
    >>> env = ModelErrorEnvelope(design_structured_residuals(m, normalize="paper"), Ts=0.001)
    >>> [round(float(g)) for g in env.gain[:, 0]]    # r1 = y2 - G2 u: 10 % of K2 = 321 rpm per unit u
    [321, 0, 1031273]
    """

    def __init__(self, design: ResidualDesign, Ts: float, params: Mapping[str, float] | None = None,
                 max_horizon: int = 200_000, points: str = "box") -> None:
        from .uncertainty import model_error_response

        design = _check_design(design)
        if points not in ("box", "vertices"):
            raise DesignError(f"points must be 'box' (vertices, grid and Sobol points) or 'vertices', got {points!r}")
        if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (math.isfinite(Ts) and Ts > 0):
            raise DesignError(f"Ts must be a positive number of seconds, got {Ts!r}")
        model = design.model
        s = model.s
        resp = model_error_response(design, params)
        bounds = dict(model.parameter_bounds)
        free = {x for e in resp for x in e.free_symbols} - {s}
        syms = [model.parameter(k) for k in sorted(bounds) if model.parameter(k) in free]
        nominal = {model.parameter(k): v for k, v in model.nominal.items()}
        resp = resp.subs({p: v for p, v in nominal.items() if p not in syms})
        unstable = _unstable_plants(design, resp, syms, bounds)
        if unstable:
            raise DesignError(unstable)
        nr, nu = resp.shape
        self.Ts = float(Ts)
        self.coef = np.zeros((nr, nu))
        self.rho = np.zeros((nr, nu))
        self.order = np.ones((nr, nu), dtype=int)
        if syms:
            n = GRID_POINTS if GRID_POINTS ** len(syms) <= _MAX_GRID else max(2, int(_MAX_GRID ** (1 / len(syms))))
            axes = [np.unique(np.concatenate([np.linspace(*bounds[p.name], n), bounds[p.name]])) for p in syms]
            if points == "vertices":
                pts = list(itertools.product(*[bounds[p.name] for p in syms]))
            else:
                pts = list(itertools.product(*axes))
                # plus quasi-random interior points (a Sobol sequence), for envelopes whose maximum falls between
                from scipy.stats import qmc

                lo = np.array([bounds[p.name][0] for p in syms])
                hi = np.array([bounds[p.name][1] for p in syms])
                pts += [tuple(x) for x in qmc.scale(qmc.Sobol(len(syms), seed=0).random(RANDOM_POINTS), lo, hi)]
            for i in range(nr):
                for j in range(nu):
                    e = sp.cancel(resp[i, j])
                    if e == 0:
                        continue
                    num, den = sp.fraction(e)
                    fn = sp.lambdify(syms, sp.Poly(num, s).all_coeffs(), "numpy")
                    fd = sp.lambdify(syms, sp.Poly(den, s).all_coeffs(), "numpy")
                    envs, slowest = [], 0.0
                    for pt in pts:
                        b = np.array(fn(*pt), dtype=float).reshape(-1)
                        a = np.array(fd(*pt), dtype=float).reshape(-1)
                        if not np.any(b):
                            continue
                        sos, radius = _tustin_sos(b, a, self.Ts)
                        slowest = max(slowest, radius)
                        envs.append(_impulse(sos, max_horizon))
                    if not envs:
                        continue
                    if not slowest < 1:
                        raise DesignError(f"the model-error response of {design.residuals[i]} is not stable for every "
                                          "plant in the declared box: narrow the parameter bounds")
                    L = max(len(h) for h in envs)
                    env = np.max([np.pad(np.abs(h), (0, L - len(h))) for h in envs], axis=0)
                    self.coef[i, j], self.rho[i, j], self.order[i, j] = _dominate(env, slowest)
        self.gain = self.coef / (1.0 - self.rho) ** self.order
        offsets = np.array([model.input_offsets.get(x, 0.0) for x in model.inputs])
        self.offset = np.zeros(nr)
        if np.any(offsets):
            Q0 = (sp.Matrix(design.W).subs(nominal) * sp.Matrix(model.G).subs(nominal)).subs(s, 0)
            self.offset = np.abs(np.array(Q0.evalf(), dtype=float)) @ offsets
        self.inputs = tuple(model.inputs)

    def bound(self, U: Any) -> np.ndarray:
        """``J(t)`` (N x nr) for the inputs ``U`` (N x nu) of a record, from a zero past."""
        from scipy.signal import lfilter

        try:
            A = np.abs(np.asarray(U, dtype=float).reshape(len(U), -1))
        except (TypeError, ValueError):
            raise SimulationError("U must be an N x inputs array of numbers") from None
        if A.shape[1] != self.gain.shape[1]:
            raise SimulationError(f"U must have {self.gain.shape[1]} columns {list(self.inputs)}, got {A.shape[1]}")
        A = np.nan_to_num(A, nan=0.0, posinf=0.0)
        out = np.tile(self.offset, (A.shape[0], 1))
        for i in range(self.coef.shape[0]):
            for j in range(self.coef.shape[1]):
                if self.coef[i, j]:
                    x = A[:, j]
                    for _ in range(self.order[i, j]):
                        x = lfilter([1.0], [1.0, -self.rho[i, j]], x)
                    out[:, i] += self.coef[i, j] * x
        return out

    def online(self) -> _EnvelopeState:
        """A state for sample-by-sample evaluation (equal to :meth:`bound` on the same inputs)."""
        return _EnvelopeState(self)


class _EnvelopeState:
    def __init__(self, env: ModelErrorEnvelope) -> None:
        self.env = env
        self.s1 = np.zeros_like(env.coef)
        self.s2 = np.zeros_like(env.coef)

    def update(self, u: Sequence[float]) -> np.ndarray:
        a = np.abs(np.nan_to_num(np.asarray(u, dtype=float), nan=0.0, posinf=0.0))
        rho = self.env.rho
        self.s1 = rho * self.s1 + a[None, :]
        self.s2 = rho * self.s2 + self.s1
        s = np.where(self.env.order == 2, self.s2, self.s1)
        return self.env.offset + np.sum(self.env.coef * s, axis=1)


def _dominate(env: np.ndarray, slowest: float) -> tuple[float, float, int]:
    """(c, rho, order) with env(k) <= c rho^k (order 1) or c (k + 1) rho^k (order 2) on the whole envelope, with the
    smallest steady-state sum c / (1 - rho)^order; rho is a little above the slowest pole so the bound keeps
    decaying faster than the envelope beyond its computed length."""
    k = np.arange(env.size)
    if slowest <= 0:
        return float(env[0]), 0.0, 1
    best, best_total = (math.inf, 0.0, 1), math.inf
    for order in (1, 2):
        for q in (0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.999):
            rho = slowest ** q
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                basis = np.power(rho, k) * (k + 1 if order == 2 else 1)
                ratio = np.where(env > 0, env / basis, 0.0)
            if not np.all(np.isfinite(ratio)):
                continue
            peak = int(np.argmax(ratio))
            if peak > 0.9 * env.size:     # still rising at the end: not a bound beyond it
                continue
            total = float(ratio[peak]) / (1.0 - rho) ** order
            if total < best_total:
                best, best_total = (float(ratio[peak]), rho, order), total
    if not math.isfinite(best_total):  # pragma: no cover - an envelope that no candidate dominates
        raise DesignError("cannot bound the model-error envelope by a decaying exponential: narrow the parameter box")
    return best


def _tustin_tf(b: np.ndarray, a: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """b(s)/a(s) (highest power first) with s = (2/Ts)(z - 1)/(z + 1), as polynomials in z (highest power first).

    Done on the polynomials directly: scipy's cont2discrete goes through a state space and back, which loses a small
    numerator to cancellation (a model-error response can be 1e-12 of its denominator's scale)."""
    n = len(a) - 1
    b = np.concatenate([np.zeros(n + 1 - len(b)), b])
    zm1, zp1 = np.array([1.0, -1.0]), np.array([1.0, 1.0])
    num, den = np.zeros(n + 1), np.zeros(n + 1)
    for k in range(n + 1):                     # coefficient of s^(n-k)
        p = n - k
        term = np.array([(2.0 / Ts) ** p])
        for _ in range(p):
            term = np.polymul(term, zm1)
        for _ in range(n - p):
            term = np.polymul(term, zp1)
        num += b[k] * term
        den += a[k] * term
    return num / den[0], den / den[0]


def _tustin_sos(b: np.ndarray, a: np.ndarray, Ts: float) -> tuple[np.ndarray, float]:
    """Tustin of b(s)/a(s) as second-order sections (through poles, zeros and gain: well conditioned even for
    repeated poles near z = 1, where polynomial coefficients in z lose every digit), and the largest pole modulus."""
    from scipy.signal import bilinear_zpk, zpk2sos

    b = np.trim_zeros(np.asarray(b, dtype=float), "f")
    a = np.asarray(a, dtype=float)
    z, p, k = np.roots(b), np.roots(a), b[0] / a[0]
    zd, pd, kd = bilinear_zpk(z, p, k, 1.0 / Ts)
    radius = float(np.max(np.abs(pd))) if pd.size else 0.0
    return zpk2sos(zd, pd, kd), radius


def _impulse(sos: np.ndarray, max_horizon: int) -> np.ndarray:
    """Impulse response of the sections *sos* until it has decayed to 1e-9 of its peak."""
    from scipy.signal import sosfilt

    n = 1024
    while True:
        x = np.zeros(n)
        x[0] = 1.0
        h = sosfilt(sos, x)
        peak = np.max(np.abs(h)) if h.size else 0.0
        tail = np.max(np.abs(h[-n // 8:])) if h.size else 0.0
        if peak == 0 or tail <= 1e-9 * peak or n >= max_horizon:
            nz = np.flatnonzero(np.abs(h) > 1e-9 * peak) if peak else np.array([0])
            return h[: int(nz[-1]) + 1] if nz.size else h[:1]
        n = min(4 * n, max_horizon)


def response_times(design: ResidualDesign, params: Mapping[str, float] | None = None,
                   level: float = 0.95) -> np.ndarray:
    """``nr x nf`` seconds: when each residual's response to a step of each fault it sees has settled within
    ``1 - level`` of its final value (for a response that returns to zero: when it peaks), exactly from ``Rf``.

    A residual that sees a fault may still read zero until this time after the onset; the monitor uses it to keep
    such faults among the candidates.  Static responses give 0.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
    >>> response_times(d).round(2)        # r1 sees f_y2 at once; the first-order channels settle in 3 T = 2.36 s
    array([[0.  , 0.  , 2.36],
           [0.  , 0.  , 2.36],
           [2.36, 2.36, 0.  ]])
    """
    from scipy.signal import step

    design = _check_design(design)
    if not 0 < level < 1:
        raise DesignError(f"level must be in (0, 1), got {level!r}")
    model = design.model
    Rf = _numeric_Rf(design, params)
    s = model.s
    out = np.zeros(Rf.shape)
    for i in range(Rf.rows):
        for j in range(Rf.cols):
            tf = _float_tf(Rf[i, j], s)
            if tf is None:
                continue
            b, a = tf
            poles = np.roots(a)
            if poles.size == 0:
                continue
            slow = float(np.min(np.abs(np.real(poles))))
            if not slow > 0:
                out[i, j] = math.inf
                continue
            T = np.linspace(0, 20 / slow, 20001)
            _, y = step((b, a), T=T)
            final = y[-1]
            if abs(final) > 1e-12 * max(np.max(np.abs(y)), 1e-300):
                outside = np.flatnonzero(np.abs(y - final) > (1 - level) * abs(final))
                out[i, j] = float(T[outside[-1] + 1]) if outside.size and outside[-1] + 1 < T.size else 0.0
            else:
                out[i, j] = float(T[int(np.argmax(np.abs(y)))])
    return out
