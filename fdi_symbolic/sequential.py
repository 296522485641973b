"""Sequential change detection on structured residuals: a two-sided CUSUM with a stated mean time between false alarms.

A threshold on each sample spends the noise budget sample by sample.  Page's CUSUM (Page 1954; Basseville and
Nikiforov, *Detection of Abrupt Changes*, 1993, ch. 2) accumulates the evidence: for a residual whitened to unit
variance, ``w(t)``, and a change of its mean of at least ``delta`` (in units of its standard deviation),

    g+(t) = max(0, g+(t-1) + w(t) - J_w(t) - k),    g-(t) = max(0, g-(t-1) - w(t) - J_w(t) - k),

with the drift ``k = delta / 2``; the residual is at 1 while ``g+`` or ``g-`` is at or above the threshold ``h``.
Both are capped at :data:`CAP` times ``h``, so that a residual returns to 0 soon after its evidence stops.

* **Whitening.**  The residual's noise is the sensor noise through the filter: its spectrum is known exactly from
  the realization and the declared noise.  The steady-state Kalman predictor of the residual (a discrete Riccati
  equation of the filter's own state space, with the noise's cross-covariance) gives its innovations, white with
  variance ``S``: ``w = (r - r_hat) / sqrt(S)``.  A step ``mu`` of the residual's mean becomes a step ``mu W(1) /
  sqrt(S)`` of ``w`` once the predictor has settled (``W`` the whitening filter); :attr:`CusumTest.gain` holds
  ``W(1) / sqrt(S)``.
* **Robust to the model error.**  ``J(t)`` bounds the residual's fault-free part that the model error drives
  (:class:`~fdi_symbolic.modelerror.ModelErrorBound`).  Through the whitening filter it is bounded by ``J_w(t) =
  sum_j |v(j)| J(t - j) / sqrt(S)``, ``v`` the whitening filter's impulse response (here: its l1 norm times the
  largest ``J`` over its memory, plus the rest of the l1 norm times the largest ``J`` since the start).  Each
  increment subtracts it, so with ``w = n + m``, ``|m| <= J_w``, the increments are at most those of the noise alone
  and the statistics at most the noise-only ones: a plant anywhere in the declared box cannot drive them, and the
  false-alarm rate is at most the stated one.
* **Stated rate.**  The average run length (ARL, samples to a false alarm) of the two-sided test on white Gaussian
  noise is computed exactly enough by the Markov chain of Brook and Evans (1972) (:func:`cusum_arl`, checked in the
  tests against Montgomery's table); :func:`cusum_threshold` gives the ``h`` for a stated mean time between false
  alarms.  :meth:`CusumTest.delay` states the mean detection delay of a step of a given size in residual units.
* **A change of unknown size.**  ``CusumTest(..., window=M)`` adds a window-limited GLR test (Basseville and
  Nikiforov 1993, sec. 2.4): ``G(t) = max over n <= M of (|sum of the last n w| - sum of their J_w)+^2 / (2 n)``,
  with the dead zone subtracted from the window's sum, which by the triangle inequality is at most the noise-only
  statistic.  Its threshold (:func:`glr_threshold`) bounds the false-alarm rate by Bonferroni over the windows;
  the two tests share the stated rate, each at twice the ARL.
* **The model error as a nuisance.**  ``J`` bounds the model error term by term, ``m = sum_j c_j phi_j`` plus a
  small rest, with the coefficients ``c_j`` fixed by the plant (an identity, :mod:`~fdi_symbolic.modelerror`), so the
  whitened error is ``sum_j c_j e_j`` with ``e_j`` the whitened terms, known from the data.  ``CusumTest(...,
  nuisance=N)`` adds GLR windows of up to *N* samples (log-spaced from :data:`NUISANCE_SHORTEST`) in which the change
  of mean is fitted beside every ``c_j`` as an unknown: with ``r`` the window's constant made orthogonal to the
  ``e_j``, the statistic is ``(|sum r w| - dead zone)+^2 / (2 sum r^2)``, whose noise part is ``chi^2_1 / 2`` whatever
  the ``c_j`` (the whole term, not only its bound, drops out; exactly so for terms of the inputs, closely for terms
  of the filtered outputs, which carry a little of the sensor noise), and whose dead zone covers only the rest
  (the offset terms: ``sqrt(sum r^2 sum J_rest^2)``, Cauchy-Schwarz).  A constant speed makes a gain error look
  like an offset; a window that spans a change of speed tells them apart, which the per-sample dead zone cannot.
  Its windows join the GLR's in the Bonferroni count.  It fits the bound's filtered signals, at most
  :data:`NUISANCE_TERMS` per residual; the zero-order-hold discretization taps (hundreds, on a slow plant) stay in
  its dead zone.

What it relies on: Gaussian white sensor noise of the declared standard deviations (what ``[noise]`` declares and
the simulators draw), a fault that is a step of the residual's mean, and the first samples masked while the filter
and the predictor settle.

Examples
--------
>>> round(cusum_arl(0.5, 4.0), 0)                  # two-sided, k = 1/2, h = 4: Montgomery's 168 samples
168.0
>>> round(cusum_arl(0.5, 5.0, mu=1.0), 1)          # a one-sigma shift is found after 10.4 samples on average
10.4
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import SimulationError

__all__ = ["CusumTest", "WhitenedBound", "cusum_arl", "cusum_threshold", "glr_threshold"]

#: states of the Brook-Evans Markov chain over ``[0, h)``
ARL_STATES = 200
#: the white part added to a residual's noise for its whitening, as a fraction of its variance (the innovations are
#: then white but for a band at the Nyquist frequency that holds about this fraction of the variance)
WHITE_FLOOR = 1e-6
#: the statistics are capped at CAP times their threshold: the first crossing (detection, false-alarm rate) is
#: unchanged, and a residual whose evidence stops returns under its threshold within h / k samples, not after
#: as long as the evidence lasted (a residual that fired for minutes would otherwise stay at 1 as long)
CAP = 2.0
#: the longest memory of a whitening filter the dead zone spans, in samples
MEMORY = 200_000
#: the longest window of the GLR test, samples
MAX_WINDOW = 10_000
#: the shortest window of the GLR with the model error's coefficients as nuisance parameters, samples, and the
#: ratio of one window to the next
NUISANCE_SHORTEST = 16
NUISANCE_RATIO = math.sqrt(2.0)
#: the most terms of one residual's bound the nuisance GLR fits (the filtered signals, lowest powers of s first; the
#: zero-order-hold discretization taps and any further terms stay in its dead zone)
NUISANCE_TERMS = 12
#: the default smallest change of each residual's mean of interest: this fraction of the smallest change the
#: per-sample test at the same false-alarm rate sees (its threshold, ``z sigma`` of the raw residual)
DEFAULT_CHANGE = 0.5


def _check_positive(x: Any, what: str, zero: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise SimulationError(f"{what} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x) or x < 0 or (x == 0 and not zero):
        raise SimulationError(f"{what} must be a finite number {'>=' if zero else '>'} 0, got {x!r}")
    return x


def _one_sided_arl(k: float, h: float, mu: float, n: int) -> float:
    """Brook-Evans: the ARL from 0 of ``S = max(0, S + x - k)``, ``x ~ N(mu, 1)``, alarm at ``S >= h``."""
    from scipy.special import ndtr

    w = 2.0 * h / (2 * n - 1)
    centres = np.arange(n) * w
    upper = (np.arange(n) + 0.5) * w                          # state j: S in [(j - 1/2) w, (j + 1/2) w)
    # P(next in state j | now at centre i): x - k lands between the edges less the centre
    edges = upper[None, :] - centres[:, None] + k - mu
    cdf = ndtr(edges)
    P = np.diff(np.hstack([np.zeros((n, 1)), cdf]), axis=1)
    P[:, 0] = cdf[:, 0]                                       # state 0 holds every S <= w/2, the reset at 0 included
    try:
        L = np.linalg.solve(np.eye(n) - P, np.ones(n))
    except np.linalg.LinAlgError:              # no way out of [0, h): the side never alarms
        return math.inf
    return float(L[0]) if L[0] > 0 and math.isfinite(float(L[0])) else math.inf


def cusum_arl(k: float, h: float, mu: float = 0.0, states: int = ARL_STATES) -> float:
    """The average run length (samples) of the two-sided CUSUM with drift *k* and threshold *h* on ``N(mu, 1)``
    samples, from zero: Brook and Evans's Markov chain for each side, combined as ``1 / (1/L+ + 1/L-)`` (exact for
    the in-control case of a symmetric test and within a fraction of a percent otherwise; Montgomery, *Introduction
    to Statistical Quality Control*, Table 9.3).

    Parameters
    ----------
    k : float
        The drift (reference value), >= 0, in standard deviations.
    h : float
        The threshold (decision interval), > 0, in standard deviations.
    mu : float
        The mean of the samples, in standard deviations (0: the false-alarm ARL).
    states : int
        States of the Markov chain over ``[0, h)``.

    Returns
    -------
    float
        Samples to the first alarm, on average.

    Examples
    --------
    >>> round(cusum_arl(0.5, 5.0), 0)
    465.0
    """
    k = _check_positive(k, "k", zero=True)
    h = _check_positive(h, "h")
    if isinstance(mu, bool) or not isinstance(mu, (int, float, np.floating)) or not math.isfinite(float(mu)):
        raise SimulationError(f"mu must be a finite number, got {mu!r}")
    if isinstance(states, bool) or not isinstance(states, int) or states < 10:
        raise SimulationError(f"states must be an integer >= 10, got {states!r}")
    up = _one_sided_arl(k, h, float(mu), states)
    down = _one_sided_arl(k, h, -float(mu), states)
    rate = 1.0 / up + 1.0 / down
    return 1.0 / rate if rate > 0 else math.inf


def cusum_threshold(arl0: float, k: float) -> float:
    """The threshold ``h`` at which the two-sided CUSUM with drift *k* has the in-control ARL *arl0* (samples), by
    bisection on :func:`cusum_arl`.

    Parameters
    ----------
    arl0 : float
        The stated mean number of samples to a false alarm (> 1).
    k : float
        The drift, >= 0, in standard deviations.

    Returns
    -------
    float
        The threshold, in standard deviations.

    Examples
    --------
    >>> round(cusum_threshold(465.0, 0.5), 2)
    5.0
    """
    arl0 = _check_positive(arl0, "arl0")
    k = _check_positive(k, "k", zero=True)
    if arl0 <= 1.0:
        raise SimulationError(f"arl0 must be more than one sample, got {arl0!r}")
    lo, hi = 1e-3, 1.0
    while cusum_arl(k, hi) < arl0:
        hi *= 2.0
        if hi > 1e6:
            raise SimulationError(f"no threshold gives an ARL of {arl0:g} samples with drift {k:g}")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if cusum_arl(k, mid) < arl0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-9 * hi:
            break
    return hi


def glr_threshold(arl0: float, window: int) -> float:
    """The threshold ``h`` of the window-limited GLR test of a change of mean of unknown size on unit white Gaussian
    noise, ``G(t) = max over n <= window of S_n(t)^2 / (2 n)`` (``S_n`` the sum of the last *n* samples), for at
    least *arl0* samples between false alarms: each ``S_n / sqrt(n)`` is a standard normal, so a sample is in
    alarm with probability at most ``window * 2 Q(sqrt(2 h))`` (Bonferroni), set to ``1 / arl0`` (a bound: the
    windows overlap and the true rate is lower).

    Parameters
    ----------
    arl0 : float
        The stated mean number of samples between false alarms (> 1).
    window : int
        The longest window, samples (>= 1).

    Returns
    -------
    float
        The threshold on ``G``.

    Examples
    --------
    >>> round(glr_threshold(1e6, 1), 2)            # one window: |w| above 4.89 sigma, 1e-6 two-sided
    11.96
    """
    from scipy.special import ndtri

    arl0 = _check_positive(arl0, "arl0")
    if arl0 <= 1.0:
        raise SimulationError(f"arl0 must be more than one sample, got {arl0!r}")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise SimulationError(f"window must be a whole number of samples >= 1, got {window!r}")
    z = float(ndtri(1.0 - 0.5 / (arl0 * int(window))))
    return 0.5 * z * z


def _held_rows(ok: np.ndarray, kept: np.ndarray, before: Any) -> np.ndarray:
    """Rows *kept* (one per true entry of *ok*, in order) spread over all ``len(ok)`` samples: a sample where *ok*
    is false holds the last kept row, and samples before the first kept row take *before* (a number or a row).

    Examples
    --------
    >>> _held_rows(np.array([False, True, False, True]), np.array([[1.0], [2.0]]), 0.0).ravel().tolist()
    [0.0, 1.0, 1.0, 2.0]
    """
    ok = np.asarray(ok, dtype=bool)
    kept = np.asarray(kept, dtype=float)
    out = np.empty((ok.size, *kept.shape[1:]))
    out[:] = before
    if kept.shape[0]:
        last = np.maximum.accumulate(np.where(ok, np.arange(ok.size), -1))     # the last kept sample so far
        seen = last >= 0
        out[seen] = kept[np.searchsorted(np.flatnonzero(ok), last[seen])]
    return out


def _grown_basis(V: np.ndarray, A: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of the smallest A-invariant space holding the columns of *V*."""
    from scipy.linalg import orth

    n = A.shape[0]
    U = orth(V, rcond=1e-10) if V.size else np.zeros((n, 0))
    while 0 < U.shape[1] < n:
        G = orth(np.hstack([U, A @ U]), rcond=1e-10)
        if G.shape[1] == U.shape[1]:
            break
        U = G
    return U


def _minimal_part(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The observable, then controllable part of ``(A, B, C)`` by orthonormal bases of the Krylov spaces (the
    filter's states that other residuals or the inputs use are not part of this residual's noise model)."""
    if A.shape[0] == 0:
        return A, B, C
    V = _grown_basis(C.T, A.T)                          # the observable space: rows C A^k
    A1, B1, C1 = V.T @ A @ V, V.T @ B, C @ V
    if A1.shape[0] == 0:
        return A1, B1, C1
    U = _grown_basis(B1, A1)                            # the reachable space: columns A^k B
    return U.T @ A1 @ U, U.T @ B1, C1 @ U


def _innovations(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray,
                 cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(Aw, K, c, S)``: the whitening filter ``x+ = Aw x + K r``, ``e = r - c x`` (``Aw = A - K c`` over a minimal
    realization of the noise's path to the residual) and the innovation variance ``S``, from the steady-state Kalman
    predictor of ``x+ = A x + B v``, ``r = C x + D v`` (one output), ``v`` white with covariance *cov*."""
    from scipy.linalg import cholesky, solve_discrete_lyapunov

    cols = np.flatnonzero(np.diag(cov) > 0)
    sd = np.sqrt(np.diag(cov)[cols])
    B, D = B[:, cols] * sd, D[:, cols] * sd
    # only the part of the filter the noise reaches and this residual shows
    A, B, C = _minimal_part(A, B, C)
    cov = np.eye(len(cols))
    Q = B @ cov @ B.T
    R = float((D @ cov @ D.T)[0, 0])
    N = B @ cov @ D.T                                         # cross-covariance of the state and output noise
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros(0), R
    # coordinates in which the stationary state and the residual have unit scale (the paper's design of the servo
    # has residual filters of gain 1e-15): x = L xi with L L' the stationary covariance, r = sigma r_s
    try:
        X = solve_discrete_lyapunov(A, Q)
        X = 0.5 * (X + X.T)
        L = cholesky(X + 1e-12 * max(float(np.trace(X)) / n, 1e-300) * np.eye(n), lower=True)
    except (ValueError, np.linalg.LinAlgError):
        raise SimulationError("cannot whiten the residual: its noise has no stationary covariance") from None
    sigma = math.sqrt(max(float((C @ X @ C.T)[0, 0]) + R, 1e-300))
    Li = np.linalg.inv(L)
    A, B, N = Li @ A @ L, Li @ B, Li @ N / sigma
    Q = Li @ Q @ Li.T
    C, Rs = C @ L / sigma, R / sigma ** 2
    # a white part added to the residual's noise (WHITE_FLOOR of its variance: a Tustin filter of a strictly proper
    # entry has its zero at z = -1, where the exact whitening filter has its pole), then the Riccati equation of the
    # predictor by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005), after removing the cross term:
    # robust where a pole of the whitening filter is near the unit circle (scipy's symplectic pencil refused the
    # servo's r3 there), quadratically convergent
    N = N.reshape(n, 1)
    Rr = Rs + WHITE_FLOOR
    Ab = (A - (N / Rr) @ C).T
    G = C.T @ C / Rr
    H = Q - N @ N.T / Rr
    I = np.eye(n)
    for _ in range(200):
        M = np.linalg.solve(I + G @ H, np.hstack([Ab, G]))
        Ainv, Ginv = M[:, :n], M[:, n:]
        Hn = H + Ab.T @ H @ Ainv
        G = G + Ab @ Ginv @ Ab.T
        Ab = Ab @ Ainv
        done = float(np.max(np.abs(Hn - H))) <= 1e-14 * max(1.0, float(np.max(np.abs(Hn))))
        H = 0.5 * (Hn + Hn.T)
        if done:
            break
    else:
        raise SimulationError("cannot whiten the residual: its Kalman predictor's Riccati equation does not converge")
    P = H
    if not np.all(np.isfinite(P)):
        raise SimulationError("cannot whiten the residual: its Kalman predictor's Riccati equation has no solution")
    Ss = float((C @ P @ C.T)[0, 0]) + Rr
    K = (A @ P @ C.T + N.reshape(n, 1)) / Ss
    # in r's own units: e = r - (sigma c) xi, xi+ = (A - K c) xi + (K / sigma) r, var(e) = sigma^2 Ss
    return A - K @ C, K / sigma, sigma * C[0], sigma ** 2 * Ss


def _nuisance_windows(longest: int) -> np.ndarray:
    """The windows of the nuisance GLR: from :data:`NUISANCE_SHORTEST` (or *longest*, if shorter) to *longest*
    samples, each :data:`NUISANCE_RATIO` times the last."""
    out = [min(NUISANCE_SHORTEST, longest)]
    while out[-1] < longest:
        out.append(min(longest, max(out[-1] + 1, int(round(out[-1] * NUISANCE_RATIO)))))
    return np.array(out, dtype=int)


def _nuisance_vectors(w: np.ndarray, E: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Per sample (rows), what the nuisance GLR sums over a window: ``e`` (k), ``e e^T`` (k^2), ``w``, ``e w`` (k),
    ``J``, ``J^2`` and ``|e| J`` (k), for whitened residual samples *w* (n), whitened terms *E* (n x k) and the
    rest of the dead zone *J* (n)."""
    n, k = E.shape
    return np.concatenate([E, (E[:, :, None] * E[:, None, :]).reshape(n, k * k), w[:, None], E * w[:, None],
                           J[:, None], (J * J)[:, None], np.abs(E) * J[:, None]], axis=1)


def _nuisance_glr(D: np.ndarray, k: int, n: Any) -> np.ndarray:
    """The nuisance GLR statistic of windows of *n* samples (a number, or one per row) from their sums *D* (rows of
    :func:`_nuisance_vectors` summed over each window), with *k* terms.

    ``beta`` fits the window's constant by the terms (``B beta = a``, ``B = sum e e^T``, ``a = sum e``; a ridge of
    1e-9 of ``B``'s mean eigenvalue keeps it defined where a term vanishes), ``r = 1 - e beta``.  The statistic is
    ``(|sum r w| - dz)+^2 / (2 sum r^2)`` with ``sum r w = sum w - beta . sum e w``, ``sum r^2 = n - 2 beta . a +
    beta . B beta``, and ``dz`` the bound on ``|sum r m|`` for a model error ``m = sum_j c_j e_j + rest`` with ``|c_j|
    <= 1`` (the terms are weighted by their bounds) and ``|rest| <= J``: ``sum |a - B beta|`` (what the ridge leaves
    of the terms) plus the smaller of ``sqrt(sum r^2 sum J^2)`` and ``sum J + |beta| . sum |e| J``."""
    n = np.asarray(n, dtype=float)
    a = D[:, :k]
    o = k + k * k
    sw, ew = D[:, o], D[:, o + 1:o + 1 + k]
    sJ, sJ2, eJ = D[:, o + 1 + k], D[:, o + 2 + k], D[:, o + 3 + k:o + 3 + 2 * k]
    if k:
        B = D[:, k:o].reshape(-1, k, k)
        tr = np.trace(B, axis1=1, axis2=2)
        ridge = (1e-9 * tr / k + 1e-300)[:, None, None] * np.eye(k)
        beta = np.linalg.solve(B + ridge, a[:, :, None])[:, :, 0]
        Bb = np.einsum("nij,nj->ni", B, beta)
        num = sw - np.einsum("ni,ni->n", beta, ew)
        den = np.maximum(n - 2.0 * np.einsum("ni,ni->n", beta, a) + np.einsum("ni,ni->n", beta, Bb), 0.0)
        dz = np.abs(a - Bb).sum(axis=1) + np.minimum(np.sqrt(den * sJ2),
                                                    sJ + np.einsum("ni,ni->n", np.abs(beta), eJ))
    else:
        num, den, dz = sw, n + 0.0 * sw, sJ
    ev = np.maximum(np.abs(num) - dz, 0.0)
    ok = den > 1e-6 * n
    return np.where(ok, ev * ev / (2.0 * np.where(ok, den, 1.0)), 0.0)


class CusumTest:
    """Two-sided CUSUM tests of every residual of a filter, whitened by the residual's own noise model, with a dead
    zone of the model-error bound (see the module).

    Parameters
    ----------
    filter : DiscreteResidualFilter
        A numeric residual filter (its ``A, B, C, D`` over ``z = [y; u]``).
    noise : mapping output -> float
        The standard deviation of each measured output's white noise (the model's ``noise``).
    hours : float
        The stated mean time between false alarms of each residual's test, in hours.
    change : float, sequence of float or mapping, optional
        The smallest change of each residual's mean of interest, in the residual's units; or a mapping of residual
        names to that, and of fault names to the fault's smallest size of interest in its own units (through the
        design's DC gains: a residual takes the least change of the faults it sees), leaving the others at the
        default.  The drift is half of its whitened step.  Default: :data:`DEFAULT_CHANGE` times the threshold of
        the per-sample test at the same false-alarm rate (``per_sample``), so that the test is set for faults of
        half the size a threshold on each sample sees.
    window : int, optional
        Samples of a window-limited GLR test beside the CUSUM (Basseville and Nikiforov 1993, sec. 2.4; Lai 1995),
        for a change of unknown size: ``G(t) = max over n <= window of (|sum of the last n w| - sum of their J_w)+^2
        / (2 n)``, at 1 where ``G >= h_glr`` (:func:`glr_threshold`).  The two tests then share the stated rate,
        each at twice the ARL.  Default: the CUSUM alone.
    nuisance : int, optional
        The longest window, samples, of a GLR test with the model-error bound's terms as nuisance parameters (see
        the module): log-spaced windows from :data:`NUISANCE_SHORTEST` samples, in which the change of mean is fitted
        beside each term's unknown coefficient.  Set it to span the changes of the operating point that tell a
        model error from a fault (seconds of a speed profile).  It needs the bound's terms (a monitor with a
        :class:`~fdi_symbolic.modelerror.ModelErrorBound`); without them its windows are those of the plain GLR.
        Its windows join the GLR's threshold.  Default: none.

    Attributes
    ----------
    k, h : numpy.ndarray
        Per residual, the drift and the threshold in whitened units.
    S : numpy.ndarray
        The innovation variances (residual units squared).
    gain : numpy.ndarray
        ``W(1) / sqrt(S)``: a step of the residual's mean of 1 is a step of ``gain`` of the whitened residual.
    jgain : numpy.ndarray
        The l1 norm of each whitening filter's impulse response over ``sqrt(S)`` (what the dead zone multiplies ``J``
        by), and ``memory`` the samples it spans.
    arl0 : float
        The stated ARL in samples.
    sigma, per_sample : numpy.ndarray
        The raw residuals' stationary standard deviations, and the two-sided per-sample threshold with the same
        ARL (``z sigma``).
    change : numpy.ndarray
        The smallest change of each residual's mean the test is set for, in the residual's units.
    h_glr : float
        The GLR's threshold (inf without a window or nuisance windows).
    nuisance_windows : numpy.ndarray
        The windows of the nuisance GLR, samples (empty without ``nuisance``).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> test = CusumTest(f, {"y1": 0.5, "y2": 0.5}, hours=10.0)
    >>> [round(float(h), 2) for h in test.h]
    [5.89, 5.89, 182.35]
    """

    def __init__(self, filter: Any, noise: Mapping[str, float], hours: float,
                 change: Any = None, window: int | None = None, nuisance: int | None = None) -> None:
        from .realize import DiscreteResidualFilter

        if not isinstance(filter, DiscreteResidualFilter) or not filter.numeric:
            raise SimulationError("filter must be a numeric DiscreteResidualFilter (realize(..., params=...))")
        if not isinstance(noise, Mapping):
            raise SimulationError(f"noise must be a mapping output -> standard deviation, got {noise!r}")
        unknown = [k for k in noise if k not in filter.inputs]
        if unknown:
            raise SimulationError(f"noise names signals the filter does not take: {unknown}; expected some of "
                                  f"{list(filter.inputs)}")
        sig = np.zeros(filter.nz)
        for name, v in noise.items():
            sig[list(filter.inputs).index(name)] = _check_positive(v, f"noise[{name!r}]", zero=True)
        if not np.any(sig > 0):
            raise SimulationError("noise must give a positive standard deviation for at least one signal")
        self.hours = _check_positive(hours, "hours")
        if window is not None and (isinstance(window, bool) or not isinstance(window, (int, np.integer))
                                   or not 1 <= int(window) <= MAX_WINDOW):
            raise SimulationError(f"window must be a whole number of samples in 1 ... {MAX_WINDOW}, got {window!r}")
        self.window = None if window is None else int(window)
        if nuisance is not None and (isinstance(nuisance, bool) or not isinstance(nuisance, (int, np.integer))
                                     or not 1 <= int(nuisance) <= MAX_WINDOW):
            raise SimulationError(f"nuisance must be a whole number of samples in 1 ... {MAX_WINDOW}, got {nuisance!r}")
        self.nuisance = None if nuisance is None else int(nuisance)
        self.nuisance_windows = _nuisance_windows(self.nuisance) if self.nuisance else np.zeros(0, dtype=int)
        self.filter = filter
        self.nr, self.Ts = filter.nr, filter.Ts
        self.arl0 = self.hours * 3600.0 / self.Ts
        A, B, C, D = (np.asarray(M, dtype=float) for M in (filter.A, filter.B, filter.C, filter.D))
        cov = np.diag(sig ** 2)
        self._w: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.S, self.gain, self.jgain = np.zeros(self.nr), np.zeros(self.nr), np.zeros(self.nr)
        self.memory, self._tail = np.zeros(self.nr, dtype=int), np.zeros(self.nr)
        names = list(getattr(filter, "residuals", [f"r{i + 1}" for i in range(self.nr)]))
        for i in range(self.nr):
            Aw, K, c, S = _innovations(A, B, C[i:i + 1], D[i:i + 1], cov)
            if not S > 0:
                raise SimulationError(f"residual {names[i]} sees no noise: a sequential test of it needs a declared "
                                      "noise it filters")
            self._w.append((Aw, K[:, 0], c))
            self.S[i] = S
            # W(1) = 1 - c (I - Aw)^-1 K: the innovations' response to a step of the residual
            w1 = 1.0 - float(c @ np.linalg.solve(np.eye(Aw.shape[0]) - Aw, K[:, 0])) if Aw.size else 1.0
            self.gain[i] = w1 / math.sqrt(S)
            l1, n, tail = self._l1(Aw, K, c[None, :])
            self.jgain[i], self.memory[i], self._tail[i] = l1 / math.sqrt(S), n, tail / math.sqrt(S)
        # the raw residuals' stationary standard deviations, and the per-sample test for the same ARL (two-sided)
        from scipy.linalg import solve_discrete_lyapunov
        from scipy.special import ndtri

        X = solve_discrete_lyapunov(A, B @ cov @ B.T) if A.size else np.zeros((0, 0))
        self.sigma = np.sqrt(np.maximum(np.einsum("ik,kl,il->i", C, X, C) + np.einsum("ik,kl,il->i", D, cov, D),
                                        0.0))
        self.per_sample = float(ndtri(1.0 - 0.5 / self.arl0)) * self.sigma
        self.change = self._change(change)
        self.k = np.abs(self.change * self.gain) / 2.0
        # with a GLR beside the CUSUM, each takes half of the false-alarm budget: twice the ARL each
        windows = (self.window or 0) + len(self.nuisance_windows)
        each = self.arl0 if not windows else 2.0 * self.arl0
        self.h = np.array([cusum_threshold(each, float(k)) for k in self.k])
        self.h_glr = math.inf if not windows else glr_threshold(each, windows)

    @staticmethod
    def _l1(Aw: np.ndarray, K: np.ndarray, C: np.ndarray) -> tuple[float, int, float]:
        """``(l1, n, rest)``: the l1 norm of the impulse response of the whitening filter ``1 - C (zI - Aw)^-1 K``
        over its first *n* samples (the memory that holds all but 1e-9 of it, at most :data:`MEMORY` samples) and
        what lies beyond (the computed samples past *n*, and past :data:`MEMORY` a geometric tail at the spectral
        radius)."""
        if Aw.size == 0:
            return 1.0, 1, 0.0
        rho = float(np.max(np.abs(np.linalg.eigvals(Aw))))
        if rho >= 1.0:
            raise SimulationError("the whitening filter of a residual is not stable")
        imp = np.zeros(MEMORY)
        imp[0] = 1.0
        h = np.abs(_apply_tf(_whitening_tf(Aw, K[:, 0], C[0]), imp))
        total = float(h.sum())
        beyond = float(h[-1]) * rho / (1.0 - rho)
        cum = np.cumsum(h)
        n = int(min(np.searchsorted(cum, (1.0 - 1e-9) * total) + 1, MEMORY))
        return float(cum[n - 1]), n, total - float(cum[n - 1]) + beyond

    def _change(self, change: Any) -> np.ndarray:
        names = list(getattr(self.filter, "residuals", [f"r{i + 1}" for i in range(self.nr)]))
        default = DEFAULT_CHANGE * self.per_sample
        if change is None:
            return default
        if isinstance(change, Mapping):
            design = self.filter.design
            faults = list(design.faults) if design is not None else []
            bad = [k for k in change if k not in names and k not in faults]
            if bad:
                raise SimulationError(f"change names {bad}, neither residuals {names} nor faults {faults}")
            out = default.copy()
            by_fault = {k: _check_positive(v, f"change[{k!r}]") for k, v in change.items() if k in faults}
            if by_fault:
                # a fault's smallest size of interest, through each residual's DC gain: the residual's smallest
                # change is the least of those of the faults it sees
                dc = design.fault_gains(design._values(self.filter.params))[0]
                for i in range(self.nr):
                    seen = [size * dc[i, faults.index(f)] for f, size in by_fault.items() if dc[i, faults.index(f)] > 0]
                    if seen:
                        out[i] = min(seen)
            for k, v in change.items():
                if k in names:
                    out[names.index(k)] = _check_positive(v, f"change[{k!r}]")
            return out
        if isinstance(change, (int, float)) and not isinstance(change, bool):
            return np.full(self.nr, _check_positive(change, "change"))
        try:
            vals = [float(v) for v in change]
        except (TypeError, ValueError):
            raise SimulationError(f"change must be a number, one per residual or a mapping, got {change!r}") from None
        if len(vals) != self.nr:
            raise SimulationError(f"change must hold {self.nr} values (one per residual), got {len(vals)}")
        return np.array([_check_positive(v, "change") for v in vals])

    def delay(self, size: Any) -> np.ndarray:
        """The mean detection delay (samples, from the predictor's settled response) of a step of each residual's
        mean by *size* (residual units: a number or one per residual); inf where the whitened step does not exceed
        the drift by a measurable amount.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
        >>> bool(CusumTest(f, {"y1": 0.5, "y2": 0.5}, hours=10.0).delay(0.0)[0] > 1e6)
        True
        """
        size = np.broadcast_to(np.asarray(size, dtype=float), (self.nr,))
        if not np.all(np.isfinite(size)):
            raise SimulationError("size must be finite")
        return np.array([cusum_arl(float(k), float(h), mu=float(abs(s * g)))
                         for k, h, s, g in zip(self.k, self.h, size, self.gain)])

    # ------------------------------------------------------------------ evaluation
    def whiten(self, R: np.ndarray) -> np.ndarray:
        """The whitened residuals (N x nr, unit variance on fault-free data) of residuals *R* from rest (NaN where
        *R* is not finite: such a sample leaves the residual's predictor as it is)."""
        R = np.asarray(R, dtype=float)
        out = np.zeros_like(R)
        for i in range(self.nr):
            out[:, i] = self._whiten_one(i, R[:, i])
        return out

    def _whiten_one(self, i: int, r: np.ndarray) -> np.ndarray:
        ok = np.isfinite(r)            # a non-finite sample leaves the predictor as it is (as the online twin)
        e = np.full(r.shape, np.nan)
        e[ok] = _apply_tf(_whitening_tf(*self._w[i]), r[ok])
        return e / math.sqrt(self.S[i])

    def dead_zone(self, J: np.ndarray | None, n: int) -> np.ndarray:
        """``J_w`` (N x nr): the model-error bound *J* (N x nr, residual units) through the whitening filters (see
        the module); zeros without *J*."""
        if J is None:
            return np.zeros((n, self.nr))
        J = np.asarray(J, dtype=float)
        out = np.zeros_like(J)
        from scipy.ndimage import maximum_filter1d

        for i in range(self.nr):
            m = int(self.memory[i])
            # the largest J over the trailing m samples (the whitening filter's memory), and over all samples so far
            recent = maximum_filter1d(J[:, i], size=m, origin=(m - 1) // 2, mode="nearest") if m > 1 else J[:, i]
            if m > 1 and m % 2 == 0:
                recent = np.maximum(recent, J[:, i])
            since = np.maximum.accumulate(J[:, i])
            out[:, i] = self.jgain[i] * recent + self._tail[i] * since
        return out

    def statistics(self, W: np.ndarray, Jw: np.ndarray, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(g_plus, g_minus)`` (N x nr) of whitened residuals *W* with dead zone *Jw*, from 0 at sample *start*
        (earlier samples, and invalid ones, leave the statistics at 0 and unchanged)."""
        n = W.shape[0]
        gp, gm = np.zeros((n, self.nr)), np.zeros((n, self.nr))
        p, m = np.zeros(self.nr), np.zeros(self.nr)
        cap = CAP * self.h
        for t in range(start, n):
            w = W[t]
            ok = np.isfinite(w)
            wz = np.where(ok, w, 0.0)
            dz = Jw[t] + self.k
            p = np.where(ok, np.minimum(np.maximum(p + wz - dz, 0.0), cap), p)
            m = np.where(ok, np.minimum(np.maximum(m - wz - dz, 0.0), cap), m)
            gp[t], gm[t] = p, m
        return gp, gm

    def glr(self, W: np.ndarray, Jw: np.ndarray, start: int = 0, terms: Sequence[tuple] | None = None) -> np.ndarray:
        """The window-limited GLR statistics ``G`` (N x nr) of whitened residuals *W* (finite) with dead zone *Jw*,
        from sample *start* (zeros without a window, and before *start*); with nuisance windows, the larger of that
        and the nuisance GLR, whose terms are *terms* (per residual ``(E, J_rest)``: the whitened terms, N x k, and
        the rest of the dead zone, N; :meth:`WhitenedBound.batch`), or none (then its windows are the plain
        GLR's)."""
        n = W.shape[0]
        G = np.zeros((n, self.nr))
        if n <= start:
            return G
        if len(self.nuisance_windows):
            for i in range(self.nr):
                E, J = terms[i] if terms is not None else (np.zeros((n, 0)), Jw[:, i])
                G[start:, i] = self._nuisance_batch(W[start:, i], np.asarray(E)[start:], np.asarray(J)[start:])
        if self.window is None:
            return G
        C = np.vstack([np.zeros((1, self.nr)), np.cumsum(W[start:], axis=0)])
        D = np.vstack([np.zeros((1, self.nr)), np.cumsum(Jw[start:], axis=0)])
        m = n - start
        out = np.zeros((m, self.nr))
        for lag in range(1, min(self.window, m) + 1):
            ev = np.maximum(np.abs(C[lag:] - C[:-lag]) - (D[lag:] - D[:-lag]), 0.0)
            out[lag - 1:] = np.maximum(out[lag - 1:], ev * ev / (2.0 * lag))
        G[start:] = np.maximum(G[start:], out)
        return G

    def _nuisance_batch(self, w: np.ndarray, E: np.ndarray, J: np.ndarray) -> np.ndarray:
        """The nuisance GLR of one residual over a record (samples *w*, terms *E*, rest of the dead zone *J*)."""
        n, k = E.shape
        out = np.zeros(n)
        C = np.concatenate([np.zeros((1, 3 * k + k * k + 3)), np.cumsum(_nuisance_vectors(w, E, J), axis=0)])
        for L in self.nuisance_windows:
            if L > n:
                break
            out[L - 1:] = np.maximum(out[L - 1:], _nuisance_glr(C[L:] - C[:-L], k, int(L)))
        return out

    def evaluate(self, W: np.ndarray, Jw: np.ndarray, start: int = 0,
                 terms: Sequence[tuple] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(g, g_cusum)`` (N x nr) of whitened residuals *W* (finite) with dead zone *Jw* from sample *start*:
        the larger of the CUSUM over ``h`` and the GLR over ``h_glr`` (a residual is at 1 from 1 on), and the
        CUSUM's part alone (whose last zero before a crossing dates the change); *terms* as for :meth:`glr`."""
        gp, gm = self.statistics(W, Jw, start)
        gc = np.maximum(gp, gm) / self.h
        if not math.isfinite(self.h_glr):
            return gc, gc
        return np.maximum(gc, self.glr(W, Jw, start, terms) / self.h_glr), gc

    def run(self, R: np.ndarray, J: np.ndarray | None = None, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(fired, g)``: per sample and residual, 1 where the two-sided test is at or above its threshold, and the
        larger of ``g+`` and ``g-`` over ``h`` (the statistic in units of its threshold; with a window, the larger of
        that and the GLR over ``h_glr``), for residuals *R* (N x nr) and the model-error bound *J* (N x nr, or
        None), started at sample *start*.  A sample with a non-finite residual changes nothing, fires nothing and
        keeps the last ``g``."""
        R = np.asarray(R, dtype=float)
        if R.ndim != 2 or R.shape[1] != self.nr:
            raise SimulationError(f"R must be an N x {self.nr} array of residuals, got shape {R.shape}")
        ok = np.all(np.isfinite(R), axis=1)      # a sample with a non-finite residual changes nothing
        keep = np.flatnonzero(ok)
        Jw = self.dead_zone(None if J is None else np.asarray(J, dtype=float)[keep], keep.size)
        gk, _ = self.evaluate(self.whiten(R[keep]), Jw, int(np.count_nonzero(ok[:start])))
        g = _held_rows(ok, gk, 0.0)
        return ((g >= 1.0) & ok[:, None]).astype(np.int8), g

    def online(self) -> _CusumState:
        """A streaming twin of :meth:`statistics`: ``update(r, jw, active)`` per sample (residuals, the dead zone
        in whitened units) returns the fired flags and ``g / h``."""
        return _CusumState(self)

    def zone(self, upper: Any) -> WhitenedBound | None:
        """The whitened dead zone of a model-error bound *upper* (a :class:`WhitenedBound` for a
        :class:`~fdi_symbolic.modelerror.ModelErrorBound`; None for anything else, whose ``J`` per sample goes
        through :meth:`dead_zone`)."""
        if upper is not None and getattr(upper, "uses_outputs", False) and not getattr(upper, "scheduled", False):
            return WhitenedBound(self, upper)
        return None


class WhitenedBound:
    """The model-error bound of a :class:`CusumTest`'s whitened residuals: ``J_w(t)`` per residual, in standard
    deviations of the whitened residual.

    ``J(t) = offset + sum_j w_j |phi_j(t)|`` bounds the residual's fault-free model-error part ``m = sum_j c_j
    phi_j + (offset part)`` with ``|c_j| <= w_j`` (:class:`~fdi_symbolic.modelerror.ModelErrorBound`); the whitening
    filter ``F`` is linear, so ``|F m| <= sum_j w_j |F phi_j| + (the offset part through F)``: the bound's own
    filtered signals are whitened, term by term, which is as tight as the bound itself (the worst case over every
    signal bounded by J, the l1 norm of F times J, is 1e5 times larger on the servo's sensor comparison, whose
    whitening filter boosts what the noise lacks at high frequencies).  The offset terms go through ``F`` as the
    filters ``s^j / dhat`` they are; the zero-order-hold discretization constant (an arbitrary input sequence) takes
    the l1 norm of ``F``.  Any other bound ``J`` (an array per sample) takes the l1 norm of ``F`` times the largest J
    over ``F``'s memory (:meth:`CusumTest.dead_zone`).

    Parameters
    ----------
    test : CusumTest
        The tests whose whitening filters the bound goes through.
    bound : ModelErrorBound
        The model-error bound of the same filter.

    Attributes
    ----------
    offset : numpy.ndarray
        The constant part of ``J_w`` per residual (the offset terms through the whitening filter, the discretization
        constant times its l1 norm).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> from fdi_symbolic.modelerror import ModelErrorBound
    >>> m = TransferMatrixModel.from_file("models/servo_physical.toml")
    >>> d = design_structured_residuals(m, normalize="paper")
    >>> f = realize(d, params=m.nominal, Ts=0.001)
    >>> zone = WhitenedBound(CusumTest(f, m.noise, hours=30.0), ModelErrorBound(d, 0.001, plant="tustin"))
    >>> [round(float(v), 2) for v in zone.offset]     # J's constant part (the friction PWM's +-0.0005), in sigmas
    [8.75, 8.25, 0.06]
    """

    def __init__(self, test: CusumTest, bound: Any) -> None:
        from scipy.signal import sosfilt

        from .numerics import tustin_sos

        if bound.C.shape[0] != bound.weights.shape[1] or bound.weights.shape[0] != test.nr:
            raise SimulationError(f"the bound has {bound.weights.shape[0]} residuals, the test {test.nr}")
        self.test, self.bound = test, bound
        self.terms = [np.flatnonzero(bound.weights[i] > 0) for i in range(test.nr)]
        # the terms the nuisance GLR fits: the filtered signals (not the discretization taps), at most NUISANCE_TERMS
        nsos = len(getattr(bound, "_sos", ()))
        self.fitted = []
        for cols in self.terms:
            keep = np.zeros(len(cols), dtype=bool)
            keep[np.flatnonzero(cols < nsos)[:NUISANCE_TERMS]] = True
            self.fitted.append(keep)
        self.tf = [_whitening_tf(*w) for w in test._w]
        off = np.zeros(test.nr)
        imp = np.zeros(MEMORY)
        imp[0] = 1.0
        for i, amp, num, den in bound._offset_terms:
            h = sosfilt(tustin_sos(num, den, test.Ts)[0], imp) if len(den) > 1 else imp * float(num[-1] / den[-1])
            off[i] += amp * float(np.sum(np.abs(_apply_tf(self.tf[i], h))))
        disc = getattr(bound, "discretization", np.zeros(test.nr))
        self.offset = off / np.sqrt(test.S) + test.jgain * disc

    def batch(self, Z: np.ndarray, signed: bool = False) -> Any:
        """``J_w`` (N x nr) for a record ``Z`` (the bound's input), from rest; with *signed*, ``(J_w, terms)``,
        *terms* per residual ``(E, J_rest)``: the whitened terms the nuisance GLR fits times their bounds (N x k,
        signed; at most :data:`NUISANCE_TERMS`, not the discretization taps) and the rest of its dead zone (N: the
        constant :attr:`offset` and the other terms), what :meth:`CusumTest.glr`'s nuisance windows take."""
        phi = self.bound.phi(Z)
        n = phi.shape[0]
        out = np.tile(self.offset, (n, 1))
        terms = []
        for i, cols in enumerate(self.terms):
            E, rest = np.zeros((n, 0)), np.full(n, self.offset[i])
            if len(cols):
                e = _apply_tf(self.tf[i], phi[:, cols])          # every term of residual i through its whitening
                Ea = e * (self.bound.weights[i, cols] / math.sqrt(self.test.S[i]))
                out[:, i] += np.abs(Ea).sum(axis=1)
                E = Ea[:, self.fitted[i]]
                rest = rest + np.abs(Ea[:, ~self.fitted[i]]).sum(axis=1)
            terms.append((E, rest))
        return (out, terms) if signed else out

    def online(self) -> _WhitenedBoundState:
        return _WhitenedBoundState(self)


class _WhitenedBoundState:
    def __init__(self, wb: WhitenedBound) -> None:
        self.wb = wb
        self.state = wb.bound.online()
        # per residual: the whitening predictor's state of every term, one column each
        self.x = [np.zeros((wb.test._w[i][0].shape[0], len(cols))) for i, cols in enumerate(wb.terms)]
        self.w = [wb.bound.weights[i, cols] / math.sqrt(wb.test.S[i]) for i, cols in enumerate(wb.terms)]
        #: per residual, the last sample's whitened terms times their bounds and the rest of the dead zone
        self.terms: list[tuple[np.ndarray, float]] = [(np.zeros(int(np.count_nonzero(wb.fitted[i]))),
                                                       float(wb.offset[i])) for i in range(len(wb.terms))]

    def update(self, z: Sequence[float]) -> np.ndarray:
        wb = self.wb
        phi = self.state.phi(z)
        out = wb.offset.copy()
        for i, cols in enumerate(wb.terms):
            if not len(cols):
                continue
            Aw, K, c = wb.test._w[i]
            v = phi[cols]
            X = self.x[i]
            if X.shape[0]:
                e = v - c @ X
                self.x[i] = Aw @ X + np.outer(K, v)
            else:
                e = v
            e = self.w[i] * e
            a = np.abs(e)
            keep = wb.fitted[i]
            self.terms[i] = (e[keep], float(wb.offset[i]) + float(a[~keep].sum()))
            out[i] += float(a.sum())
        return out


def _whitening_tf(Aw: np.ndarray, K: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``e = r - c x``, ``x+ = Aw x + K r`` as a transfer function (None: the identity)."""
    from scipy.signal import ss2tf

    if Aw.size == 0:
        return None
    num, den = ss2tf(Aw, K[:, None], -c[None, :], np.array([[1.0]]))
    return num[0], den


def _apply_tf(tf: tuple[np.ndarray, np.ndarray] | None, x: np.ndarray) -> np.ndarray:
    """*tf* applied from rest along the first axis of *x* (samples)."""
    from scipy.signal import lfilter

    return x.copy() if tf is None else lfilter(tf[0], tf[1], x, axis=0)


class _CusumState:
    """The per-sample state of a :class:`CusumTest` (whitening predictors and statistics); ``update(r, jw)`` takes
    the dead zone in whitened units (a :class:`WhitenedBound`'s, or :meth:`_GenericZone.update`'s)."""

    def __init__(self, test: CusumTest) -> None:
        self.t = test
        self.x = [np.zeros(Aw.shape[0]) for Aw, _, _ in test._w]
        self.p = np.zeros(test.nr)
        self.m = np.zeros(test.nr)
        self.cusum = np.zeros(test.nr)           # the CUSUM's part of g (its zeros date a change)
        M = test.window or 1
        self.hist = [deque(maxlen=M) for _ in range(test.nr)]      # the last increments and dead zones (GLR)
        # the nuisance GLR: per residual the running sums (:func:`_nuisance_vectors`), a ring of their past values
        # (the sums before each of the last samples) and the samples summed
        size = int(test.nuisance_windows[-1]) + 1 if len(test.nuisance_windows) else 0
        self.sums: list[np.ndarray | None] = [None] * test.nr
        self.ring: list[np.ndarray | None] = [None] * test.nr
        self.count = np.zeros(test.nr, dtype=int)
        self._size = size
        self.G = np.zeros(test.nr)
        #: the last sample's whitened residuals (NaN where it was not finite)
        self.w = np.full(test.nr, np.nan)

    def _nuisance(self, i: int, w: float, e: np.ndarray, j: float) -> float:
        k = e.size
        v = _nuisance_vectors(np.array([w]), e[None, :], np.array([j]))[0]
        if self.sums[i] is None:
            self.sums[i] = np.zeros(v.size)
            self.ring[i] = np.zeros((self._size, v.size))
        self.sums[i] = self.sums[i] + v
        self.count[i] += 1
        n = int(self.count[i])
        self.ring[i][n % self._size] = self.sums[i]
        L = self.t.nuisance_windows[self.t.nuisance_windows <= n]
        if not L.size:
            return 0.0
        D = self.sums[i][None, :] - self.ring[i][(n - L) % self._size]
        return float(np.max(_nuisance_glr(D, k, L)))

    def update(self, r: Sequence[float], jw: Sequence[float] | None = None, active: bool = True,
               terms: Sequence[tuple] | None = None) -> tuple[tuple[int, ...], np.ndarray]:
        """One sample: residuals *r*, the dead zone *jw* (whitened), whether the test runs (after the mask), and
        for the nuisance GLR the bound's terms per residual ``(e, j_rest)`` (None: none, its windows then the plain
        GLR's); returns the fired flags and ``g``."""
        t = self.t
        self.w[:] = np.nan
        for i, (Aw, K, c) in enumerate(t._w):
            v = float(r[i])
            if not math.isfinite(v):
                continue
            x = self.x[i]
            e = v - float(c @ x) if x.size else v
            if x.size:
                self.x[i] = Aw @ x + K * v
            w = e / math.sqrt(t.S[i])
            self.w[i] = w
            if active:
                j = 0.0 if jw is None else float(jw[i])
                cap = CAP * t.h[i]
                self.p[i] = min(max(0.0, self.p[i] + w - j - t.k[i]), cap)
                self.m[i] = min(max(0.0, self.m[i] - w - j - t.k[i]), cap)
                if t.window is not None:
                    self.hist[i].append((w, j))
                if self._size:
                    e, jr = terms[i] if terms is not None else (np.zeros(0), j)
                    self.G[i] = self._nuisance(i, w, np.asarray(e, dtype=float), float(jr))
        g = np.maximum(self.p, self.m) / t.h
        self.cusum = g
        if self._size:
            g = np.maximum(g, self.G / t.h_glr)
        if t.window is not None:
            G = np.zeros(t.nr)
            for i, hist in enumerate(self.hist):
                sw = sj = 0.0
                for n, (w, j) in enumerate(reversed(hist), start=1):
                    sw += w
                    sj += j
                    ev = max(abs(sw) - sj, 0.0)
                    G[i] = max(G[i], ev * ev / (2.0 * n))
            g = np.maximum(g, G / t.h_glr)
        return tuple(int(v >= 1.0) for v in g), g


class _GenericZone:
    """The online twin of :meth:`CusumTest.dead_zone` for a bound given per sample in residual units."""

    def __init__(self, test: CusumTest) -> None:
        self.t = test
        self.hist: list[deque] = [deque(maxlen=max(int(n), 1)) for n in test.memory]
        self.since = np.zeros(test.nr)

    def update(self, J: Sequence[float]) -> np.ndarray:
        t = self.t
        out = np.zeros(t.nr)
        for i in range(t.nr):
            j = float(J[i])
            self.hist[i].append(j)
            self.since[i] = max(self.since[i], j)
            out[i] = t.jgain[i] * max(self.hist[i]) + t._tail[i] * self.since[i]
        return out
