"""Declared uncertainty (``fdi_symbolic.uncertainty``): model files and Python, the physical servo model, and
exact model-error sensitivities of the residuals.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.errors import DesignError, ModelError
from fdi_symbolic.uncertainty import immune_parameters, model_error_response, sensitivities
from tests.conftest import patched_model_file

ROOT = Path(__file__).resolve().parent.parent
PHYSICAL = ROOT / "models" / "servo_physical.toml"
SERVO = ROOT / "models" / "servo.toml"


@pytest.fixture(scope="module")
def physical():
    m = TransferMatrixModel.from_file(PHYSICAL)
    return m, design_structured_residuals(m, normalize="paper")


def test_physical_model_declares_datasheet_uncertainty(physical):
    m, _ = physical
    assert m.parameter_bounds["J"] == pytest.approx((0.99e-3, 1.21e-3))
    assert m.parameter_bounds["k"] == pytest.approx((0.0477, 0.0583))
    assert m.parameter_bounds["gt"] == pytest.approx((0.99, 1.01))
    assert "R" not in m.parameter_bounds and "ge" not in m.parameter_bounds
    assert m.noise == {"y1": 0.21, "y2": 0.2} and m.input_offsets == {"u": 0.0005}


def test_physical_model_agrees_with_the_lumped_one(physical):
    """servo.toml's K = k vmax / (R b + k^2) in rpm and T = J R / (R b + k^2) follow from the physical values."""
    m, _ = physical
    v = m.nominal
    K = 30 / 3.141592653589793 * v["k"] * v["vmax"] / (v["R"] * v["b"] + v["k"] ** 2)
    T = v["J"] * v["R"] / (v["R"] * v["b"] + v["k"] ** 2)
    lumped = TransferMatrixModel.from_file(SERVO).nominal
    assert K == pytest.approx(lumped["K1"], rel=1e-3) and T == pytest.approx(lumped["T1"], rel=1e-3)


def test_sensor_comparison_is_immune_to_plant_error(physical):
    """The residual blind to the actuator fault (r3 = gt y1 - ge y2, filtered) does not see J, b, k, R or vmax;
    the two model residuals see all of them.  This is exact: W(theta0) G(theta) is free of those parameters."""
    _, d = physical
    assert d.signature.matrix[2].tolist() == [1, 1, 0]          # r3 is blind to f_u
    imm = immune_parameters(d)
    assert imm["r3"] == {"J", "b", "k", "R", "vmax"}
    assert imm["r1"] == {"ge", "W"} and imm["r2"] == {"gt"}       # the tacho residual does not see the encoder
    S = sensitivities(d, ["J", "b", "k", "gt"])
    for p in ("J", "b", "k"):
        assert sp.simplify(S[p][2, 0]) == 0
        assert sp.simplify(S[p][0, 0]) != 0 and sp.simplify(S[p][1, 0]) != 0
    assert sp.simplify(S["gt"][2, 0]) != 0                        # but the tacho gain error reaches r3


def test_sensitivities_are_the_derivatives_of_the_model_error_response(physical):
    m, d = physical
    resp = model_error_response(d)
    S = sensitivities(d, ["J", "gt"])
    nominal = {m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items()}
    for name in ("J", "gt"):
        p = m.parameter(name)
        derivative = resp.diff(p).subs(nominal)
        assert all(sp.simplify(a - b) == 0 for a, b in zip(derivative, S[name]))
    assert all(sp.simplify(e.subs(nominal)) == 0 for e in resp)  # the nominal plant gives zero residuals


def test_lumped_servo_residuals_see_their_own_channel_only():
    """Paper eqs. 18-20: r1 = y2 - G2 u sees K2, T2 only; r2 the encoder channel; r3 both."""
    d = design_structured_residuals(TransferMatrixModel.from_file(SERVO), normalize="paper")
    imm = immune_parameters(d)
    assert imm["r1"] == {"K1", "T1"} and imm["r2"] == {"K2", "T2"} and imm["r3"] == set()


def test_declare_uncertainty_in_python():
    m = TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2.0, "T": -0.5}, positive=["K"])
    m.declare_uncertainty(parameters={"K": 0.25, "T": 0.1}, noise={"y1": 0.1}, input_offsets={"u": 0.01})
    assert m.parameter_bounds == {"K": (1.5, 2.5), "T": pytest.approx((-0.55, -0.45))}
    sub = m.substitute()                 # numeric copy: the bounds of substituted parameters go, the noise stays
    assert sub.parameter_bounds == {} and sub.noise == {"y1": 0.1} and sub.input_offsets == {"u": 0.01}


@pytest.mark.parametrize("kwargs, match", [
    (dict(parameters={"K": 1.5}), "fraction in \\[0, 1\\)"),
    (dict(parameters={"K": -0.1}), "fraction"),
    (dict(parameters={"K": (2.5, 3.0)}), "min <= value <= max"),
    (dict(parameters={"K": (0.0, 3.0)}), "declared positive"),
    (dict(parameters={"K": "ten percent"}), "fraction or \\(min, max\\)"),
    (dict(parameters={"Q": 0.1}), "unknown parameter"),
    (dict(parameters={"T": 0.1}), "no nominal value"),
    (dict(noise={"u": 0.1}), "expected one of the outputs"),
    (dict(noise={"y1": -1.0}), ">= 0"),
    (dict(noise={"y1": float("nan")}), "finite"),
    (dict(input_offsets={"y1": 0.1}), "expected one of the inputs"),
])
def test_bad_uncertainty_declarations(kwargs, match):
    m = TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2.0}, positive=["K", "T"])
    with pytest.raises(ModelError, match=match):
        m.declare_uncertainty(**kwargs)
    assert m.parameter_bounds == {} and m.noise == {}


@pytest.mark.parametrize("old, new, match", [
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "uncertainty = 1.0\nunit = \"kg m^2\"", "fraction"),
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "min = 1e-3\nunit = \"kg m^2\"", "both min and max"),
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "uncertainty = 0.1\nmin = 1e-3\nmax = 2e-3\nunit = \"kg m^2\"", "not both"),
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "min = 2e-3\nmax = 3e-3\nunit = \"kg m^2\"", "min <= value <= max"),
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "min = -1e-3\nmax = 3e-3\nunit = \"kg m^2\"", "declared positive"),
    ("uncertainty = 0.1\nunit = \"kg m^2\"", "uncertainty = 'some'\nunit = \"kg m^2\"", "must be a number"),
    ("noise = 0.2 ", "noise = -0.2 ", ">= 0"),
    ("offset = 0.0005", "offset = true", "must be a number"),
])
def test_bad_uncertainty_in_model_files(tmp_path, old, new, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(patched_model_file(tmp_path, PHYSICAL, old, new))


def test_sensitivity_arguments_checked(physical):
    _, d = physical
    with pytest.raises(DesignError, match="unknown parameter 'Jx'"):
        sensitivities(d, ["Jx"])
    with pytest.raises(DesignError, match="ResidualDesign"):
        immune_parameters("design")  # type: ignore[arg-type]
    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]])
    with pytest.raises(DesignError, match="no nominal value"):
        model_error_response(design_structured_residuals(m))
