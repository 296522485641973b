"""The paper's SITO example, section V: eqs. (16)-(23) and Table 5, exactly and symbolically."""

from pathlib import Path

import pytest
import sympy as sp

from fdi_symbolic import FaultSignature, StabilityWarning, TransferMatrixModel, design_structured_residuals

from .conftest import is_zero


@pytest.fixture
def paper_design(paper_model):
    # real (not positive) symbols: stability of T s + 1 is unprovable, which is warned about
    with pytest.warns(StabilityWarning):
        return design_structured_residuals(paper_model, normalize="paper")


def test_eq18_19_20_rows_of_W(paper_design, paper_symbols):
    s, K1, K2, T1, T2 = paper_symbols
    W = paper_design.W
    assert W.shape == (3, 2)
    # eq. (18): w_y1 [1 0]^T = 0  =>  w_y1 = [0 1]
    assert list(W.row(0)) == [0, 1]
    # eq. (19): w_y2 [0 1]^T = 0  =>  w_y2 = [1 0]
    assert list(W.row(1)) == [1, 0]
    # eq. (20): w_u [-K1/(T1 s+1); -K2/(T2 s+1)] = 0  =>  w_u = [K2/(T2 s+1), -K1/(T1 s+1)]
    assert is_zero(W[2, 0] - K2 / (T2 * s + 1))
    assert is_zero(W[2, 1] + K1 / (T1 * s + 1))
    # and it annihilates the input column of eq. (16)
    assert is_zero((W.row(2) * sp.Matrix([-K1 / (T1 * s + 1), -K2 / (T2 * s + 1)]))[0])


def test_eq21_22_23_residual_equations(paper_design, paper_symbols):
    s, K1, K2, T1, T2 = paper_symbols
    y1, y2, u = sp.symbols("y1 y2 u")
    eqs = paper_design.residual_equations()
    assert [str(e.lhs) for e in eqs] == ["r1", "r2", "r3"]
    assert is_zero(eqs[0].rhs - (y2 - K2 / (T2 * s + 1) * u))                          # eq. (21)
    assert is_zero(eqs[1].rhs - (y1 - K1 / (T1 * s + 1) * u))                          # eq. (22)
    assert is_zero(eqs[2].rhs - (K2 / (T2 * s + 1) * y1 - K1 / (T1 * s + 1) * y2))    # eq. (23)


def test_Q_is_W_times_primary_residual(paper_design, paper_model):
    m = paper_model
    Q = paper_design.Q
    assert Q.shape == (3, 3)
    assert all(is_zero(x) for x in (Q[:, :2] - paper_design.W))
    assert all(is_zero(x) for x in (Q[:, 2:] + paper_design.W * m.G))
    assert all(is_zero(x) for x in Q * sp.Matrix.vstack(m.G, sp.eye(1)))
    assert paper_design.verify() is True


def test_table5_signature(paper_design):
    sig = paper_design.signature
    assert sig.faults == ("f_y1", "f_y2", "f_u")
    # Table 5 / Table 4: r1 blind to f_y1, r2 blind to f_y2, r3 blind to f_u
    assert sig.matrix.tolist() == [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    assert sig.isolability() == "strong"
    assert sig.min_distance() == 2
    assert sig.diagnose([1, 0, 1]) == "f_y2"        # the paper's tacho fault (Fig. 8)
    table = sig.table().splitlines()
    assert table[0].split() == ["no", "fault", "f_y1", "f_y2", "f_u"]
    # the symbols are real, not positive: r1 sees f_u through K2/(T2 s + 1), lost where K2 = 0 (marked 1c)
    assert table[1].split() == ["r1", "0", "0", "1", "1c"]
    assert "  r1 loses f_u where K2 = 0" in table and "  r3 loses f_y2 where K1 = 0" in table


def test_table5_signature_with_positive_gains_is_unconditional():
    """The servo model file declares K1, K2, T1, T2 positive: Table 5 holds for every valid value, no mark."""
    servo = Path(__file__).resolve().parents[1] / "models" / "servo.toml"
    d = design_structured_residuals(TransferMatrixModel.from_file(servo), normalize="paper")
    assert d.conditions == () and d.signature.table().splitlines()[1].split() == ["r1", "0", "0", "1", "1"]


def test_Rf_entries(paper_design, paper_symbols):
    s, K1, K2, T1, T2 = paper_symbols
    Rf = paper_design.Rf
    assert Rf[0, 0] == 0 and Rf[1, 1] == 0 and is_zero(Rf[2, 2])
    assert is_zero(Rf[0, 2] - K2 / (T2 * s + 1))
    assert is_zero(Rf[2, 0] - K2 / (T2 * s + 1)) and is_zero(Rf[2, 1] + K1 / (T1 * s + 1))


def test_default_normalisation_is_proper_stable_and_monic(paper_model, paper_symbols):
    s, K1, K2, T1, T2 = paper_symbols
    d = design_structured_residuals(paper_model, scaling=None)       # the rows as normalized (unscaled)
    assert d.orders == (1, 1, 1)
    assert d.minimal_indices == ((0,), (0,), (1,))
    # r3 = [K2 (T1 s + 1), -K1 (T2 s + 1), 0] / (s + 1): the minimal-degree polynomial row
    assert is_zero(d.Q[2, 0] - K2 * (T1 * s + 1) / (s + 1))
    assert is_zero(d.Q[2, 1] + K1 * (T2 * s + 1) / (s + 1))
    assert d.Q[2, 2] == 0
    for q in d.Q:
        num, den = sp.fraction(sp.cancel(q))
        assert sp.degree(num, s) <= sp.degree(den, s)
        if sp.degree(den, s) > 0:
            assert sp.Poly(den, s).LC() == 1                 # monic denominator
    assert d.signature.matrix.tolist() == [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    assert d.verify()


def test_paper_design_from_model_file():
    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    K2, T2 = m.parameter("K2"), m.parameter("T2")
    assert is_zero(d.W[2, 0] - K2 / (T2 * m.s + 1))


# Tables 1-3 of the paper (columns f1.., rows r1..); the "no fault" column is implicit.
TABLE1 = [[1, 0, 1], [0, 1, 1]]                  # weak isolation: f1, f2 differ from "no fault" in one residual
TABLE2 = [[1, 0, 0, 1], [0, 1, 1, 1]]             # f2 and f3 indistinguishable
TABLE3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]        # dedicated residuals: weak


def test_table1_weak():
    sig = FaultSignature(TABLE1, ["f1", "f2", "f3"])
    assert sig.isolability() == "weak" and sig.min_distance() == 1
    assert sig.indistinguishable_pairs() == []


def test_table2_indistinguishable():
    sig = FaultSignature(TABLE2, ["f1", "f2", "f3", "f4"])
    assert sig.isolability() == "none" and sig.min_distance() == 0
    assert sig.indistinguishable_pairs() == [("f2", "f3")]
    assert sig.diagnose([0, 1]) == "f2|f3"


def test_table3_dedicated_is_weak_table4_is_strong():
    assert FaultSignature(TABLE3, ["f1", "f2", "f3"]).isolability() == "weak"
    t4 = FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"])
    assert t4.isolability() == "strong"
