"""Thresholds (``fdi_symbolic.thresholds``): from sensor noise and a stated false-alarm rate, steady-state
model-error bounds over the declared parameter box, and the smallest detectable faults.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as sig

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import DesignError, SimulationError
from fdi_symbolic.modelerror import steady_state_error_bound
from fdi_symbolic.thresholds import (
    estimate_noise,
    minimal_detectable_faults,
    noise_gains,
    noise_thresholds,
    residual_noise_std,
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def servo():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    return m, d, realize(d, params=m.nominal, Ts=1e-3)


@pytest.fixture(scope="module")
def physical():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    d = design_structured_residuals(m, normalize="paper")
    return m, d, realize(d, params=m.nominal, Ts=1e-3)


def test_noise_gains_equal_the_impulse_response_energy(servo):
    """H2 norm from the Lyapunov equation = sqrt(sum of squared impulse-response samples) (scipy dimpulse)."""
    _, _, f = servo
    g = noise_gains(f)
    for j in range(2):
        _, (h,) = sig.dimpulse((f.A, f.B[:, j:j + 1], f.C, f.D[:, j:j + 1], f.Ts), n=40000)
        assert np.allclose(g[:, j], np.sqrt(np.sum(h ** 2, axis=0)), rtol=1e-6)


def test_residual_noise_std_matches_simulation(servo):
    _, _, f = servo
    rng = np.random.default_rng(1)
    n = 200_000
    Z = np.column_stack([0.21 * rng.standard_normal(n), 0.2 * rng.standard_normal(n), np.zeros(n)])
    R = f.simulate(Z)[5000:]
    assert np.allclose(R.std(axis=0), residual_noise_std(f, {"y1": 0.21, "y2": 0.2}), rtol=0.03)


def test_stated_false_alarm_rate_holds(servo):
    """At a stated 3600 false alarms per hour (one per second), 200 s of noise gives at most about 200 onsets."""
    _, _, f = servo
    th = noise_thresholds(f, [0.21, 0.2], false_alarms_per_hour=3600.0)
    rng = np.random.default_rng(2)
    n = 200_000
    Z = np.column_stack([0.21 * rng.standard_normal(n), 0.2 * rng.standard_normal(n), np.zeros(n)])
    R = f.simulate(Z)[5000:]
    alarm = np.any(np.abs(R) > th, axis=1)
    onsets = int(np.sum(np.diff(alarm.astype(int)) == 1))
    hours = len(R) * f.Ts / 3600.0
    assert onsets / hours <= 3600.0 * 1.2            # the bound, with room for the sampling spread
    assert onsets > 0                               # and not absurdly conservative at this rate
    lower = noise_thresholds(f, [0.21, 0.2], false_alarms_per_hour=0.01)
    assert np.all(lower > th)


def test_estimate_noise_ignores_steps_and_ramps():
    rng = np.random.default_rng(3)
    t = np.arange(50_000) * 1e-3
    ref = 10 + 40 * (t > 10) - 20 * (t > 30) + 2 * t
    Y = np.column_stack([ref + 0.3 * rng.standard_normal(t.size), ref + 0.05 * rng.standard_normal(t.size)])
    s = estimate_noise(Y, ["a", "b"])
    assert s["a"] == pytest.approx(0.3, rel=0.03) and s["b"] == pytest.approx(0.05, rel=0.03)


def test_steady_state_error_bound_lumped_servo(servo):
    """r1 = y2 - G2(K2_0) u: at steady state (K2 - K2_0) u, so the bound is exactly 0.1 K2_0 u for +-10 %."""
    m, _, _ = servo
    m2 = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    m2.declare_uncertainty(parameters={"K2": 0.1, "T2": 0.3})
    d = design_structured_residuals(m2, normalize="paper")
    b = steady_state_error_bound(d, {"u": 0.01})
    assert b[0] == pytest.approx(0.1 * m.nominal["K2"] * 0.01, rel=1e-9)
    assert b[1] == 0.0                               # r2 uses the encoder channel only
    assert np.all(steady_state_error_bound(d, [0.0]) == 0)  # no input, no model error at steady state


def test_steady_state_error_bound_covers_random_plants(physical):
    """Soundness spot check: 2000 random plants in the physical model's box never exceed the bound."""
    from fdi_symbolic.uncertainty import model_error_response

    m, d, _ = physical
    u = 0.01
    bound = steady_state_error_bound(d, [u])
    resp = model_error_response(d).subs(m.s, 0)
    syms = [m.parameter(k) for k in m.parameter_bounds]
    import sympy as sp

    rest = {m.parameter(k): v for k, v in m.nominal.items() if k not in m.parameter_bounds}
    f = sp.lambdify(syms, list(resp.subs(rest) * u), "numpy")
    rng = np.random.default_rng(4)
    lo = np.array([m.parameter_bounds[p.name][0] for p in syms])
    hi = np.array([m.parameter_bounds[p.name][1] for p in syms])
    for theta in rng.uniform(lo, hi, size=(2000, len(syms))):
        assert np.all(np.abs(np.array(f(*theta), dtype=float)) <= bound * (1 + 1e-12) + 1e-15)


def test_sensor_comparison_bound_comes_from_the_tacho_gain_only(physical):
    m, d, _ = physical
    b = steady_state_error_bound(d, [0.01])
    exact = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    exact.parameter_bounds.pop("gt")                 # the same plant with an exact tacho gain
    exact.input_offsets.clear()
    b_exact = steady_state_error_bound(design_structured_residuals(exact, normalize="paper"), [0.01])
    assert b[2] > 0 and b_exact[2] == 0.0            # J, b, k errors never reach r3
    assert b_exact[0] > 0 and b_exact[1] > 0         # they do reach the model residuals


def test_minimal_detectable_faults(servo):
    _, d, _ = servo
    t = minimal_detectable_faults(d, [2.0, 3.0, 500.0])
    K = d.model.nominal["K1"]
    assert t["f_y2"]["r1"] == pytest.approx(2.0) and t["f_y2"]["r3"] == pytest.approx(500.0 / K)
    assert t["f_y2"]["r2"] == math.inf               # r2 is blind to the tacho
    assert t["f_y2"]["isolate"] == pytest.approx(2.0)
    assert t["f_u"]["r1"] == pytest.approx(2.0 / K)  # the actuator fault enters through G


@pytest.mark.parametrize("call, match", [
    (lambda f, d: noise_gains("filter"), "DiscreteResidualFilter"),
    (lambda f, d: residual_noise_std(f, [0.1]), "for 2 outputs"),
    (lambda f, d: residual_noise_std(f, {"y1": 0.1}), "no noise level for outputs"),
    (lambda f, d: residual_noise_std(f, {"y1": 0.1, "y2": 0.1, "y9": 1}), "unknown outputs"),
    (lambda f, d: residual_noise_std(f, [0.1, -1.0]), ">= 0"),
    (lambda f, d: residual_noise_std(f, [0.1, "a"]), "numbers"),
    (lambda f, d: noise_thresholds(f, [0.1, 0.1], 0.0), "positive number"),
    (lambda f, d: noise_thresholds(f, [0.1, 0.1], float("inf")), "positive number"),
    (lambda f, d: estimate_noise([[1.0, 2.0]] * 5), "N >= 10"),
    (lambda f, d: estimate_noise(np.full((20, 1), np.nan)), "NaN"),
    (lambda f, d: estimate_noise([["a"]] * 20), "numbers"),
    (lambda f, d: steady_state_error_bound(d, [1.0, 2.0]), "for 1 inputs"),
    (lambda f, d: steady_state_error_bound(d, {"w": 1.0}), "unknown inputs"),
    (lambda f, d: steady_state_error_bound(d, [float("nan")]), "finite"),
    (lambda f, d: minimal_detectable_faults(d, [1.0, 1.0]), "3 positive finite"),
    (lambda f, d: minimal_detectable_faults(d, [1.0, 1.0, 0.0]), "3 positive finite"),
])
def test_bad_threshold_arguments(servo, call, match):
    _, d, f = servo
    with pytest.raises((SimulationError, DesignError), match=match):
        call(f, d)


def test_cli_uncertainty_table(capsys):
    from fdi_symbolic.cli import main

    assert main(["design", str(ROOT / "models" / "servo_physical.toml"), "--uncertainty", "--operating-point",
                 "u=0.0136", "--Ts", "0.001", "--false-alarms", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "declared parameter box: J in [0.00099, 0.00121]" in out
    robust = out.split("smallest step fault the sequential test")[0]       # the thresholds' tables
    rows = {line.split()[0]: line.split()[1:] for line in robust.splitlines() if line.startswith(("r1 ", "r3 ", "f_y2 "))}
    # +-10 % plant at 43.6 rpm: 3.97 rpm, plus the +-0.0005 PWM offset through the largest gain in the box (3502)
    assert float(rows["r1"][2]) == pytest.approx(5.722, rel=1e-3)
    # r3 compares the sensors: only the tacho gain's 1 % reaches it, so it detects a 0.58 rpm tacho offset
    assert float(rows["f_y2"][0]) == pytest.approx(0.5765, rel=1e-3) and float(rows["f_y2"][1]) > 6


@pytest.mark.parametrize("argv, match", [
    (["--operating-point", "w=1"], "NAME=VALUE pairs"),
    (["--operating-point", "u=abc"], "not a number"),
    (["--operating-point", "u=inf"], "not finite"),
    (["--false-alarms", "0"], "--false-alarms"),
])
def test_cli_uncertainty_errors(capsys, argv, match):
    from fdi_symbolic.cli import main

    assert main(["design", str(ROOT / "models" / "servo_physical.toml"), "--uncertainty", "--Ts", "0.001", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err


def test_cli_uncertainty_needs_noise_and_Ts(tmp_path, capsys):
    from fdi_symbolic.cli import main

    p = tmp_path / "m.toml"
    p.write_text('[transfer]\nG = [["1/(s+1)"], ["2/(s+1)"]]\n')
    assert main(["design", str(p), "--uncertainty"]) == 2
    assert "no sensor noise declared" in capsys.readouterr().err
    p.write_text('[transfer]\nG = [["1/(s+1)"], ["2/(s+1)"]]\n[signals.y1]\nnoise = 0.1\n[signals.y2]\nnoise = 0.1\n')
    assert main(["design", str(p), "--uncertainty"]) == 2
    assert "no sample time" in capsys.readouterr().err
    assert main(["design", str(p), "--uncertainty", "--Ts", "0.01"]) == 0


def test_box_with_unstable_plants_is_refused_by_bound_and_envelope():
    """A box reaching c <= 0 in 1/(s^2 + c s + 2) holds unstable plants: the steady-state bound (whose static gain does
    not depend on c, so it said 0) and the envelope both refuse it, naming the unstable range."""
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    from fdi_symbolic.errors import DesignError
    from fdi_symbolic.modelerror import ModelErrorEnvelope

    m = TransferMatrixModel.from_strings([["K/(s + a)"], ["1/(s^2 + c*s + 2)"]], positive=["K", "a"],
                                         params={"K": 1.0, "a": 1.0, "c": 1.0})
    d = design_structured_residuals(m, poles=[-1.0])
    m.declare_uncertainty(parameters={"c": (-1.0, 1.0)})
    for build in (lambda: steady_state_error_bound(d, [1.0]), lambda: ModelErrorEnvelope(d, 0.01)):
        with pytest.raises(DesignError, match=r"contains unstable plants, about c in \[-1, -?0(\.0[0-9]*)?\]"):
            build()
    m.declare_uncertainty(parameters={"c": (0.5, 1.5)})
    assert steady_state_error_bound(d, [1.0])[0] == 0.0            # stable box: r1 (blind to y2's channel) still 0


def test_margin_thresholds_is_the_calibration_rule():
    from fdi_symbolic.numerics import margin_thresholds

    R = np.array([[0.5, -2.0, 0.0], [1.0, 0.0, 0.0]])
    assert margin_thresholds(R, 2.0).tolist() == [2.0, 4.0, 0.0]
    assert margin_thresholds(R, 2.0, floor=1e-12).tolist() == [2.0, 4.0, 1e-12]
    assert margin_thresholds(R, 1.0, quantile=0.5).tolist() == [0.75, 1.0, 0.0]


@pytest.mark.parametrize("samples, margin, quantile, match", [
    (np.zeros((0, 2)), 1.5, None, "no calibration samples after the mask"),
    (np.ones((3, 2)), 0.0, None, "margin must be a positive number, got 0.0"),
    (np.ones((3, 2)), True, None, "margin must be a positive number, got True"),
    (np.ones((3, 2)), 1.5, 1.5, r"quantile must be in \(0, 1\], got 1.5"),
])
def test_margin_thresholds_refuses_bad_input(samples, margin, quantile, match):
    from fdi_symbolic.numerics import margin_thresholds

    with pytest.raises(SimulationError, match=match):
        margin_thresholds(samples, margin, quantile)
