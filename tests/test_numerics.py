"""Numerics (``fdi_symbolic.numerics``): Tustin images of polynomials against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from fdi_symbolic.errors import ModelError, SimulationError
from fdi_symbolic.numerics import SAMPLE_TIME_RANGE, check_sample_time
from fdi_symbolic.numerics import tustin_tf as _tustin_tf


def test_tustin_of_polynomials_matches_scipy_where_scipy_is_accurate():
    b, a = np.array([2.0, 1.0]), np.array([1.0, 3.0, 2.0])
    bd, ad, _ = cont2discrete((b, a), 0.01, method="bilinear")
    ours = _tustin_tf(b, a, 0.01)
    assert np.allclose(ours[0], np.ravel(bd)) and np.allclose(ours[1], np.ravel(ad))
    # and keeps a tiny numerator that scipy's state-space round trip loses
    tiny = _tustin_tf(np.array([-1.2e14]), np.array([8.9e24, 2.3e25, 1.4e25]), 1e-3)
    assert tiny[0].sum() / tiny[1].sum() == pytest.approx(-1.2e14 / 1.4e25, rel=1e-6)


def test_one_sample_time_range_with_the_culprit_and_the_range_in_the_message():
    lo, hi = SAMPLE_TIME_RANGE
    assert (lo, hi) == (1e-9, 1e5)
    assert check_sample_time(lo) == lo and check_sample_time(hi) == hi and check_sample_time(1) == 1.0
    for bad in (0.0, -1e-3, lo / 2, hi * 2, float("nan"), float("inf"), True, "0.001", None):
        with pytest.raises(SimulationError, match=r"^Ts must be a sample time in 1e-9 \.\.\. 1e5 s .*, got "):
            check_sample_time(bad)
    with pytest.raises(ModelError, match=r"^m.toml: \[runtime\] Ts must be a sample time .*, got 0.0$"):
        check_sample_time(0.0, where="m.toml: [runtime] Ts", error=ModelError)


def test_one_discrete_stability_test():
    from fdi_symbolic.numerics import schur_stable, spectral_radius

    assert spectral_radius(np.diag([0.5, -0.99])) == pytest.approx(0.99) and spectral_radius(np.zeros((0, 0))) == 0.0
    assert schur_stable(np.diag([0.5, -0.99])) and schur_stable(np.zeros((0, 0)))
    assert not schur_stable([[0.0, 1.0], [-1.0, 0.0]])                     # poles on the unit circle
    assert not schur_stable(np.diag([0.5, 1.01])) and not schur_stable([[np.inf]])


def test_one_routh_test_exact_on_float_coefficients():
    import sympy as sp

    from fdi_symbolic.polyalg import routh_hurwitz

    rng = np.random.default_rng(1)
    for _ in range(200):
        roots = rng.normal(size=rng.integers(1, 7)) * 10 ** rng.uniform(-2, 2) - 0.05
        c = np.poly(roots)
        assert routh_hurwitz([sp.Rational(float(v)) for v in c]) is bool(np.all(roots < 0))
    assert routh_hurwitz([1, 1, 0]) is False and routh_hurwitz([1, 0, 1]) is False     # a root at 0, roots +-j
