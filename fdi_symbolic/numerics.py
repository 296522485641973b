"""Shared numerics of the discrete filters: the sample-time check, the discrete stability test, Tustin
discretization, impulse responses, l1 norms, named vectors.

Owns the small numerical steps that several modules take on the same objects (the noise thresholds and every
model-error bound): the one check of a sample time (:func:`check_sample_time`), the spectral radius and the
discrete-time stability test (:func:`schur_stable`), a transfer function ``b(s)/a(s)`` through Tustin as
polynomials in z or as second-order sections, the impulse response of sections until it has decayed, its l1 norm,
and a vector of numbers given by name or in order.  It knows no model, design or filter; it may import only
:mod:`fdi_symbolic.errors` (and numpy, scipy).

Examples
--------
>>> import numpy as np
>>> b, a = tustin_tf(np.array([1.0]), np.array([1.0, 1.0]), 0.1)      # 1/(s + 1) at Ts = 0.1 s
>>> [round(float(v), 4) for v in b], [round(float(v), 4) for v in a]
([0.0476, 0.0476], [1.0, -0.9048])
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import SimulationError

__all__ = ["SAMPLE_TIME_RANGE", "check_sample_time", "spectral_radius", "schur_stable", "tustin_tf", "tustin_sos",
           "impulse_response", "l1_norm", "named_vector", "margin_thresholds", "check_margin"]

#: sample times the toolkit accepts, in seconds: from 1 ns (a 1 GHz converter, faster than any sampled monitor runs)
#: to a little more than a day (daily samples of slow process, hydrological or logistic plants).  The range is a
#: plausibility check on the unit (a sample time given in ms or in hours is refused, not silently realized), not a
#: numerical limit: whether a realization holds at a sample time is checked where it is made.
SAMPLE_TIME_RANGE = (1e-9, 1e5)


def check_sample_time(Ts: Any, where: str = "Ts", error: type[Exception] = SimulationError) -> float:
    """Refuse a sample time that is not a finite number of seconds within :data:`SAMPLE_TIME_RANGE`.

    The one check of every sample time the toolkit takes (a model file's ``Ts``, ``realize``, the simulators, the
    records, the noise gains and model-error bounds, the campaigns); one range fits every plant.

    Parameters
    ----------
    Ts : Any
        The sample time, seconds (an int or a float; a bool is refused).
    where : str
        What the value is, for the message (``"Ts"``, ``"model.toml: [codegen] Ts"``).
    error : type of Exception
        The error class raised (the caller's layer: :class:`~fdi_symbolic.errors.SimulationError` by default,
        ``RealizationError`` in ``realize``, ``ModelError`` for a model file, ``DesignError`` for a bound).

    Returns
    -------
    float
        *Ts* as a float.

    Examples
    --------
    >>> check_sample_time(0.001)
    0.001
    >>> try:
    ...     check_sample_time(0.0, where="[runtime] Ts")
    ... except SimulationError as exc:
    ...     print(exc)
    [runtime] Ts must be a sample time in 1e-9 ... 1e5 s (a finite number of seconds), got 0.0
    """
    lo, hi = SAMPLE_TIME_RANGE
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (math.isfinite(Ts) and lo <= Ts <= hi):
        raise error(f"{where} must be a sample time in {_short(lo)} ... {_short(hi)} s (a finite number of seconds), "
                    f"got {Ts!r}")
    return float(Ts)


def spectral_radius(A: Any) -> float:
    """The largest magnitude of the eigenvalues of the square matrix *A* (0 for a matrix without rows).

    Parameters
    ----------
    A : array (n x n)
        The state matrix of a discrete-time system.

    Returns
    -------
    float

    Examples
    --------
    >>> spectral_radius([[0.5, 1.0], [0.0, -0.9]]), spectral_radius(np.zeros((0, 0)))
    (0.9, 0.0)
    """
    A = np.asarray(A, dtype=float)
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def schur_stable(A: Any) -> bool:
    """The discrete-time stability test: ``x(k+1) = A x(k)`` decays from every state, every eigenvalue of *A*
    strictly inside the unit circle (:func:`spectral_radius` below 1); a matrix with a non-finite entry is not.

    Parameters
    ----------
    A : array (n x n)
        The state matrix (a matrix without rows is stable).

    Returns
    -------
    bool

    Examples
    --------
    >>> schur_stable([[0.5, 1.0], [0.0, -0.9]]), schur_stable([[1.0]]), schur_stable([[np.nan]])
    (True, False, False)
    """
    A = np.asarray(A, dtype=float)
    return bool(np.all(np.isfinite(A))) and spectral_radius(A) < 1.0


def _short(x: float) -> str:
    """A power of ten as written by hand (``1e-9``, ``1e5``)."""
    return f"{x:.0e}".replace("e+", "e").replace("e0", "e").replace("e-0", "e-")


def tustin_tf(b: np.ndarray, a: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``b(s)/a(s)`` with ``s = (2/Ts)(z - 1)/(z + 1)``, as polynomials in z (highest power first, ``a`` monic).

    Done on the polynomials directly: scipy's cont2discrete goes through a state space and back, which loses a small
    numerator to cancellation (a model-error response can be 1e-12 of its denominator's scale).

    Parameters
    ----------
    b, a : numpy.ndarray
        Numerator and denominator coefficients in s, highest power first (``len(b) <= len(a)``).
    Ts : float
        Sample time in seconds.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Numerator and denominator in z, divided by the denominator's leading coefficient.

    Examples
    --------
    >>> num, den = tustin_tf(np.array([2.0]), np.array([1.0]), 0.5)      # a static gain stays one
    >>> num.tolist(), den.tolist()
    ([2.0], [1.0])
    """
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


def tustin_sos(b: np.ndarray, a: np.ndarray, Ts: float) -> tuple[np.ndarray, float]:
    """Tustin of ``b(s)/a(s)`` as second-order sections, and the largest pole modulus in z.

    Through poles, zeros and gain: well conditioned even for repeated poles near z = 1, where polynomial
    coefficients in z lose every digit.

    Parameters
    ----------
    b, a : numpy.ndarray
        Numerator and denominator coefficients in s, highest power first.
    Ts : float
        Sample time in seconds.

    Returns
    -------
    (numpy.ndarray, float)
        The sections (scipy's ``sos`` layout) and the spectral radius of the discrete poles (0 without poles).

    Examples
    --------
    >>> sos, radius = tustin_sos(np.array([1.0]), np.array([1.0, 1.0]), 0.1)
    >>> sos.shape, round(radius, 4)
    ((1, 6), 0.9048)
    """
    from scipy.signal import bilinear_zpk, zpk2sos

    b = np.trim_zeros(np.asarray(b, dtype=float), "f")
    a = np.asarray(a, dtype=float)
    z, p, k = np.roots(b), np.roots(a), b[0] / a[0]
    zd, pd, kd = bilinear_zpk(z, p, k, 1.0 / Ts)
    radius = float(np.max(np.abs(pd))) if pd.size else 0.0
    return zpk2sos(zd, pd, kd), radius


def impulse_response(sos: np.ndarray, max_horizon: int) -> np.ndarray:
    """The impulse response of the sections *sos* until it has decayed to 1e-9 of its peak.

    Parameters
    ----------
    sos : numpy.ndarray
        Second-order sections (as from :func:`tustin_sos`).
    max_horizon : int
        The most samples computed (for a response that decays slowly, or not at all).

    Returns
    -------
    numpy.ndarray
        The response, cut after its last sample above 1e-9 of the peak.

    Examples
    --------
    >>> h = impulse_response(tustin_sos(np.array([1.0]), np.array([1.0, 1.0]), 0.1)[0], 100_000)
    >>> len(h) < 400, round(float(h.sum()), 3)          # it sums to the static gain, 1
    (True, 1.0)
    """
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


def l1_norm(b: Sequence[float], a: Sequence[float], Ts: float, max_horizon: int = 10_000_000) -> float:
    """The l1 norm of the Tustin discretization of ``b(s)/a(s)`` (its impulse response summed until it has decayed):
    the largest output for any input bounded by 1.

    Parameters
    ----------
    b, a : sequence of float
        Numerator and denominator coefficients in s, highest power first.
    Ts : float
        Sample time in seconds.
    max_horizon : int
        The most samples of the impulse response summed.

    Examples
    --------
    >>> round(l1_norm([1.0], [1.0, 1.0], 0.1), 3)          # 1/(s + 1): a positive response, its static gain
    1.0
    """
    sos, _ = tustin_sos(np.array([float(c) for c in b]), np.array([float(c) for c in a]), Ts)
    return float(np.sum(np.abs(impulse_response(sos, max_horizon))))


def named_vector(values: Any, names: list[str], what: str, kind: str, error: type[Exception],
                 default: float | None = None) -> np.ndarray:
    """Finite floats, one per name, from a mapping (missing names take *default*) or a sequence in *names* order.

    Parameters
    ----------
    values : mapping name -> number, or sequence of numbers
        The values.
    names : list of str
        The names, in the order of the result.
    what : str
        What the values are, for the messages (e.g. ``"noise level"``).
    kind : str
        What the names are, for the messages (e.g. ``"outputs"``).
    error : type of Exception
        The error raised for bad values (the caller's error class).
    default : float, optional
        The value of a name a mapping leaves out (without one, every name must be given).

    Examples
    --------
    >>> named_vector({"b": 2}, ["a", "b"], "offset", "inputs", ValueError, default=0.0).tolist()
    [0.0, 2.0]
    >>> named_vector([1, 2, 3], ["a", "b"], "offset", "inputs", ValueError)
    Traceback (most recent call last):
    ...
    ValueError: 3 values of offset for 2 inputs ['a', 'b']
    """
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


def check_margin(margin: Any, quantile: Any) -> None:
    """Refuse a calibration margin that is not a positive number, or a quantile outside (0, 1].

    Parameters
    ----------
    margin : float
        The factor on the fault-free statistic.
    quantile : float or None
        The quantile of ``|r|`` used instead of the maximum, or None.

    Examples
    --------
    >>> check_margin(1.5, None)
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) or margin <= 0:
        raise SimulationError(f"margin must be a positive number, got {margin!r}")
    if quantile is not None and not (0 < quantile <= 1):
        raise SimulationError(f"quantile must be in (0, 1], got {quantile!r}")


def margin_thresholds(samples: Any, margin: float = 1.5, quantile: float | None = None,
                      floor: float = 0.0) -> np.ndarray:
    """The calibration rule: ``max(margin * max_k |r_i(k)|, floor)`` per residual (or the given quantile of
    ``|r_i|`` instead of the maximum), over fault-free residual samples after the mask.

    Parameters
    ----------
    samples : array (N x nr)
        Finite residual samples of fault-free data, the masked samples left out.
    margin : float
        Multiplies the statistic (>= 1 keeps the calibration samples below threshold).
    quantile : float in (0, 1], optional
        Use this quantile of ``|r_i|`` instead of the maximum.
    floor : float
        Smallest threshold.

    Examples
    --------
    >>> margin_thresholds([[0.5, -2.0], [1.0, 0.0]], margin=2.0).tolist()
    [2.0, 4.0]
    """
    check_margin(margin, quantile)
    A = np.abs(np.asarray(samples, dtype=float))
    if A.ndim != 2 or A.shape[0] == 0:
        raise SimulationError("no calibration samples after the mask")
    stat = A.max(axis=0) if quantile is None else np.quantile(A, quantile, axis=0)
    return np.maximum(stat * margin, floor)
