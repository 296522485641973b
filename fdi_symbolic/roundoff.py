"""Floating-point transfer matrices made exact without turning round-off into structure.

A transfer function that went through floating-point arithmetic (python-control's ``ss2tf``, a fit, a text export)
carries round-off: a numerator that should be constant gets ``1e-17 s^2`` and ``1e-16 s`` terms, a pole and a zero
that should cancel differ in the 12th digit.  Read exactly, each of those is structure: a higher degree, an extra
pole, residuals of higher order with coefficients of twenty digits.  :func:`clean_transfer_matrix` removes them with
a stated relative tolerance ``tol``:

1. time is scaled by ``w0``, the geometric mean of the magnitudes of all non-zero poles, so that coefficients of
   different powers of ``s`` compare; a coefficient below ``tol`` times the largest of its polynomial is zero;
2. a zero and a pole of one entry closer than ``sqrt(tol)`` (relative to ``max(|p|, w0)``) cancel (a perturbed
   double root moves by about the square root of the perturbation);
3. every coefficient becomes the simplest rational within ``tol`` of it (the first continued-fraction convergent
   that close, the denominator made monic first), so that ``0.0592592592592593`` is ``8/135`` again and the exact
   relations between the entries of a physical model (a mass balance, a shared denominator) hold again exactly.

:func:`mcmillan_degree` estimates the McMillan degree (the order of a minimal realization) of a numeric transfer
matrix from the rank of the block Hankel matrix of its Markov parameters: the design warns when a residual's order
exceeds it, a sign that round-off became structure.

Examples
--------
>>> import numpy as np
>>> entries = [[(np.array([2.8e-16, 1e-15, 0.0593]), np.array([1.0, 1.4, 0.4533, 0.01778]))]]
>>> [str(c) for c in clean_transfer_matrix(entries)[0][0][0]]     # the spurious s^2 and s terms are gone
['593/10000']
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from .errors import ModelError

__all__ = ["clean_transfer_matrix", "mcmillan_degree", "DEFAULT_TOL", "simplest_rational"]

#: relative tolerance of :func:`clean_transfer_matrix` (coefficients; poles and zeros cancel within its square root)
DEFAULT_TOL = 1e-9

Entry = tuple[np.ndarray, np.ndarray]


def _w0(entries: Sequence[Sequence[Entry]]) -> float:
    mags = [abs(r) for row in entries for _, den in row for r in (np.roots(den) if den.size > 1 else [])]
    mags = [m for m in mags if m > 0]
    return float(math.exp(np.mean(np.log(mags)))) if mags else 1.0


def _strip(c: np.ndarray, w0: float, tol: float) -> np.ndarray:
    """Zero the coefficients below tol x the largest (with s scaled by w0), then drop leading zeros."""
    c = np.asarray(c, dtype=float).copy()
    scaled = np.abs(c) * w0 ** np.arange(c.size - 1, -1, -1)
    if scaled.max() == 0:
        return np.zeros(1)
    c[scaled <= tol * scaled.max()] = 0.0
    nz = np.flatnonzero(c)
    return c[nz[0]:] if nz.size else np.zeros(1)


def simplest_rational(x: float, tol: float) -> Fraction:
    """The first continued-fraction convergent of *x* within relative *tol*: the shortest fraction that a float
    written from it stands for.

    Parameters
    ----------
    x : float
        The number.
    tol : float
        Relative tolerance: the result ``q`` has ``|q - x| <= tol |x|``.

    Returns
    -------
    fractions.Fraction

    Examples
    --------
    >>> simplest_rational(0.0592592592592593, 1e-9), simplest_rational(-0.011111111111111112, 1e-9)
    (Fraction(8, 135), Fraction(-1, 90))
    """
    if x == 0:
        return Fraction(0)
    target = Fraction(x)
    p0, q0, p1, q1 = 0, 1, 1, 0
    rest = target
    while True:
        a = math.floor(rest)
        p0, q0, p1, q1 = p1, q1, a * p1 + p0, a * q1 + q0
        approx = Fraction(p1, q1)
        if abs(approx - target) <= tol * abs(target) or approx == target:
            return approx
        rest = 1 / (rest - a)


def _factor_of(r: complex) -> np.ndarray:
    return np.array([1.0, -r.real]) if r.imag == 0 else np.array([1.0, -2 * r.real, abs(r) ** 2])


def clean_transfer_matrix(entries: Sequence[Sequence[Entry]], tol: float = DEFAULT_TOL
                          ) -> list[list[tuple[list[Fraction], list[Fraction], bool] | None]]:
    """Clean a matrix of float ``(num, den)`` coefficient arrays (highest power first), see the module.

    Parameters
    ----------
    entries : sequence of sequences of (numpy.ndarray, numpy.ndarray)
        The matrix, row by row: each entry a float ``(num, den)`` pair of coefficient arrays, highest power first.
    tol : float, default DEFAULT_TOL (1e-9)
        Relative tolerance in (0, 0.01): coefficients below it are zero, poles and zeros cancel within its root.

    Returns
    -------
    list of lists of (list of Fraction, list of Fraction, bool) or None
        Per entry, ``None`` for a zero entry, else ``(num, den, changed)``: exact coefficients (fractions,
        highest power first) and whether a coefficient was dropped or a pole cancelled.

    Examples
    --------
    >>> import numpy as np
    >>> num, den, changed = clean_transfer_matrix([[(np.array([1.0, 2.0000000001]), np.array([1.0, 5.0, 6.0]))]])[0][0]
    >>> [str(c) for c in num], [str(c) for c in den], changed     # (s + 2) cancelled within sqrt(tol)
    (['1'], ['1', '3'], True)
    """
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0 < tol < 1e-2:
        raise ModelError(f"tol must be a number in (0, 0.01), got {tol!r}")
    w0 = _w0(entries)
    rtol = math.sqrt(tol)
    out = []
    for row in entries:
        orow = []
        for num, den in row:
            n, d = _strip(num, w0, tol), _strip(den, w0, tol)
            if not n.any():
                orow.append(None)
                continue
            a, b = np.trim_zeros(np.asarray(num, float), "f"), np.trim_zeros(np.asarray(den, float), "f")
            changed = n.size != a.size or d.size != b.size or bool(np.any(n != a)) or bool(np.any(d != b))
            zeros = [complex(z) for z in (np.roots(n) if n.size > 1 else []) if complex(z).imag >= 0]
            for z in zeros:                 # cancel near pole/zero pairs (one of each conjugate pair)
                poles = np.roots(d) if d.size > 1 else np.array([])
                if not poles.size:
                    break
                p = complex(poles[np.argmin(np.abs(poles - z))])
                if abs(p - z) <= rtol * max(abs(p), w0) and (p.imag == 0) == (abs(z.imag) <= rtol * max(abs(z), w0)):
                    fz = _factor_of(z if p.imag else complex(z.real, 0))
                    fp = _factor_of(p)
                    n, d = np.polydiv(n, fz)[0], np.polydiv(d, fp)[0]
                    changed = True
            n, d = n / d[0], d / d[0]               # monic denominators: coefficients on one scale for every entry
            orow.append(([simplest_rational(float(c), tol) for c in n], [simplest_rational(float(c), tol) for c in d], changed))
        out.append(orow)
    return out


def _markov(num: np.ndarray, den: np.ndarray, count: int, w0: float) -> np.ndarray:
    """Markov parameters h_1 ... h_count of num/den (proper) in the time scale of w0."""
    N = den.size - 1
    n = np.zeros(N + 1)
    n[N + 1 - num.size:] = num
    d = den / den[0]
    n = n / den[0]
    h = np.zeros(count + 1)
    h[0] = n[0]
    for j in range(1, count + 1):
        acc = n[j] if j <= N else 0.0
        for i in range(1, min(j, N) + 1):
            acc -= d[i] * h[j - i]
        h[j] = acc
    return h[1:] / w0 ** np.arange(1, count + 1)


def mcmillan_degree(entries: Sequence[Sequence[Entry]], tol: float = 1e-8) -> int:
    """The numerical McMillan degree of a proper matrix of ``(num, den)`` float arrays: the rank (singular values
    above *tol* times the largest) of its block Hankel matrix of Markov parameters, in the time scale ``w0``.

    Parameters
    ----------
    entries : sequence of sequences of (numpy.ndarray, numpy.ndarray)
        The proper matrix, row by row: each entry a float ``(num, den)`` pair, highest power first.
    tol : float, default 1e-8
        Singular values above *tol* times the largest count towards the rank.

    Returns
    -------
    int
        The estimated McMillan degree (0 for an empty or zero matrix).

    Examples
    --------
    >>> import numpy as np
    >>> one = (np.array([1.0]), np.array([1.0, 1.0]))
    >>> mcmillan_degree([[one], [one]])                  # [1; 1]/(s+1): one state
    1
    """
    ny, nu = len(entries), len(entries[0]) if entries else 0
    if not ny or not nu:
        return 0
    w0 = _w0(entries)
    K = sum(max(den.size - 1 for num, den in (entries[i][j] for i in range(ny))) for j in range(nu))
    K = max(1, min(K, 60))
    h = np.zeros((2 * K, ny, nu))
    for i in range(ny):
        for j in range(nu):
            num, den = entries[i][j]
            if np.any(num):
                h[:, i, j] = _markov(np.asarray(num, float), np.asarray(den, float), 2 * K, w0)
    H = np.block([[h[a + b] for b in range(K)] for a in range(K)])
    sv = np.linalg.svd(H, compute_uv=False)
    return int(np.sum(sv > tol * sv[0])) if sv.size and sv[0] > 0 else 0
