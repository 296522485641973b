"""Identification of the servo's linear model from a record (``fdi_symbolic.servo.identification``)."""

import pytest

from fdi_symbolic.servo import ServoParams, identification_run, identify


def test_identification_recovers_the_linear_model():
    """Output-error fit on reference steps (10-50 rpm): K, T within a few % of the physics, u0 = friction PWM."""
    p = ServoParams()
    m = identify(identification_run(duration=40.0))
    assert m.K2 == pytest.approx(p.steady_gain_rpm(), rel=0.03)
    assert m.T2 == pytest.approx(p.time_constant(), rel=0.05)
    assert m.K1 == pytest.approx(p.steady_gain_rpm(), rel=0.03)
    assert m.T1 == pytest.approx(p.time_constant(), rel=0.08)       # the encoder window adds a small lag
    assert m.u0 == pytest.approx(p.friction_offset(), rel=0.05)
