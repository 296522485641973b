"""The gains report (``fdi_symbolic.gains``): DC and peak fault gains, noise gains, smallest faults seen."""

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
    with pytest.raises(DesignError, match="Ts must be a sample time in 1e-9 ... 1e5 s"):
        gains_report(design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml")), Ts=0)
    sym = design_structured_residuals(TransferMatrixModel.from_strings([["K/(s+1)"], ["1/(s+2)"]]))
    with pytest.raises(DesignError, match=r"parameters \['K'\] have no value"):
        gains_report(sym, Ts=0.01)


# ---------------------------------------------------------------- practical detectability
def _own_vehicle():
    """A single-track model of other parameters (a smaller car at 20 m/s), ranges and noise from the file."""
    m = TransferMatrixModel.from_file("models/vehicle.toml")
    return m.substitute({"m": 1200.0, "Iz": 1800.0, "lf": 1.1, "lr": 1.5, "cf": 60000.0, "cr": 75000.0, "vx": 20.0})


@pytest.mark.parametrize("name", ["vehicle", "servo"])
def test_practical_detectability_of_every_signature_entry(name):
    """Every entry of the signature is judged: the smallest fault that residual sees against the plausible fault
    size (1x its signal's range span); both default designs are practically as isolating as on paper."""
    from fdi_symbolic.gains import isolability_report, practical_signature

    m = _own_vehicle() if name == "vehicle" else TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m)
    g = gains_report(d, Ts=m.sample_time)
    seen = d.signature.matrix > 0
    assert np.all(np.isfinite(g.needed[seen])) and np.all(g.needed[seen] <= g.plausible[None, :].repeat(len(seen), 0)[seen])
    spans = {f.name: m.signal_ranges[f.signal][1] - m.signal_ranges[f.signal][0] for f in d.fault_columns}
    assert g.plausible.tolist() == [spans[f] for f in d.faults]
    assert g.practical_signature() == d.signature == practical_signature(d)
    assert g.isolability_report().startswith("strong (min distance 2), also in practice")
    assert isolability_report(d) == g.isolability_report()
    assert "practical detectability (x: seen, but" in g.table()


def test_weak_entries_make_the_verdict_practically_weak(monkeypatch):
    """The vehicle design with unit weights (basis rows with weight 1 each) sees f_r2 in r2 and r4 only on paper: the report
    says so, names the fault size each needs, and the practical signature drops those entries."""
    import fdi_symbolic.design as design_mod

    monkeypatch.setattr(design_mod, "_weighted_combine",
                        lambda alg, model, gen, gsens, target, rname, pf: design_mod._combine(gsens, target, len(gen),
                                                                                              rname))
    m = TransferMatrixModel.from_file("models/vehicle.toml").substitute()
    g = gains_report(design_structured_residuals(m), Ts=0.01)
    text = g.isolability_report()
    assert text.startswith("structurally strong (min distance 2), practically weak (min distance 1)")
    assert "f_r2 needs 1,044 rad/s in res2" in text and "f_r2 needs 76.2 rad/s in res4" in text
    assert [(r, f) for r, f, _ in g.weak_entries()] == [("res2", "f_r2"), ("res4", "f_r2")]
    P = g.practical_signature()
    assert P.column("f_r2") == (1, 0, 0, 0) and P.isolability() == "weak"
    assert "res2    1     0     x        1" in g.table()


def test_practical_detectability_not_judged_without_noise_or_range():
    """No declared noise: nothing to judge against (the verdict says so); no declared range: the entry counts."""
    from fdi_symbolic.gains import practical_signature

    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"]])
    d = design_structured_residuals(m)
    g = gains_report(d, Ts=0.01)
    assert "not judged (no sensor noise declared)" in g.isolability_report()
    assert g.practical_signature() == d.signature
    assert practical_signature(d, Ts=0.01, sigma=[0.1, 0.1]) == d.signature      # ranges +-1e12: not judged
    with pytest.raises(DesignError, match="no sample time"):
        practical_signature(d)
    with pytest.raises(DesignError, match="design must be a ResidualDesign"):
        practical_signature("r1")
