"""Issue 12, point 3: the gains report (DC and peak fault gains, noise gains, smallest faults seen)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import DesignError
from fdi_symbolic.gains import gains_report
from fdi_symbolic.thresholds import noise_gains, noise_thresholds


@pytest.fixture(scope="module")
def servo():
    m = TransferMatrixModel.from_file("models/servo.toml")
    return m, design_structured_residuals(m, normalize="paper")


def test_servo_gains_are_the_papers_rows(servo):
    """r1 = y2 - G2 u reads a tacho offset 1:1 and the PWM through K2; r3 = K2 y1/(T2 s+1) - K1 y2/(T1 s+1)."""
    m, d = servo
    g = gains_report(d, Ts=0.001, sigma={"y1": 0.21, "y2": 0.2})
    K1, K2 = m.nominal["K1"], m.nominal["K2"]
    assert g.dc[0].tolist() == pytest.approx([0.0, 1.0, K2]) and g.dc[2].tolist() == pytest.approx([K2, K1, 0.0])
    assert np.allclose(g.peak, g.dc) and g.peak_frequency[0, 1] == 0.0        # first-order low-pass: peak at DC
    f = realize(d, params=m.nominal, Ts=0.001)
    assert np.allclose(g.noise, noise_gains(f))
    th = noise_thresholds(f, {"y1": 0.21, "y2": 0.2}, 0.1)
    assert g.smallest[0, 1] == pytest.approx(th[0]) and math.isinf(g.smallest[0, 0])


def test_fault_gains_in_the_design_printout(servo):
    """The fault-gain table is part of ``str(design)`` (and the notebooks' HTML): r3 sees f_y1 through K2."""
    m, d = servo
    text = str(d)
    assert "fault gains |Rf| (DC / peak at rad/s):" in text
    row = next(x for x in text.splitlines() if x.startswith("r3 ") and "@" in x)
    assert f"{m.nominal['K2']:.4g} / {m.nominal['K2']:.4g} @ 0" in row and row.rstrip().endswith("-")
    assert "fault gains" in d._repr_html_()
    s = sp.Symbol("s")
    free = design_structured_residuals(TransferMatrixModel(sp.Matrix([[sp.Symbol("k") / (s + 1)], [1 / (s + 2)]])))
    assert free.fault_gain_lines() == []                  # no value for k: no numbers to show


def test_peak_gain_of_a_resonant_response():
    """A fault through a lightly damped pair: the peak is near the resonance, far above the DC gain."""
    s = sp.Symbol("s")
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"f": [1 / (s**2 + 0.2 * s + 1), 0]}, structure=[[1]], poles=-1)
    g = gains_report(d, Ts=0.01, sigma=[0.1, 0.1])
    assert g.peak[0, 0] > 3 * g.dc[0, 0] and 0.8 < g.peak_frequency[0, 0] < 1.2


def test_cli_gains_and_errors(capsys, tmp_path):
    from fdi_symbolic.cli import main

    assert main(["design", "models/servo.toml", "--gains"]) == 0
    out = capsys.readouterr().out
    assert "fault gains |Rf| (DC / peak at rad/s):" in out and "noise gains (H2 norm" in out
    assert "smallest step fault each residual sees for certain" in out
    with pytest.raises(DesignError, match="Ts must be a positive number"):
        gains_report(design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml")), Ts=0)
    sym = design_structured_residuals(TransferMatrixModel.from_strings([["K/(s+1)"], ["1/(s+2)"]]))
    with pytest.raises(DesignError, match=r"parameters \['K'\] have no value"):
        gains_report(sym, Ts=0.01)
