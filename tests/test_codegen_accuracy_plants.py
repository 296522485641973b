"""Generated filters stay accurate on every plant's time scale, and codegen refuses code it measured wrong.

The quadruple-tank process is K. H. Johansson, "The quadruple-tank process: a multivariable laboratory process with
an adjustable zero", IEEE Trans. Control Systems Technology 8(3), 2000: eq. (5) for G(s) and Table I/II for the
minimum-phase operating point P- and the non-minimum-phase operating point P+ (time constants 23-91 s; levels read
in V with kc = 0.5 V/cm).  ``c_i = T_i k_i kc / A_i`` with A1 = A3 = 28 cm^2, A2 = A4 = 32 cm^2.
"""

from __future__ import annotations

import importlib
import warnings

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.cli import main
from fdi_symbolic.codegen.accuracy import check_accuracy, extended_reference
from fdi_symbolic.errors import NumericsWarning
from fdi_symbolic.realize import BALANCE_CONDITION, balanced_realization, near_cancellations

# (T1, T2, T3, T4) s, (k1, k2) cm^3/(V s), (gamma1, gamma2): Johansson (2000), Table II
OPERATING_POINTS = {
    "minimum_phase": ((62, 90, 23, 30), (3.33, 3.35), (0.70, 0.60)),
    "non_minimum_phase": ((63, 91, 39, 56), (3.14, 3.29), (0.43, 0.34)),
}


def four_tank_strings(point: str) -> list[list[str]]:
    (T1, T2, T3, T4), (k1, k2), (g1, g2) = OPERATING_POINTS[point]
    c1 = f"({T1}*{k1}*0.5/28)"
    c2 = f"({T2}*{k2}*0.5/32)"
    return [[f"{g1}*{c1}/({T1}*s + 1)", f"(1 - {g2})*{c1}/(({T3}*s + 1)*({T1}*s + 1))"],
            [f"(1 - {g1})*{c2}/(({T4}*s + 1)*({T2}*s + 1))", f"{g2}*{c2}/({T2}*s + 1)"]]


def four_tank(point: str) -> TransferMatrixModel:
    return TransferMatrixModel.from_strings(four_tank_strings(point), outputs=["h1", "h2"], inputs=["v1", "v2"])


def four_tank_text(point: str = "minimum_phase", name: str = "four_tank", level_max: float = 20.0,
                   tail: str = "[codegen]\nTs = 1.0\nprecision = \"single\"\n") -> str:
    """A model file of the four tanks: levels and pumps in V with their ranges and the level sensors' noise."""
    rows = ",\n     ".join("[" + ", ".join(f'"{e}"' for e in row) + "]" for row in four_tank_strings(point))
    signals = "".join(f"""
[signals.{y}]
min = 0.0
max = {level_max}
noise = 0.005
unit = "V"
""" for y in ("h1", "h2")) + "".join(f"""
[signals.{u}]
min = 0.0
max = 6.0
unit = "V"
""" for u in ("v1", "v2"))
    return f"""name = "{name}"
laplace = "s"
inputs = ["v1", "v2"]
outputs = ["h1", "h2"]
{signals}
[transfer]
G = [{rows}]

{tail}"""


def four_tank_file(tmp_path, point: str = "minimum_phase") -> str:
    path = tmp_path / "four_tank.toml"
    path.write_text(four_tank_text(point))
    return str(path)


@pytest.fixture(scope="module")
def tanks():
    return TransferMatrixModel.from_file("models/three_tank.toml")


def _accuracy(model, Ts, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design_structured_residuals(model, **kw)
    f = realize(d, params=model.nominal, Ts=Ts)
    return d, f, check_accuracy(model, f, "single", n=200_000)


CASES = [(p, kw) for p in ("minimum_phase", "non_minimum_phase", "three_tank")
         for kw in ({}, {"poles": "plant"}, {"poles": [-0.05]})]


@pytest.mark.parametrize("plant,kw", CASES, ids=[f"{p}-{kw.get('poles', 'default')}" for p, kw in CASES])
def test_single_and_double_precision_accuracy(plant, kw, tanks):
    model, Ts = (tanks, 0.5) if plant == "three_tank" else (four_tank(plant), 1.0)
    d, f, check = _accuracy(model, Ts, **kw)
    assert np.all(check.single.fraction <= 1e-3), (check.single.fraction, f.balancing is not None)
    assert np.all(check.double.worst <= 1e-9 * check.ranges), check.double.worst / check.ranges
    assert check.failures() == []


def test_four_tank_design_isolates_its_four_faults():
    d = design_structured_residuals(four_tank("minimum_phase"))
    assert len(d.residuals) == 4
    assert sorted(d.least_orders) == [2, 2, 3, 3]


def test_default_pole_is_the_plants_exact_slowest_pole():
    # the slowest pole of the minimum-phase tanks is exactly -1/90 (the model's own rational), not -0.0111
    d = design_structured_residuals(four_tank("minimum_phase"))
    assert "0.0111111" in d.pole_note
    assert near_cancellations(d, rel=1e-2) == []


def test_near_cancellation_is_reported_by_name():
    d = design_structured_residuals(four_tank("minimum_phase"), poles=[-0.0111])
    close = near_cancellations(d, rel=1e-2)
    assert close and close[0][0] in d.residuals and close[0][4] < 2e-3
    m = TransferMatrixModel.from_strings([["1/(90*s + 1)"], ["2/(90*s + 1)"]])
    d = design_structured_residuals(m, poles=[-0.011111111])
    with pytest.warns(NumericsWarning, match=r"residual r\d: its filter pole s = -0.0111111 .* zero"):
        realize(d, Ts=1.0)


def test_balancing_keeps_the_filter(monkeypatch):
    # the default four-tank realization amplifies a state by 1e5 and reads it back by 1e-2: it is balanced, exactly,
    # so its response is the unbalanced one's
    model = four_tank("minimum_phase")
    d = design_structured_residuals(model)
    f = realize(d, Ts=1.0)
    assert f.balancing is not None and np.linalg.cond(f.balancing) > BALANCE_CONDITION
    assert np.abs(f.B).max() / np.abs(f.C).max() < 1e2
    monkeypatch.setattr(importlib.import_module("fdi_symbolic.realize"), "BALANCE_CONDITION", float("inf"))
    g = realize(d, Ts=1.0)
    assert g.balancing is None and np.abs(g.B).max() / np.abs(g.C).max() > 1e6
    Z = np.random.default_rng(0).normal(size=(5000, f.nz))
    Rx, what = extended_reference(f, Z)
    assert what.startswith("long double from the exact")
    assert np.max(np.abs(extended_reference(g, Z)[0] - Rx)) <= 1e-12 * np.ptp(Rx)
    assert np.max(np.abs(f.simulate(Z) - Rx)) <= 1e-14 * np.ptp(Rx)


def test_well_conditioned_realizations_are_kept(tanks):
    servo = TransferMatrixModel.from_file("models/servo.toml")
    f = realize(design_structured_residuals(servo, normalize="paper"), params=servo.nominal, Ts=0.001)
    assert f.balancing is None


def test_balanced_realization_of_nothing():
    from sympy import QQ
    from sympy.polys.matrices import DomainMatrix

    Z = DomainMatrix.zeros((0, 0), QQ)
    (A, *_), T = balanced_realization(Z, DomainMatrix.zeros((0, 1), QQ), DomainMatrix.zeros((1, 0), QQ),
                                      DomainMatrix.zeros((1, 1), QQ))
    assert T is None and A.shape == (0, 0)


def test_codegen_refuses_inaccurate_code_in_one_line(tmp_path, capsys):
    path = four_tank_file(tmp_path)
    # filter poles at -1/90 to four digits: filters that nearly cancel the plant's pole and lose their digits
    rc = main(["codegen", path, "--poles=-0.0111,-0.0111,-0.0111", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1
    assert "of its threshold" in err and "--poles plant" in err and "--allow-inaccurate" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_codegen_allow_inaccurate_writes_the_warning_first(tmp_path, capsys):
    path = four_tank_file(tmp_path)
    rc = main(["codegen", path, "--poles=-0.0111,-0.0111,-0.0111", "--out", str(tmp_path / "out"),
               "--allow-inaccurate"])
    capsys.readouterr()
    assert rc == 0
    for name in ("four_tank.h", "four_tank.c", "four_tank.py"):
        first = (tmp_path / "out" / name).read_text().splitlines()[0]
        assert "WARNING: INACCURATE" in first


def test_codegen_default_four_tank_is_accurate(tmp_path, capsys):
    path = four_tank_file(tmp_path, "non_minimum_phase")
    assert main(["codegen", path, "--out", str(tmp_path / "out")]) == 0
    header = (tmp_path / "out" / "four_tank.h").read_text()
    assert "WARNING" not in header
    assert "r double - r long double" in header


def test_monitor_in_python_runs_the_generated_codes_realization():
    # thresholds calibrated on the Python monitor's residuals hold for the single-precision C: both run the one
    # (balanced) realization that realize() returns
    from fdi_symbolic.codegen.accuracy import calibrated_record
    from fdi_symbolic.codegen.compiled import CompiledFilter
    from fdi_symbolic.monitor import ResidualMonitor

    model = four_tank("minimum_phase")
    f = realize(design_structured_residuals(model), Ts=1.0)
    assert f.balancing is not None
    Z, th, R = calibrated_record(model, f, n=100_000)
    mon = ResidualMonitor(f, thresholds=th, mask=0.0)
    Rm = mon.run(Z).residuals
    assert np.max(np.abs(Rm - R)) <= 1e-12 * np.ptp(R)
    Rs = CompiledFilter(f, precision="single").run(Z)
    assert np.max(np.abs(Rs - Rm) / th) <= 1e-3


def test_extended_reference_without_a_compiler_is_the_same(monkeypatch):
    model = four_tank("non_minimum_phase")
    f = realize(design_structured_residuals(model), Ts=1.0)
    Z = np.random.default_rng(1).normal(size=(3000, f.nz))
    R, what = extended_reference(f, Z)
    monkeypatch.setattr(importlib.import_module("fdi_symbolic.codegen.compiled"), "_compiler", lambda: None)
    R2, what2 = extended_reference(f, Z)
    assert what2 == "numpy " + what
    assert np.max(np.abs(R - R2)) <= 1e-15 * np.ptp(R)


@pytest.mark.parametrize("Z, match", [(np.zeros((5, 3)), "finite"), (np.full((5, 4), np.nan), "finite")])
def test_extended_reference_validates(Z, match):
    f = realize(design_structured_residuals(four_tank("minimum_phase")), Ts=1.0)
    from fdi_symbolic.errors import CodegenError
    with pytest.raises(CodegenError, match=match):
        extended_reference(f, Z)
