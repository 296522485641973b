"""Residuals in physical units (``design``'s ``scaling="dc"``): each residual divided by the DC gain of ``Rf``
from the first fault it must see, exactly (a rational function of the parameters), so that a residual reads that
fault in its own units; the signature, the decoupling and the paper's normalization stay as they are.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.cli import main
from fdi_symbolic.errors import DesignError, ModelError


@pytest.fixture(scope="module")
def servo():
    return TransferMatrixModel.from_file("models/servo.toml")


def test_dc_scaling_gives_unit_dc_gain_exactly(servo):
    d0 = design_structured_residuals(servo)
    d = design_structured_residuals(servo, scaling="dc")
    assert d.scaled_to == ("f_y2", "f_y1", "f_y1") and d.verify()
    assert d.signature.matrix.tolist() == d0.signature.matrix.tolist()
    s = servo.s
    for i, f in enumerate(d.scaled_to):
        k = d.faults.index(f)
        assert sp.simplify(d.Rf[i, k].subs(s, 0) - 1) == 0            # exactly 1 for every parameter value
        c = sp.cancel(d.Q[i, 0] / d0.Q[i, 0]) if d0.Q[i, 0] != 0 else sp.cancel(d.Q[i, 1] / d0.Q[i, 1])
        assert not c.has(s)                                            # a constant factor: same filter poles
        assert all(sp.simplify(d.Q[i, j] - c * d0.Q[i, j]) == 0 for j in range(d.Q.cols))


def test_paper_rows_scaled_read_rpm(servo):
    """The paper's r3 = K2 y1/(T2 s+1) - K1 y2/(T1 s+1) (eq. 23) scaled to the encoder: y1/(T2 s+1) - K1/K2 ..."""
    paper = design_structured_residuals(servo, normalize="paper")
    assert paper.scaled_to == (None, None, None)                     # the paper's own rows are untouched
    d = design_structured_residuals(servo, normalize="paper", scaling="dc")
    K1, K2, T1, T2 = (servo.parameter(n) for n in ("K1", "K2", "T1", "T2"))
    y1, y2 = sp.symbols("y1 y2")
    r3 = d.residual_equations()[2].rhs
    assert sp.simplify(r3 - (y1 / (T2 * servo.s + 1) - K1 * y2 / (K2 * (T1 * servo.s + 1)))) == 0
    assert sp.simplify(d.Q[0, 1] - paper.Q[0, 1]) == 0              # r1 already read the tacho 1:1
    assert "scaled to unit DC gain: r1 in f_y2 [rpm], r2 in f_y1 [rpm], r3 in f_y1 [rpm]" in d.summary_lines()


def test_tank_residuals_read_metres_of_sensor_offset():
    """On the tanks the unscaled rows differ by orders of magnitude; scaled, a 1 cm offset moves each residual that
    reads it by 1 cm at steady state (simulated through the realized filter)."""
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    d = design_structured_residuals(m, scaling="dc")
    assert d.scaled_to[:3] == ("f_h2", "f_h1", "f_h1")
    f = realize(d, params=m.nominal, Ts=0.5)
    Z = np.zeros((4000, 5))
    Z[:, 0] = 0.01                                                     # h1 reads 1 cm too high, from t = 0
    R = f.simulate(Z)
    assert R[-1, 1] == pytest.approx(0.01, rel=1e-6) and R[-1, 2] == pytest.approx(0.01, rel=1e-6)
    assert abs(R[-1, 0]) < 1e-12                                       # r1 is blind to f_h1


def test_scaling_to_a_named_fault_and_errors(servo):
    d = design_structured_residuals(servo, scaling={"r3": "f_y2"})
    assert d.scaled_to == ("f_y2", "f_y1", "f_y2")
    assert sp.simplify(d.Rf[2, 1].subs(servo.s, 0) - 1) == 0
    with pytest.raises(DesignError, match="unknown residuals"):
        design_structured_residuals(servo, scaling={"r9": "f_y1"})
    with pytest.raises(DesignError, match="not a fault"):
        design_structured_residuals(servo, scaling={"r1": "f_x"})
    with pytest.raises(DesignError, match="DC gain of Rf from it is zero"):
        design_structured_residuals(servo, scaling={"r1": "f_y1"})    # r1 is blind to f_y1
    with pytest.raises(DesignError, match="scaling must be"):
        design_structured_residuals(servo, scaling="peak")


def test_a_residual_that_sees_no_steady_fault_stays_unscaled():
    """A rate fault s/(s+3) has no steady effect: nothing to read it in, so the residual is left as normalized."""
    s = sp.Symbol("s")
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"rate": [s / (s + 3), 0]}, structure=[[1]], scaling="dc")
    assert d.scaled_to == (None,) and any("r1 unscaled (no steady effect)" in x for x in d.summary_lines())


def test_cli_default_scaling_and_overrides(capsys, tmp_path):
    assert main(["design", "models/three_tank.toml"]) == 0
    out = capsys.readouterr().out
    assert "scaled to unit DC gain: r1 in f_h2 [m]" in out and "fault gains |Rf|" in out
    assert main(["design", "models/three_tank.toml", "--scaling", "none"]) == 0
    assert "scaled to" not in capsys.readouterr().out
    assert main(["design", "models/servo.toml"]) == 0                 # normalize = "paper": the paper's rows
    out = capsys.readouterr().out
    assert "scaled to" not in out and "r1 = -K2*u/(T2*s + 1) + y2" in out
    text = open("models/three_tank.toml").read()
    p = tmp_path / "t.toml"
    assert "[design]" not in text
    p.write_text(text + '\n[design]\nscaling = "none"\n')
    assert TransferMatrixModel.from_file(p).design_options() == {"normalize": None, "poles": None, "scaling": None}
    assert main(["design", str(p)]) == 0
    assert "scaled to" not in capsys.readouterr().out
    p.write_text(text + '\n[design]\nscaling = "peak"\n')
    with pytest.raises(ModelError, match='scaling = .peak. must be "dc"'):
        TransferMatrixModel.from_file(p)


def test_cli_codegen_takes_scaling(tmp_path, capsys):
    assert main(["codegen", "models/three_tank.toml", "--out", str(tmp_path / "a"), "--langs", "python"]) == 0
    assert main(["codegen", "models/three_tank.toml", "--out", str(tmp_path / "b"), "--langs", "python",
                 "--scaling", "none"]) == 0
    capsys.readouterr()
    a = (tmp_path / "a" / "three_tank.py").read_text()
    b = (tmp_path / "b" / "three_tank.py").read_text()
    assert a != b
