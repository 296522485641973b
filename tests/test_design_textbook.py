"""Textbook cases beyond the paper (sources cited per test)."""

import warnings

import pytest
import sympy as sp

from fdi_symbolic import DesignError, StabilityWarning, TransferMatrixModel, design_structured_residuals

from .conftest import is_zero


def _poles(expr, s):
    num, den = sp.fraction(sp.cancel(expr))
    return sp.roots(sp.Poly(den, s)) if sp.degree(den, s) > 0 else {}


def test_varga_example_5_3_disturbance_decoupling():
    """A. Varga, *Solving Fault Diagnosis Problems*, Springer 2017, Example 5.3:
    Gu = [(s+1)/(s+2); (s+2)/(s+3)], Gd = [(s-1)/(s+2); 0], Gf = [Gu, e2],
    a scalar filter with its pole at -3: Q = [0, 1, -(s+2)/(s+3)], Rf = [(s+2)/(s+3), 1]."""
    m = TransferMatrixModel.from_strings([["(s+1)/(s+2)"], ["(s+2)/(s+3)"]], Gd=[["(s-1)/(s+2)"], ["0"]])
    s = m.s
    d = design_structured_residuals(m, faults=["f_u", "f_y2"], structure=[[1, 1]], poles=[-3], scaling=None)
    assert list(d.Q.row(0)[:2]) == [0, 1]
    assert is_zero(d.Q[0, 2] + (s + 2) / (s + 3))
    assert is_zero(d.Rf[0, 0] - (s + 2) / (s + 3)) and d.Rf[0, 1] == 1
    assert d.Rd[0, 0] == 0
    assert d.signature.matrix.tolist() == [[1, 1]]
    assert d.verify()


def test_varga_example_5_4_unstable_plant_gives_stable_filter():
    """Varga 2017, Example 5.4: the unstable plant Gu = [(s+1)/(s-2); (s+2)/(s-3)] with the same Gd:
    Q = [0, (s-3)/(s+3), -(s+2)/(s+3)] is stable although Gu is not; Rf = [(s+2)/(s+3), (s-3)/(s+3)]."""
    m = TransferMatrixModel.from_strings([["(s+1)/(s-2)"], ["(s+2)/(s-3)"]], Gd=[["(s-1)/(s+2)"], ["0"]])
    s = m.s
    d = design_structured_residuals(m, faults=["f_u", "f_y2"], structure=[[1, 1]], poles=[-3], scaling=None)
    assert d.Q[0, 0] == 0
    assert is_zero(d.Q[0, 1] - (s - 3) / (s + 3))
    assert is_zero(d.Q[0, 2] + (s + 2) / (s + 3))
    assert is_zero(d.Rf[0, 0] - (s + 2) / (s + 3)) and is_zero(d.Rf[0, 1] - (s - 3) / (s + 3))
    for q in d.Q:
        assert all(sp.re(p) < 0 for p in _poles(q, s))


def test_unstable_plant_default_structure_is_stable():
    """residual-math.md section 4 (after Varga 2017, ch. 5): G = [2/(s-1); 1/(s+2)], the residual blind
    to u is w = [s-1, -2(s+2)], and m = s + a makes every filter stable."""
    m = TransferMatrixModel.from_strings([["2/(s - 1)"], ["1/(s + 2)"]])
    s = m.s
    d = design_structured_residuals(m, poles=[-3], scaling=None)      # the unscaled row of the note
    assert is_zero(d.W[2, 0] - (s - 1) / (s + 3)) and is_zero(d.W[2, 1] + 2 * (s + 2) / (s + 3))
    for q in d.Q:
        assert all(sp.re(p) < 0 for p in _poles(q, s))
    assert d.verify()
    with pytest.raises(DesignError, match="not stable"):
        design_structured_residuals(m, normalize="paper")
    with pytest.raises(DesignError, match="not stable"):
        design_structured_residuals(m, poles="plant")


def test_varga_example_5_10_triplex_sensors():
    """Varga 2017, Example 5.10: triplex sensor redundancy Gu = [1;1;1] g, Gd = [1;1;1] gd, sensor faults
    Gf = I and the specification SFDI = [0 1 1; 1 0 1; 1 1 0]: residuals are pairwise differences."""
    m = TransferMatrixModel.from_strings([["K/(T*s+1)"]] * 3, Gd=[["1/(s+2)"]] * 3, positive=["K", "T"])
    d = design_structured_residuals(m, faults=["f_y1", "f_y2", "f_y3"],
                                    structure=[[0, 1, 1], [1, 0, 1], [1, 1, 0]])
    assert d.Q.tolist() == [[0, 1, -1, 0], [1, 0, -1, 0], [1, -1, 0, 0]]
    assert d.orders == (0, 0, 0)
    assert d.signature.isolability() == "strong"
    assert d.verify()


def test_triplex_blind_sets_as_names():
    """Same specification given as blind sets (Gertler, *Fault Detection and Diagnosis in Engineering
    Systems*, 1998, ch. 6: triplex parity relations y_i - y_j).  Pure hardware redundancy cannot see
    an actuator fault: asking for f_u as well is reported as undetectable."""
    m = TransferMatrixModel.from_strings([["1/(s+1)"]] * 3, Gd=[["1/(s+2)"]] * 3)
    sensors = ["f_y1", "f_y2", "f_y3"]
    d = design_structured_residuals(m, faults=sensors, structure=[{"f_y1"}, {"f_y2"}, {"f_y3"}])
    assert d.Q.tolist() == [[0, 1, -1, 0], [1, 0, -1, 0], [1, -1, 0, 0]]
    assert d.signature.matrix.tolist() == [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    with pytest.raises(DesignError, match="f_u undetectable"):
        design_structured_residuals(m, structure=[{"f_y1"}, {"f_y2"}, {"f_y3"}])


def test_three_output_plant_with_disturbance():
    """Disturbance decoupling with more outputs (Chen & Patton, *Robust Model-Based Fault Diagnosis for
    Dynamic Systems*, 1999, ch. 2 parity-space idea): every residual has Rd = 0 and the sensor faults
    stay isolable."""
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["2/(s+2)"], ["1/(s+3)"]], Gd=[["1/(s+1)"], ["0"], ["1/(s+4)"]])
    d = design_structured_residuals(m, poles=[-5, -5, -5, -5])
    assert all(x == 0 for x in d.Rd)
    assert d.verify()
    assert d.signature.is_detectable("f_y2")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(structure=[{"f_y1", "f_y2"}]), "cannot be blind to f_y1, f_y2.*no residual exists"),
        (dict(structure=[[0, 0, 1]]), "cannot be blind to f_y1, f_y2"),
        (dict(structure=[[0, 1, 1, 0]]), "must have 3 entries"),
        (dict(structure=[[0, 0, 0]]), "all zeros"),
        (dict(structure=[[0, 2, 1]]), "must be 0 or 1"),
        (dict(structure=[{"f_z"}]), "unknown faults \\['f_z'\\]"),
        (dict(faults=["f_q"]), "unknown fault 'f_q'"),
        (dict(faults=[]), "empty"),
        (dict(normalize="fancy"), "normalize must be"),
        (dict(poles=[1.0]), "not stable"),
        (dict(poles=[float("nan")]), "non-finite"),
        (dict(poles=[-1 + 1j]), "needs its conjugate"),
        (dict(poles="fast"), "poles must be"),
        (dict(normalize="paper", poles=[-2]), "leave poles=None"),
        (dict(structure="abc"), "structure must be"),
    ],
)
def test_infeasible_and_bad_specs_raise(paper_model, kwargs, match):
    with pytest.raises(DesignError, match=match):
        design_structured_residuals(paper_model, **kwargs)


def test_required_fault_that_cannot_be_seen():
    """Varga 2017 Example 5.3 model: a residual blind to d (which enters y1) cannot see a y1 sensor fault."""
    m = TransferMatrixModel.from_strings([["(s+1)/(s+2)"], ["(s+2)/(s+3)"]], Gd=[["(s-1)/(s+2)"], ["0"]])
    with pytest.raises(DesignError, match="residual r1 cannot see f_y1"):
        design_structured_residuals(m, faults=["f_y1", "f_y2"], structure=[[1, 1]])


def test_undetectable_fault_is_reported():
    g = [["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]]
    m = TransferMatrixModel.from_strings(g, Gd=g)          # the disturbance enters exactly like u
    with pytest.raises(DesignError, match="f_u undetectable"):
        design_structured_residuals(m, faults=["f_y1", "f_u"])


def test_too_few_poles():
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/((s+2)*(s+3)*(s+4))"]])
    with pytest.raises(DesignError, match="only 2 pole"):
        design_structured_residuals(m, poles=[-2, -5])          # several poles are used as given, not repeated
    d = design_structured_residuals(m, poles=-4)                # a single pole is repeated ...
    assert max(d.orders) >= 3 and d.verify()
    d1 = design_structured_residuals(m, poles=[-4])             # ... bare or in a list (TOML poles = [-4]): one rule
    assert d1.Q == d.Q


def test_complex_poles_and_plant_poles():
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/((s+2)*(s+3))"]])
    d = design_structured_residuals(m, poles=[-1 + 1j, -1 - 1j, -3])
    assert d.verify()
    d2 = design_structured_residuals(m, poles="plant")
    assert d2.verify()


def test_symbolic_plant_poles_warn_when_unprovable(paper_model):
    with pytest.warns(StabilityWarning, match="cannot prove"):
        design_structured_residuals(paper_model, normalize="paper")
    m = TransferMatrixModel.from_file("models/servo.toml")   # positive parameters: provable
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        design_structured_residuals(m, normalize="paper")


def test_process_fault_column():
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]])
    d = design_structured_residuals(m, faults={"f_y1": "f_y1", "leak": ["1/(s+1)", "0", "1/(s+3)"], "f_u": "f_u"})
    assert d.faults == ("f_y1", "leak", "f_u")
    assert d.verify()
    with pytest.raises(DesignError, match="expected 3"):
        design_structured_residuals(m, faults={"leak": ["1", "0"]})
    with pytest.raises(DesignError, match="unknown name 'K'"):
        design_structured_residuals(m, faults={"leak": ["K", "0", "0"]})
    with pytest.raises(DesignError, match="column is zero"):
        design_structured_residuals(m, faults={"leak": ["0", "0", "0"]})


def test_design_rejects_non_model():
    with pytest.raises(DesignError, match="must be a TransferMatrixModel"):
        design_structured_residuals("servo.toml")  # type: ignore[arg-type]
