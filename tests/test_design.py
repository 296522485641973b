"""The residual design (``fdi_symbolic.design``): least-order residuals, stable fault responses, structures that
leave a fault unseen, models without control inputs, design summaries, default poles, pickling, size limits,
residual names, noise-weighted basis rows and the pole-rule flag.

Least order follows Varga, *Solving Fault Diagnosis Problems* (Springer, 2017), section 5.2: every residual
generator ``Q = [Q_y, Q_u]`` is a left null vector of ``[[G, Gd], [I, 0]]`` (plus the columns of the faults it must
be blind to), and a minimal polynomial basis of that space gives filters of least McMillan order.
"""

from __future__ import annotations

import itertools
import time
import warnings

import numpy as np
import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.errors import DesignError, StructureWarning

s = sp.Symbol("s")


def test_least_order_when_the_plant_has_control_inputs():
    """Two outputs of one input through the same dynamics.  2 y1 - y2 is a static parity
    relation (order 0) that sees f_y1; the primary-residual row y1 - G1 u is of order 2."""
    m = TransferMatrixModel(sp.Matrix([[1 / ((s + 1) * (s + 2))], [2 / ((s + 1) * (s + 2))]]))
    d = design_structured_residuals(m, faults=["f_y1"], structure=[[1]], scaling=None)   # the primitive row
    assert d.orders == (0,) and d.least_orders == (0,)
    assert d.Q.tolist() == [[2, -1, 0]]
    assert d.generator_indices == ((0, 2),)              # minimal indices of [[G], [I]]: a static and a 2nd-order row
    assert d.minimal_indices == ((0, 0),)                # of N_B = [] (nothing blind): the identity's rows
    assert d.verify()
    paper = design_structured_residuals(m, faults=["f_y1"], structure=[[1]], normalize="paper")
    assert paper.orders == (2,) and paper.least_orders == (0,)     # the paper's row is kept, its excess reported


def test_paper_design_keeps_eqs_18_to_23_and_reports_least_orders():
    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    K1, K2, T1, T2 = (m.parameter(n) for n in ("K1", "K2", "T1", "T2"))
    assert sp.simplify(d.W[2, 0] - K2 / (T2 * s + 1)) == 0 and sp.simplify(d.W[2, 1] + K1 / (T1 * s + 1)) == 0
    assert d.orders == (1, 1, 2) and d.least_orders == (1, 1, 1)   # r3 = K2 (T1 s+1) y1 - K1 (T2 s+1) y2: order 1
    default = design_structured_residuals(m)
    assert default.orders == (1, 1, 1)


def test_unstable_fault_mode_is_stabilised_jointly():
    """A process fault exciting an unstable mode not driven by u.  The residual's zero
    at s = 1 cancels it, so Rf is stable; verify() checks Rf too."""
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"f": [1 / (s - 1), 0]}, structure=[[1]])
    assert sp.simplify(d.Rf[0, 0] - 1 / (s + 1)) == 0
    assert d.orders == (2,) == d.least_orders and d.generator_orders == (1,)   # the zero at s = 1 costs an order
    assert d.verify()
    for q in d.Q:
        assert all(sp.re(p) < 0 for p in sp.roots(sp.Poly(sp.fraction(sp.cancel(q))[1], s), multiple=True))
    with pytest.raises(DesignError, match="response to f is unstable with the paper's normalization"):
        design_structured_residuals(m, faults={"f": [1 / (s - 1), 0]}, structure=[[1]], normalize="paper")


def test_least_order_is_that_of_a_filter_with_stable_rf():
    """No inputs, a process fault [1/(s^2+1), 1/s].  Every constant row is a generator
    (generator order 0), but its Rf keeps the poles at 0 and +-i; multiplying by them would give
    order 3.  The least realizable residual is s y2 / (s + p), order 1 (Rf = 1/(s + p)), and it is built."""
    m = TransferMatrixModel(sp.zeros(2, 0), inputs=[], outputs=["y1", "y2"])
    d = design_structured_residuals(m, faults={"f": [1 / (s**2 + 1), 1 / s]}, structure=[[1]], poles=-2,
                                    scaling=None)
    assert d.orders == (1,) == d.least_orders and d.generator_orders == (0,)
    assert d.Q.tolist() == [[0, s / (s + 2)]] and sp.simplify(d.Rf[0, 0] - 1 / (s + 2)) == 0 and d.verify()
    assert "order 1" in d.summary_lines()[0] and "least order" not in d.summary_lines()[0]


def test_least_order_of_an_improper_fault_column():
    """A process fault entering through s: the generator row (s+1) y1 - u is of order 1, but Rf = s (s+1)/e needs
    e of degree 2; no row of order 1 has a proper Rf."""
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"f": [s, 0]}, structure=[[1]], scaling=None, poles=-3)
    assert d.orders == (2,) == d.least_orders and d.generator_orders == (1,) and d.verify()


def test_one_residual_per_fault_that_sees_no_fault_is_refused():
    """f1 and f2 both enter y1 only, so the residual blind to one is blind to the other: a DesignError, not two
    identical residuals [0, 1, -1] that see nothing, and no warning."""
    m = TransferMatrixModel.from_strings([["0"], ["1"]])
    faults = {"f1": ["1/(s**2+1)", "0"], "f2": ["1/s", "0"]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DesignError, match=r"residual r1 \(one per fault, blind to f1\) would see no fault: "
                                              r"every residual blind to f1 is blind to f2 as well"):
            design_structured_residuals(m, faults=faults)
    with pytest.raises(DesignError, match=r"residual r1 .* f_y1 is the only fault"):
        design_structured_residuals(m, faults=["f_y1"])
    with pytest.warns(StructureWarning, match="f1, f2 are seen by no residual"):   # a structure given: a warning
        d = design_structured_residuals(m, faults=faults, structure=[{"f2"}])
    assert d.signature.matrix.tolist() == [[0, 0]]


def test_verify_rejects_an_unstable_fault_response():
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"f": [1 / (s - 1), 0]}, structure=[[1]])
    d.Q_rows[0] = [d.algebra.to_field(x) for x in (1, 0, -1 / (s + 1))]     # the unstabilised row
    d._cache.clear()
    d.Rf_rows[0] = [d.algebra.to_field(1 / (s - 1))]
    with pytest.raises(DesignError, match=r"Rf\[r1,f\] has an unstable pole"):
        d.verify()


def test_structure_leaving_a_detectable_fault_unseen_warns():
    """One residual with a given row is a legitimate design: the unseen (but detectable) fault is a warning."""
    m = TransferMatrixModel.from_file("models/servo.toml")
    with pytest.warns(StructureWarning, match="f_y2 are seen by no residual"):
        d = design_structured_residuals(m, structure=[[1, 0, 1]])
    assert d.signature.matrix.tolist() == [[1, 0, 1]] and d.verify()


def test_truly_undetectable_fault_still_refused():
    g = [["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]]
    m = TransferMatrixModel.from_strings(g, Gd=g)          # the disturbance enters exactly like u
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DesignError, match="f_u undetectable"):
            design_structured_residuals(m, faults=["f_y1", "f_u"])


# ---------------------------------------------------------------------------------------- least order, checked
def _generators_of_degree(G: sp.Matrix, blind_cols: list[sp.Matrix], deg: int) -> list[sp.Matrix]:
    """A basis (over QQ) of the polynomial rows of degree <= deg on [y; u] that annihilate [[G, B], [I, 0]]:
    solved directly from the coefficients, independently of the library's polynomial algebra."""
    ny, nu = G.shape
    cols = [sp.Matrix.vstack(G[:, j], sp.eye(nu)[:, j]) for j in range(nu)]
    cols += [sp.Matrix.vstack(c, sp.zeros(nu, 1)) for c in blind_cols]
    n = ny + nu
    coeffs = sp.symbols(f"c0:{n * (deg + 1)}")
    row = [sum(coeffs[k * n + i] * s ** k for k in range(deg + 1)) for i in range(n)]
    eqs = []
    for c in cols:
        num = sp.together(sum(row[i] * c[i] for i in range(n)))
        eqs += sp.Poly(sp.fraction(num)[0], s).all_coeffs()
    A = sp.Matrix([[sp.diff(e, x) for x in coeffs] for e in eqs]) if eqs else sp.zeros(0, len(coeffs))
    return [sp.Matrix([[sum(v[k * n + i] * s ** k for k in range(deg + 1)) for i in range(n)]]) for v in A.nullspace()]


@pytest.mark.parametrize("seed", range(6))
def test_chosen_order_is_the_least_over_all_generators(seed):
    """Random stable 2x1 and 3x1 plants, a residual that must see f_y1 (and f_y3) and be blind to f_y2: no
    polynomial generator row of lower degree sees all of them (checked by solving for every row of that degree),
    and the design's row has exactly the degree it reports."""
    rng = np.random.default_rng(seed)
    ny = 2 + seed % 2
    entries = []
    for _ in range(ny):
        a, b = (int(x) for x in rng.integers(1, 4, 2))
        k = int(rng.integers(1, 3))
        entries.append([k / ((s + a) * (s + b)) if rng.random() < 0.5 else k / (s + a)])
    G = sp.Matrix(entries)
    m = TransferMatrixModel(G)
    structure = [[1, 0] + [0] * (ny - 2)] if ny == 2 else [[1, 0, 1]]
    faults = [f"f_y{i + 1}" for i in range(ny)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", StructureWarning)     # f_y2 is seen by no residual: on purpose
            d = design_structured_residuals(m, faults=faults, structure=structure, poles=-4)
    except DesignError:
        pytest.skip("specification infeasible for this draw")
    order = d.orders[0]
    assert order == d.least_orders[0] and d.verify()
    blind = [sp.eye(ny)[:, j] for j, v in enumerate(structure[0]) if v == 0]
    targets = [j for j, v in enumerate(structure[0]) if v == 1]       # sensor fault f_yj reads entry j of v
    for deg in range(order):
        rows = _generators_of_degree(G, blind, deg)
        # a generic combination of the rows of this degree sees f_yj iff one of them does: not all targets at once
        assert not all(any(v[j] != 0 for v in rows) for j in targets)
    for combo in itertools.islice(_generators_of_degree(G, blind, order), 8):
        assert all(sp.Poly(x, s).degree() <= order for x in combo if x != 0)


def test_improper_fault_column_gets_a_proper_response():
    """A process fault entering through s (a rate fault): the column is improper, the residual's response to it
    is made proper by raising the filter's order; the paper's normalization refuses it by name."""
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"f": [s, 0]}, structure=[[1]])
    assert sp.simplify(d.Rf[0, 0] - s / (s + 1)) == 0 and d.orders == (2,) and d.verify()
    with pytest.raises(DesignError, match="response to f is improper with the paper's normalization"):
        design_structured_residuals(m, faults={"f": [s, 0]}, structure=[[1]], normalize="paper")


@pytest.mark.parametrize("column, match", [
    (["exp(s)", "0"], r"fault 'f'\[0\]: function call 'exp'"),
    (["1/(s+1)", "sqrt(s)"], r"fault 'f'\[1\]: function call 'sqrt'"),
    ([sp.I * s, 0], r"fault 'f': entry 0 \(y1\) .* complex coefficients"),
])
def test_bad_fault_columns_name_the_fault(column, match):
    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    with pytest.raises(DesignError, match=match):
        design_structured_residuals(m, faults={"f": column})


# ------------------------------------------------------------------- strong detectability at a frequency
def test_rate_fault_is_seen_only_transiently_by_steps():
    """A fault entering through s/(s+3) (a rate): Rf(0) = 0, so a step of it fades from the residual. The signature
    marks the entry 1*, isolability(frequency=0) answers for constant faults, signature_at(I w) for sinusoids."""
    from fdi_symbolic.errors import SignatureError

    m = TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]]))
    d = design_structured_residuals(m, faults={"rate": [s / (s + 3), 0], "f_y2": "f_y2"},
                                    structure=[[1, 1], [1, 0]])
    sig = d.signature
    assert sig.matrix.tolist() == [[1, 1], [1, 0]] and sig.persistent.tolist() == [[0, 1], [0, 0]]
    assert "1*" in sig.table() and "Rf(0) = 0" in sig.table()
    assert sig.isolability() == "weak" and sig.isolability(frequency=0) == "none"   # a step of rate looks like none
    assert d.signature_at(0).matrix.tolist() == [[0, 1], [0, 0]]
    assert d.signature_at(sp.I * 2).matrix.tolist() == [[1, 1], [1, 0]]
    with pytest.raises(SignatureError, match="frequency must be None or 0"):
        sig.isolability(frequency=1.0)
    with pytest.raises(DesignError, match="s0 must be a finite number"):
        d.signature_at(sp.oo)


def test_paper_signature_persists_for_steps():
    d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
    assert d.signature.isolability(frequency=0) == "strong" and "1*" not in d.signature.table()


# --------------------------------------------------------------------------- models without control inputs
def test_model_without_inputs_triplex_level_sensors(tmp_path):
    """nu = 0: three level sensors of one tank driven only by an unmeasured inflow (a disturbance).  The residuals
    are the sensor comparisons; they realize, generate code and monitor like any other."""
    from fdi_symbolic import realize
    from fdi_symbolic.codegen import emit
    from fdi_symbolic.monitor import ResidualMonitor

    m = TransferMatrixModel(sp.zeros(3, 0), inputs=[], outputs=["h1", "h2", "h3"], Gd=sp.Matrix([[1 / (s + 1)]] * 3))
    assert (m.ny, m.nu, m.inputs) == (3, 0, ())
    d = design_structured_residuals(m, structure=[[0, 1, 1], [1, 0, 1], [1, 1, 0]])
    assert d.faults == ("f_h1", "f_h2", "f_h3") and d.Q.tolist() == [[0, 1, -1], [1, 0, -1], [1, -1, 0]]
    assert d.verify() and d.orders == (0, 0, 0)
    f = realize(d, Ts=0.01)
    assert f.nz == 3 and f.nx == 0
    assert [p.name for p in emit(f, tmp_path, "tri")] == ["tri.c", "tri.h", "tri.py", "tri.manifest.json"]
    Y = np.zeros((100, 3))
    Y[50:, 1] = 1.0
    mon = ResidualMonitor(f, [0.1, 0.1, 0.1], mask=0.0)
    assert mon.run(Y).isolated == "f_h2" and mon.step([0.0, 0.0, 0.0], []).decision == "no fault"


# ------------------------------------------------------------------------------ Varga's book examples
@pytest.mark.parametrize("example, G, Q, Rf", [
    # Varga, Solving Fault Diagnosis Problems (2017), Example 5.3 (FaultDetectionTools.jl Examples/Ex5_3.jl):
    # stable plant, efdsyn with sdeg = -3, rdim = 1: a first-order filter with its pole at -3
    ("5.3", [["(s+1)/(s+2)"], ["(s+2)/(s+3)"]],
     [0, 1, -(s + 2) / (s + 3)], [(s + 2) / (s + 3), 1]),
    # Example 5.4 (Examples/Ex5_4.jl): the same with an unstable plant; [Q1 Rf1] by a stable left coprime
    # factorization with stability degree -3: still one pole at -3, and the unstable plant pole s = 3 is a zero
    # of the filter
    ("5.4", [["(s+1)/(s-2)"], ["(s+2)/(s-3)"]],
     [0, (s - 3) / (s + 3), -(s + 2) / (s + 3)], [(s + 2) / (s + 3), (s - 3) / (s + 3)]),
])
def test_varga_efdp_examples(example, G, Q, Rf):
    """Exact fault detection with a disturbance on y1: Gd = [(s-1)/(s+2); 0], faults Gf = [Gu, [0; 1]] (the
    actuator and the second sensor).  The least-order residual, normalized as in the book (Rf[0, 0](inf) = 1),
    reproduces the published Q and Rf exactly."""
    m = TransferMatrixModel.from_strings(G, Gd=[["(s-1)/(s+2)"], ["0"]])
    d = design_structured_residuals(m, faults=["f_u", "f_y2"], structure=[[1, 1]], poles=-3, scaling=None)
    assert d.orders == (1,) == d.least_orders and d.generator_indices == ((1,),)
    assert all(sp.simplify(a - b) == 0 for a, b in zip(d.Q, Q))
    assert all(sp.simplify(a - b) == 0 for a, b in zip(d.Rf, Rf))
    assert d.signature.matrix.tolist() == [[1, 1]] and d.verify()


@pytest.mark.parametrize("seed", range(8))
def test_rf_stable_whenever_verify_passes(seed):
    """Random 2x1 plants with a process fault whose column has a random (possibly unstable) pole: whenever the
    design is feasible and verify() passes, every entry of Rf has its poles in the open left half plane
    (checked here with sympy's roots, independently of verify)."""
    rng = np.random.default_rng(50 + seed)
    a, b = (int(x) for x in rng.integers(1, 5, 2))
    p = int(rng.integers(-3, 4))
    G = sp.Matrix([[1 / (s + a)], [2 / (s + b)]])
    m = TransferMatrixModel(G)
    col = [1 / (s - p), 0] if seed % 2 else [0, (s + 1) / ((s - p) * (s + 2))]
    try:
        other = "f_y2" if seed % 2 else "f_y1"          # r1 is blind to the sensor the fault does not enter
        d = design_structured_residuals(m, faults={"f": col, other: other}, structure=[[1, 0], [1, 1]], poles=-2)
    except DesignError:
        pytest.skip("infeasible draw")
    assert d.verify()
    for e in d.Rf:
        if e != 0:
            den = sp.fraction(sp.cancel(e))[1]
            assert all(sp.re(r) < 0 for r in sp.roots(sp.Poly(den, s), multiple=True)), (e, p)


def test_generated_filter_is_the_least_order_one(tmp_path):
    """The code generator emits what the design chose: the static parity relation of the two-output plant above has
    no state, and the three-tank default design realizes in at most 2+2+1+1+1 states."""
    from fdi_symbolic import realize
    from fdi_symbolic.codegen import emit
    from tests.conftest import THREE_TANK, THREE_TANK_D

    m = TransferMatrixModel(sp.Matrix([[1 / ((s + 1) * (s + 2))], [2 / ((s + 1) * (s + 2))]]))
    f = realize(design_structured_residuals(m, faults=["f_y1"], structure=[[1]]), Ts=0.01)
    assert f.nx == 0 and "tri" not in [p.stem for p in emit(f, tmp_path / "a", "parity")]
    path = tmp_path / "tanks.toml"
    path.write_text(THREE_TANK.replace("/D", "/" + THREE_TANK_D))
    tanks = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(tanks)
    assert d.orders == (2, 2, 1, 1, 1) == d.least_orders
    assert realize(d, params=tanks.nominal, Ts=1.0).nx <= 7


# ------------------------------------------------ process faults, python-control systems, summaries, poles
def test_extra_faults_add_process_faults_to_the_defaults():
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]])
    d = design_structured_residuals(m, extra_faults={"leak": ["1/(s+1)", "0", "0"]}, poles=-2)
    assert d.faults == ("f_y1", "f_y2", "f_y3", "f_u", "leak") and d.verify()
    only = design_structured_residuals(m, faults={"leak": ["1/(s+1)", "0", "0"], "f_y2": "f_y2"}, poles=-2)
    assert only.faults == ("leak", "f_y2")                      # a mapping replaces the defaults, as documented
    with pytest.raises(DesignError, match="not unique"):
        design_structured_residuals(m, extra_faults={"f_u": ["1", "0", "0"]})


def test_residual_generator_and_filter_as_python_control_systems():
    import control

    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    Q = d.to_control()
    assert Q.input_labels == ["y1", "y2", "u"] and Q.output_labels == ["r1", "r2", "r3"]
    assert float(control.dcgain(Q)[0, 1]) == pytest.approx(1.0)           # r1 = y2 - G2 u
    from fdi_symbolic import realize

    f = realize(d, params=m.nominal, Ts=0.001)
    sys = f.to_control()
    assert sys.dt == 0.001 and np.allclose(control.dcgain(sys), control.dcgain(Q), rtol=1e-6)
    t, y = control.step_response(sys[0, 2], T=np.arange(0, 5, 0.001))
    assert y[-1] == pytest.approx(float(control.dcgain(Q)[0, 2]), rel=1e-2)


def test_design_summary_names_blind_sets_duplicates_and_indistinguishable_faults(tmp_path, capsys):
    """A leak that enters exactly like the y1 sensor fault: the residual blind to it is r1 again, and the two
    faults cannot be told apart; the summary (repr and CLI) says so instead of only 'isolability: none'."""
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]])
    d = design_structured_residuals(m, extra_faults={"leak": ["1/(s+1)", "0", "0"]}, poles=-2)
    lines = d.summary_lines()
    assert lines[0] == "r1: blind to f_y1; order 1" and "r5: blind to leak; order 1" in lines
    assert "duplicate residuals: r1 = r5" in lines and "indistinguishable: f_y1 / leak" in lines
    assert "duplicate residuals: r1 = r5" in str(d)
    paper = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
    assert paper.summary_lines()[2] == "r3: blind to f_u; order 2 (least order 1)" and paper.duplicates() == []
    from fdi_symbolic.cli import main

    assert main(["design", "models/servo.toml"]) == 0
    assert "r3: blind to f_u; order 2 (least order 1)" in capsys.readouterr().out


def test_long_equations_are_summarized_and_latex_has_a_signature_table(tmp_path, capsys, monkeypatch):
    import fdi_symbolic.design as design_module
    from fdi_symbolic.cli import main
    from tests.conftest import THREE_TANK, THREE_TANK_D

    monkeypatch.setattr(design_module, "_MAX_EQUATION_CHARS", 500)     # the tanks' r4, r5 are about 590 long

    path = tmp_path / "tanks.toml"
    path.write_text(THREE_TANK.replace("/D", "/" + THREE_TANK_D))
    assert main(["design", str(path), "--normalize", "paper"]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) < 600 and "characters: see design.residual_equations()" in out
    assert main(["design", "models/servo.toml", "--latex"]) == 0
    out = capsys.readouterr().out
    assert r"\begin{tabular}" in out and r"$r_{1}$ & 0 & 0 & 1 & 1 \\" in out


def test_default_poles_follow_the_plant_and_far_poles_warn(tmp_path):
    """The tanks' time constants are near 90 s; the default filter poles sit at the
    plant's slowest stable pole (0.0454 rad/s) instead of s = -1, said in pole_note; poles more than 100 times
    below the slowest stable pole or above the fastest (0.936 rad/s) give a TimeScaleWarning.  A symbolic model
    without values keeps s = -1 (and says why)."""
    from fdi_symbolic.errors import TimeScaleWarning
    from tests.conftest import THREE_TANK, THREE_TANK_D

    path = tmp_path / "tanks.toml"
    path.write_text(THREE_TANK.replace("/D", "/" + THREE_TANK_D))
    tanks = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(tanks)
    assert d.pole_note.startswith("filter poles at s = -0.0454 (the plant's slowest stable pole")
    assert d.summary_lines()[0] == d.pole_note
    den = sp.fraction(sp.cancel(d.Q[0, 1]))[1]
    assert all(abs(complex(r) + 0.0454) < 1e-9 for r in sp.Poly(den, s).all_roots())
    with pytest.warns(TimeScaleWarning, match=r"more than 100 times away from the plant's stable poles \(0\.0454 to "
                      r"0\.936 rad/s\)"):
        design_structured_residuals(tanks, poles=-200)       # 200 rad/s: 214 times the fastest pole
    with pytest.warns(TimeScaleWarning, match="more than 100 times away"):
        design_structured_residuals(tanks, poles=-0.0004)    # 113 times below the slowest
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimeScaleWarning)
        design_structured_residuals(tanks, poles=-5)         # 5 times the fastest pole: the plant's time scale
    sym = design_structured_residuals(TransferMatrixModel.from_strings([["K/(T*s+1)"], ["1/(s+2)"]],
                                                                       positive=["K", "T"]))
    assert "s = -1 (the plant has parameters without nominal values)" in sym.pole_note


def test_plant_poles_on_an_irreducible_cubic(tmp_path):
    """poles="plant" on the tanks, whose common denominator is an irreducible cubic of higher degree than the
    rows (not "0 suitable pole(s)"): the rows take the plant factors that fit and the rest
    at the plant's slowest stable pole."""
    from tests.conftest import THREE_TANK, THREE_TANK_D

    path = tmp_path / "tanks.toml"
    path.write_text(THREE_TANK.replace("/D", "/" + THREE_TANK_D))
    d = design_structured_residuals(TransferMatrixModel.from_file(path), poles="plant")
    assert d.orders == (2, 2, 1, 1, 1) and d.verify()
    for q in d.Q:
        den = sp.fraction(sp.cancel(q))[1]
        assert sp.Poly(den, s).degree() <= 2


# ------------------------------------------------------------------- pickling, size limits, residual names


def _pickle_and_deepcopy(obj):
    import copy
    import pickle

    return [pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj)]


@pytest.mark.parametrize("which", ["servo", "three_tank", "symbolic"])
def test_design_pickles_and_deep_copies_with_the_same_residuals(which):
    """sympy's rings do not pickle (RuntimeError from PolyRing.__getstate__); a design round-trips
    through pickle and deepcopy, and the copy holds working field elements that give the same residuals and the
    same realization (Dask, multiprocessing, notebook caches)."""
    from fdi_symbolic import realize

    if which == "symbolic":
        m = TransferMatrixModel.from_strings([["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]], positive=["K1", "K2", "T1", "T2"])
    else:
        m = TransferMatrixModel.from_file(f"models/{which}.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design_structured_residuals(m, **{**({} if which == "symbolic" else m.design_options()), "scaling": "dc"})
    for c in _pickle_and_deepcopy(d):
        assert c is not d and c.algebra is not d.algebra
        assert c.residual_equations() == d.residual_equations()
        assert c.Q == d.Q and c.Rf == d.Rf and c.Rd == d.Rd
        assert c.Q_rows == d.Q_rows and c.Rf_rows == d.Rf_rows          # exact field elements, numerator and denominator
        assert c.signature.table() == d.signature.table() and c.verify()
        assert c.algebra.to_sympy(c.Q_rows[0][0] * 2) == 2 * d.Q[0, 0]   # elements of the rebuilt field work
        if which == "symbolic":
            f0, f1 = (realize(x, params=None, Ts=1e-3) for x in (d, c))
            assert f0.symbolic == f1.symbolic
        else:
            Ts = 1e-3 if which == "servo" else 1.0
            f0, f1 = (realize(x, params=m.nominal, Ts=Ts) for x in (d, c))
            assert all(np.array_equal(a, b) for a, b in zip((f0.A, f0.B, f0.C, f0.D), (f1.A, f1.B, f1.C, f1.D)))


def _wide(nu):
    return TransferMatrixModel(sp.Matrix([[1 / (s + j + 1) for j in range(nu)]]))


@pytest.mark.parametrize(
    "make, kwargs, match",
    [
        (lambda: TransferMatrixModel(sp.Matrix([[1 / (s + i + 1)] for i in range(49)])), {},
         r"49 outputs: at most 48 are designed \(design.MAX_OUTPUTS\), because the exact design's time grows"),
        (lambda: _wide(33), {}, r"33 inputs: at most 32 .*design.MAX_INPUTS"),
        (lambda: TransferMatrixModel(sp.Matrix([[1 / (s + 1)], [1 / (s + 2)]])),
         {"faults": {f"p{i}": [1 / (s + i + 1), 0] for i in range(65)}}, r"65 faults: at most 64 .*design.MAX_FAULTS"),
        (lambda: TransferMatrixModel.from_file("models/servo.toml"), {"structure": [["f_y1"]] * 65},
         r"65 residuals in the structure: at most 64 .*design.MAX_RESIDUALS"),
        (lambda: TransferMatrixModel.from_file("models/servo.toml"), {"structure": [[0, 1, 1]] * 5000},
         r"5000 residuals in the structure: at most 64"),
    ],
)
def test_design_refuses_sizes_beyond_its_limits_at_once(make, kwargs, match):
    """Models and structures beyond the stated sizes are refused before any work, with one
    DesignError naming the limit and why (unbounded, 48 outputs take a minute; 400 structure rows 29 s; 200 outputs hours)."""
    m = make()
    with pytest.raises(DesignError, match=match):
        design_structured_residuals(m, **kwargs)


def test_many_inputs_get_least_order_rows_and_a_long_design_reports_progress(capfd):
    """No size cliff -- 2 x 12 (more than 10 inputs) gets least-order rows, not the primary-residual rows with
    least_orders None: every residual
    reads one output, y_i - G_i u of order 12 (the row's 12 distinct poles).  progress=True writes plain lines with
    the time left on stderr in a log (nothing without it)."""
    m = TransferMatrixModel(sp.Matrix([[1 / (s + i + j + 1) for j in range(12)] for i in range(2)]))
    d = design_structured_residuals(m, progress=True)
    assert None not in d.least_orders and d.least_orders == d.orders and d.verify()
    # a sensor fault's residual reads the other output: y_i - G_i u, its 12 distinct poles; an actuator fault's
    # decouples u_j with w = [s + j + 2, -(s + j + 1)] (order 1) and keeps the poles of w G: 1..13 but j + 1 for
    # j = 0 and j + 2 for j = 11, all 13 otherwise
    assert d.orders == (12, 12, 13) + (14,) * 10 + (13,)
    err = capfd.readouterr().err.splitlines()
    assert err[-1].startswith(f"design: {len(d.residuals)}/{len(d.residuals)} residuals") and "s left" in err[-1]
    design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"))
    assert capfd.readouterr().err == ""
    with pytest.raises(DesignError, match="progress must be True, False or None"):
        design_structured_residuals(m, progress="yes")


def test_residual_names_never_collide_with_signal_names(tmp_path):
    """The vehicle has an output r2; its residuals are named res1 ... res4 (r1 ... r4 would read
    "r2 = ... r2 ..."), in the equations, the signature and the generated code; names can be given, and a given
    name that is a signal's is refused."""
    from fdi_symbolic import realize
    from fdi_symbolic.codegen import python_source

    from .conftest import vehicle_vx_file

    m = TransferMatrixModel.from_file(vehicle_vx_file(tmp_path))
    d = design_structured_residuals(m)
    assert d.residuals == ("res1", "res2", "res3", "res4") and d.signature.residuals == d.residuals
    lhs = [str(e.lhs) for e in d.residual_equations()]
    assert lhs == list(d.residuals) and not set(lhs) & {*m.outputs, *m.inputs}
    assert "res1: blind to f_r;" in str(d) and "\nr2 = " not in str(d)
    src = python_source(realize(d, params=m.nominal), "veh")
    assert "RESIDUALS = ('res1', 'res2', 'res3', 'res4')" in src
    paper = TransferMatrixModel.from_file("models/servo.toml")
    assert design_structured_residuals(paper, normalize="paper").residuals == ("r1", "r2", "r3")   # no collision
    named = design_structured_residuals(m, residual_names=["yaw", "lat", "gyro", "steer"])
    assert named.residuals == ("yaw", "lat", "gyro", "steer")


@pytest.mark.parametrize("names, match", [
    (["a", "b", "c"], "residual_names has 3 names for 4 residuals"),
    (["a", "b", "c", "r2"], r"residual_names \['r2'\] are names of the model's signals or parameters"),
    (["a", "b", "c", "vx"], r"residual_names \['vx'\] are names of the model's signals"),
    (["a", "b", "a", "c"], "residual_names must be distinct"),
    (["a", "b", "c", "2x"], r"residual_names must be identifiers, got \['2x'\]"),
    ("abcd", "residual_names must be a list of 4 names"),
])
def test_bad_residual_names(tmp_path, names, match):
    from .conftest import vehicle_vx_file

    m = TransferMatrixModel.from_file(vehicle_vx_file(tmp_path))
    with pytest.raises(DesignError, match=match):
        design_structured_residuals(m, residual_names=names)


def test_python_default_scaling_is_the_clis(capsys):
    """One default for the Python API and the CLI: dc scaling, except with normalize="paper";
    model.design_options() gives the effective options, and designing with them is the CLI's design."""
    from fdi_symbolic.cli import main

    tanks = TransferMatrixModel.from_file("models/three_tank.toml")
    assert tanks.design_options() == {"normalize": None, "poles": None, "scaling": "dc"}
    d = design_structured_residuals(tanks)
    assert d.scaling == "dc" and d.scaled_to[0] == "f_h2"
    assert d.Q == design_structured_residuals(tanks, **tanks.design_options()).Q
    assert design_structured_residuals(tanks, scaling="none").scaling is None
    assert main(["design", "models/three_tank.toml"]) == 0
    out = capsys.readouterr().out
    assert "scaled to unit DC gain: " + ", ".join(f"{r} in {f} [m]" for r, f in zip(d.residuals, d.scaled_to)) in out
    servo = TransferMatrixModel.from_file("models/servo.toml")
    paper = design_structured_residuals(servo, normalize="paper")
    assert paper.scaling is None and servo.design_options()["scaling"] is None
    assert str(paper.residual_equations()[0]) == "Eq(r1, -K2*u/(T2*s + 1) + y2)"
    with pytest.raises(DesignError, match="scaling must be 'auto', None, 'dc' or a mapping"):
        design_structured_residuals(tanks, scaling="peak")


# ---------------------------------------------------------------- basis rows weighted by the noise
def _unit_weights(monkeypatch):
    """Unit weights: the generator basis rows combined with weight 1 each, without the noise weighting."""
    import fdi_symbolic.design as design_mod

    monkeypatch.setattr(design_mod, "_weighted_combine",
                        lambda alg, model, gen, gsens, target, rname, pf: design_mod._combine(gsens, target, len(gen),
                                                                                              rname))


@pytest.fixture(scope="module")
def vehicle():
    return TransferMatrixModel.from_file("models/vehicle.toml").substitute()     # at the nominal speed, 25 m/s


def _isolate_gyro_offset(model, design, debounce):
    """A 0.02 rad/s (10x the noise) offset of the second gyro at 10 s, steering step at 3 s, declared noise."""
    from fdi_symbolic import realize
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.monitor import ResidualMonitor
    from fdi_symbolic.plant import simulate_model
    from fdi_symbolic.thresholds import noise_thresholds, response_times

    f = realize(design, Ts=0.01)
    th = noise_thresholds(f, model.noise, 0.1)
    t = np.arange(2000) * 0.01
    u = np.where(t[:, None] > 3.0, 0.02, 0.0)
    after = int((10.0 + response_times(design).max()) / 0.01) + 5      # past every response time and the debounce
    out = []
    for seed in range(3):
        rec = simulate_model(model, u, faults=[SensorOffset("r2", 0.02, 10.0)], seed=seed)
        res = ResidualMonitor(f, th, debounce=debounce).run(rec)
        out.append((res.isolated, set(res.decisions[after:].tolist()), res.false_alarm_count))
    return out


def test_default_design_weights_basis_rows_by_fault_to_noise_ratio(vehicle):
    """The residual blind to the accelerometer, [Den r - Num delta] + [r - r2] with weight 1 each,
    sees the second gyro's offset at ~1e-5 of what it could (smallest step fault 1044 rad/s); weighted by the noise it
    sees every fault it must at a few noise levels, and a 0.02 rad/s r2 offset is isolated after the response time,
    on every seed (with debounce (3, 5) on every sample; without it r1 dips under its threshold a few % of them, and
    those samples are f_r|f_r2: r1 is less sensitive to both than the residuals at 1, so its quiet rules out neither)."""
    from fdi_symbolic.gains import gains_report

    d = design_structured_residuals(vehicle)
    g = gains_report(d, Ts=0.01)
    j = d.faults.index("f_r2")
    assert g.smallest[1, j] < 0.005 and g.smallest[3, j] < 0.005            # r2 and r4 read the gyro offset
    required = d.signature.matrix > 0
    assert np.all(g.smallest[required] < 0.5)                                  # every entry at a few noise levels
    for isolated, later, false_alarms in _isolate_gyro_offset(vehicle, d, (3, 5)):
        assert isolated == "f_r2" and later == {"f_r2"} and false_alarms == 0
    for isolated, later, _ in _isolate_gyro_offset(vehicle, d, None):
        assert isolated == "f_r2" and later <= {"f_r2", "f_r|f_r2"}    # an r1 dip: r1 quiet says nothing


def test_unit_weight_vehicle_design_only_detects_the_gyro_offset(vehicle, monkeypatch):
    """The unit-weight combination (weight 1 each) on the same data: the residual blind to the accelerometer needs an
    offset over 100x the noise to see f_r2 (the weighting above brings it into reach); the monitor, which rules out
    only faults a quiet residual must see in practice, then names f_r2 at best among others, never a wrong fault."""
    from fdi_symbolic.gains import gains_report

    _unit_weights(monkeypatch)
    d = design_structured_residuals(vehicle)
    assert gains_report(d, Ts=0.01).smallest[1, d.faults.index("f_r2")] > 100
    for isolated, _, false_alarms in _isolate_gyro_offset(vehicle, d, (3, 5)):
        assert isolated == "no fault" or "f_r2" in isolated.split("|") or "f_r2" in isolated, isolated
        assert false_alarms == 0


def test_weighted_combination_keeps_paper_rows_and_explicit_servo_rows(monkeypatch):
    """normalize="paper" (eqs. 18-23) is not weighted, and the servo's default rows (one basis row each) are those
    of the unit weights."""
    m = TransferMatrixModel.from_file("models/servo.toml")
    paper, default = design_structured_residuals(m, normalize="paper"), design_structured_residuals(m)
    _unit_weights(monkeypatch)
    assert paper.Q == design_structured_residuals(m, normalize="paper").Q
    assert default.Q == design_structured_residuals(m).Q


def test_pole_rule_is_a_flag_not_a_sentence():
    """The design's pole resolution says which rule its poles follow as a flag (design.pole_rule, PoleRule), not in
    a sentence to match: the default at the plant's slowest stable pole, given poles, the plant's, the paper's, and
    the s = -1 fallback of a model without values."""
    from fdi_symbolic.design import PoleRule, _resolve_poles

    tanks = TransferMatrixModel.from_file("models/three_tank.toml")
    servo = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(tanks)
    assert d.pole_rule is PoleRule.SLOWEST_STABLE and "slowest stable pole" in d.pole_note
    given = _resolve_poles(tanks, None, [-0.05])
    assert given.rule is PoleRule.GIVEN and given.default.follows_plant and given.note is None and not given.far
    assert _resolve_poles(tanks, None, -200).far == (200.0,) and not _resolve_poles(tanks, None, -5).far
    assert design_structured_residuals(servo, poles=[-5.0]).pole_rule is PoleRule.GIVEN
    assert design_structured_residuals(servo, poles="plant").pole_rule is PoleRule.PLANT
    assert design_structured_residuals(servo, normalize="paper").pole_rule is PoleRule.PAPER
    sym = TransferMatrixModel.from_strings([["K/(T*s+1)"], ["1/(s+2)"]], positive=["K", "T"])
    unit = _resolve_poles(sym, None, None)
    assert unit.rule is PoleRule.UNIT and not unit.default.follows_plant and unit.default.value == 1


def test_big_single_input_model_designs_in_bounded_time():
    """40 outputs, one input (567 bytes): the design finishes (progress bar shown) instead of running for minutes."""
    rows = [[f"1/(s+{k})"] for k in range(1, 41)]
    m = TransferMatrixModel.from_strings(rows)
    t = time.perf_counter()
    d = design_structured_residuals(m)
    assert time.perf_counter() - t < 60.0
    assert d.signature.isolability() == "strong"


def test_large_design_is_summarized_not_drawn():
    m = TransferMatrixModel.from_strings([[f"1/(s+{k})"] for k in range(1, 10)])
    text = str(design_structured_residuals(m))
    assert "W = (10 x 9 matrix, too large to display" in text and "r10 = " in text


@pytest.mark.parametrize("given, exact", [
    (-0.011111111111111112, sp.Rational(-1, 90)),        # -1/90 as a float: not a 17-digit decimal
    (-1 / 3, sp.Rational(-1, 3)),
    (-0.05, sp.Rational(-1, 20)),
    (-0.0454, sp.Rational(-227, 5000)),                  # a 3-digit decimal stays what it says
    (sp.Rational(-17904265, 33376392), sp.Rational(-17904265, 33376392)),   # exact values are taken as they are
    (-3, sp.Integer(-3)),
])
def test_float_poles_are_the_shortest_rational_within_the_tolerance(given, exact):
    """A pole given as a decimal becomes the shortest rational within design.POLE_TOLERANCE
    (relative 1e-9), so that --poles=-0.011111111111111112 is the exact -1/90 (not a 31-digit rational, whose
    single-precision coefficients overflow)."""
    from fdi_symbolic.design import POLE_TOLERANCE

    m = TransferMatrixModel.from_strings([["1/(90*s + 1)"], ["2/(90*s + 1)"]])
    d = design_structured_residuals(m, poles=given)
    s = m.s
    dens = {sp.Poly(sp.fraction(sp.cancel(e))[1], s).monic() for e in d.Q if e != 0}
    dens = [p for p in dens if p.degree() > 0]
    assert dens and all(set(sp.roots(p.as_expr(), s)) == {exact} for p in dens)
    assert POLE_TOLERANCE == 1e-9


def test_large_entries_are_printed_without_unbounded_factoring():
    """An entry of more than ``_MAX_FACTOR_TERMS`` terms (a 4x3 plant of 24 parameters has 192-term entries, which
    sympy.factor takes seconds each on) is shown with its common factors pulled out, equal to itself; small entries
    are factored in full; the equations are computed once per design."""
    import random

    from fdi_symbolic import design as dz

    rng = random.Random(2)
    xs = sp.symbols("a0:12", positive=True)
    s = sp.Symbol("s")
    num = sp.Add(*[rng.randint(1, 9) * xs[rng.randrange(12)] * xs[rng.randrange(12)] * s ** rng.randint(0, 3)
                   for _ in range(80)])
    q = 6 * num / (3 * s + 3)
    out = dz._factor_small(q)
    assert sp.cancel(out - q) == 0 and out.has(sp.Integer(2))          # the content 2 pulled out, not expanded away
    assert dz._factor_small((2 * s + 2) / (s**2 + 3 * s + 2)) == 2 / (s + 2)
    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m)
    assert d.residual_equations() == d.residual_equations() and d.residual_equations() is not d.residual_equations()
