"""The design on every family of rational plants (tests/fuzz_plants.py), checked independently of the design code.

``make test`` runs a sized draw (``FDI_FUZZ_EXAMPLES``, default 120, about a minute and a half on one core);
``make fuzz`` a larger one (2,000 plants up to 10 x 5, its count and seed printed).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, event, given, settings

from fdi_symbolic import DesignError, TransferMatrixModel, design_structured_residuals
from fdi_symbolic import design as dz
from fdi_symbolic.errors import InternalError

from .fuzz_plants import FAMILIES, NUMERIC, SYMBOLIC, Case, cases, check_design

ROOT = Path(__file__).resolve().parent.parent
s = sp.Symbol("s")

EXAMPLES = int(os.environ.get("FDI_FUZZ_EXAMPLES", "120"))
MAX_NY, MAX_NU = (int(x) for x in os.environ.get("FDI_FUZZ_MAX", "6x3").split("x"))
MAX_SYM = tuple(int(x) for x in os.environ.get("FDI_FUZZ_MAX_SYMBOLIC", "3x2").split("x"))

#: the smallest plant with one root in two forms (s + 1 and 2 s + 2)
REPRODUCER = [["3/(s+3)", "3/(s+2)"], ["1/(2*s+2)", "3/(s+1)"], ["2/(s+3)", "1/(s+1)"]]


def _design_or_refusal(case: Case):
    m = case.model()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return m, design_structured_residuals(m, progress=False, **case.kwargs())
        except DesignError as exc:        # a legitimate refusal is an answer; it must say why
            assert str(exc) and "internal" not in str(exc).lower()
            return m, None


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
@given(cases(families=FAMILIES, max_ny=MAX_NY, max_nu=MAX_NU, max_symbolic=MAX_SYM))
def test_every_family_designs_exactly_right(case):
    """Plants from every family (non-monic, one root in several forms, repeated roots, lightly damped modes, zeros
    near poles, unstable poles, three symbolic families), with disturbances, process faults, given poles and given
    structures: a design or a DesignError, never another exception; every design decoupled, blind where its
    signature says 0 and only there, proper and stable, checked by sympy at random points from the plant alone."""
    m, d = _design_or_refusal(case)
    event(f"{case.family}: {'designed and checked' if d is not None else 'refused (DesignError)'}")
    if d is not None:
        check_design(case, m, d)


@settings(max_examples=max(10, EXAMPLES // 6), deadline=None, suppress_health_check=list(HealthCheck))
@given(cases(families=NUMERIC, max_ny=3, max_nu=2))
def test_least_orders_equal_the_stacked_search_on_small_plants(case):
    """On small numeric plants of every numeric family the least orders and minimal indices equal those of the
    exact stacked search (the minimal basis of ``[[G, Gd, g_blind], [I, 0, 0]]``, degree by degree)."""
    from .test_design_property import _stacked_least_orders

    m, d = _design_or_refusal(case)
    if d is None:
        return
    ref = _stacked_least_orders(m, d)
    assert d.generator_orders == tuple(r[0] for r in ref)
    assert d.generator_indices == tuple(r[1] for r in ref)


def test_the_reproducer_designs_and_verifies():
    """The 3 x 2 plant with ``1/(2 s + 2)`` beside ``3/(s + 1)`` (one root in two forms): it designs with the
    default options, passes ``verify()`` and the independent check."""
    m = TransferMatrixModel.from_strings(REPRODUCER)
    d = design_structured_residuals(m, progress=False)
    assert d.verify()
    check_design(Case("shared-root", m.G), m, d, points=3)
    from .test_design_property import _stacked_least_orders

    ref = _stacked_least_orders(m, d)
    assert d.generator_orders == tuple(r[0] for r in ref)


#: the fuzz draw on which the guided basis search ran for minutes: twelve symbolic parameters and a given structure
SYMBOLIC_STRUCTURE = {"K11": 7.75, "T11": 5.501, "K12": 0.502, "T12": 5.753, "K21": 3.754, "T21": 9.755,
                      "K22": 3.256, "T22": 4.257, "K31": 5.758, "T31": 8.759, "K32": 7.51, "T32": 3.511}


def test_a_symbolic_plant_with_a_given_structure_designs_and_checks():
    """The 3 x 2 plant ``K_ij / (T_ij s + 1)`` with all twelve parameters symbolic and the structure
    ``[{f_y1, f_y2}, {f_y1, f_u1}, {f_u2, f_u1}]`` (a fuzz draw whose one null row on the three outputs came from a
    Sylvester system over the parameters' ring): it designs, and the independent check passes at random points."""
    G = sp.Matrix(3, 2, lambda i, j: sp.Symbol(f"K{i + 1}{j + 1}", positive=True)
                  / (sp.Symbol(f"T{i + 1}{j + 1}", positive=True) * s + 1))
    structure = [{"f_y1", "f_y2"}, {"f_y1", "f_u1"}, {"f_u2", "f_u1"}]
    case = Case("sym-entry", G, params=dict(SYMBOLIC_STRUCTURE), options={"structure": structure})
    m, d = _design_or_refusal(case)
    assert d is not None
    check_design(case, m, d)
    # r2 is blind to f_y1 and f_u1: on y2, y3 alone, the two outputs' responses to u1 cancel
    K21, K31, T21, T31 = (sp.Symbol(n, positive=True) for n in ("K21", "K31", "T21", "T31"))
    q = d.Q[1, :3]
    assert q[0] == 0
    assert sp.simplify(q[1] * K21 / (T21 * s + 1) + q[2] * K31 / (T31 * s + 1)) == 0


def test_a_second_order_plant_whose_weights_stalled_scipy_nnls_designs_and_checks():
    """The 8 x 4 plant of lightly damped second-order entries (a ``make fuzz`` draw) on which scipy's non-negative
    least squares, in the choice of a residual's weights, stopped at its iteration limit with a RuntimeError: it
    designs, and the independent check passes."""
    rows = [
        ["3/(25*s^2 + 54*s + 900)", "1/(250*s^2 + 540*s + 9000)", "3/(125*s^2 + 40*s + 125)", "-8/(125*s^2 + 80*s + 2000)"],
        ["1/(125*s^2 + 90*s + 500)", "-2/(125*s^2 + 10*s + 125)", "-5/(s + 8)", "1/(s + 2)"],
        ["6/(125*s^2 + 60*s + 500)", "-3/(25*s^2 + 24*s + 900)", "3/(50*s^2 + 28*s + 200)", "-2/(125*s^2 + 200*s + 3125)"],
        ["7/(25*s^2 + 50*s + 625)", "-8/(25*s^2 + 4*s + 100)", "0", "-1/(25*s^2 + 16*s + 100)"],
        ["3/(125*s^2 + 150*s + 3125)", "8/(4*s + 7)", "3/(s + 8)", "7/(s + 8)"],
        ["0", "3/(125*s^2 + 105*s + 1125)", "-2/(s + 8)", "0"],
        ["0", "0", "2/(s + 8)", "4/(125*s^2 + 120*s + 4500)"],
        ["8/(s + 2)", "3/(4*s + 7)", "6/(125*s^2 + 80*s + 2000)", "-1/(125*s^2 + 60*s + 1125)"]]
    m = TransferMatrixModel.from_strings(rows)
    d = design_structured_residuals(m, progress=False)
    check_design(Case("second-order", m.G), m, d, points=1)


def test_weights_without_a_converged_nnls_are_none(monkeypatch):
    """Where scipy's NNLS fails for every sign pattern, the max-min weights are None (the design then keeps its
    other choice), not a RuntimeError."""
    import scipy.optimize

    def stalls(*args, **kwargs):
        raise RuntimeError("Maximum number of iterations reached.")

    monkeypatch.setattr(scipy.optimize, "nnls", stalls)
    assert dz._max_min_ratio(np.array([[1.0, 0.5], [0.2, 1.0]]), np.eye(2)) is None


def test_the_null_row_from_minors_equals_the_sylvester_system():
    """On ``rank + 1`` rows the one null row from the signed maximal minors over their gcd equals (after
    normalization) the row of the exact Sylvester system of the same degree, on a plant with two parameters."""
    from fdi_symbolic.polyalg import RationalAlgebra, _specializer, _SylvesterSystem

    a, b = sp.symbols("a b", positive=True)
    alg = RationalAlgebra(s, (a, b))
    ring = alg.ring
    cols = [[ring(1), ring(0), ring(0)],
            [ring(a * (s + b) * (s + 2)), ring(b * (s + 1) * (s + 2)), ring((a + b) * (s + 1) * (s + b))]]
    sub = [[c[1], c[2]] for c in cols]
    alg0, _ = alg._point()
    at = _specializer(alg0, [3, 5])
    sub0 = [[at(x) for x in c] for c in sub]
    ref = _SylvesterSystem(alg, sub, 2)
    d = next(d for d in range(ref.bound + 1) if ref.rows(d))
    mine = alg._null_row_by_minors(sub, sub0, 1, d)
    assert len(mine) == 1
    want = alg.primitive(ref.rows(d)[0])
    assert [alg.to_sympy(x) for x in mine[0]] == [alg.to_sympy(x) for x in want]
    assert alg._null_row_by_minors(sub, sub0, 1, d + 1) == []


def test_the_three_tank_plant_from_a_control_statespace():
    """The three tanks at their nominal values through a python-control ``StateSpace`` (floats: denominators that
    are not monic): it designs and verifies."""
    import control

    Ar, c13, c32, c20 = 1.5, 0.5, 0.4, 0.3
    A = np.array([[-c13, 0, c13], [0, -c32 - c20, c32], [c13, c32, -c13 - c32]]) / Ar
    B = np.array([[1, 0], [0, 1], [0, 0]]) / Ar
    m = TransferMatrixModel.from_control(control.ss(A, B, np.eye(3), 0), name="tanks")
    d = design_structured_residuals(m, progress=False)
    assert d.verify()
    check_design(Case("nonmonic", m.G), m, d)


def test_the_reproducer_under_python_O():
    """``python -O`` removes asserts: the design is the same (no assert guards it) and still verified."""
    code = ("from fdi_symbolic import TransferMatrixModel, design_structured_residuals as D;"
            f"d = D(TransferMatrixModel.from_strings({REPRODUCER!r}), progress=False); print(d.verify(), d.orders)")
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    same = design_structured_residuals(TransferMatrixModel.from_strings(REPRODUCER), progress=False)
    assert out.stdout.strip() == f"True {same.orders}"


def test_a_wrong_row_is_refused_by_the_design_s_own_check(monkeypatch):
    """The check every design runs (``design._prove``): a row that is not decoupled from the input, under any
    interpreter flag, raises InternalError naming the model and the residual, never returns."""
    real = dz._stable_internal_form

    def broken(alg, model, q, cols):
        q, order = real(alg, model, q, cols)
        q = list(q)
        q[-1] = q[-1] + alg.ring.one              # Q_u off by one
        return q, order
    monkeypatch.setattr(dz, "_stable_internal_form", broken)
    m = TransferMatrixModel.from_strings(REPRODUCER, name="repro")
    wrong = r"model .repro., check of residual r[0-9]: (Q_y G \+ Q_u is not zero|it must be blind)"
    with pytest.raises(InternalError, match=wrong):
        design_structured_residuals(m, progress=False)


def test_an_internal_failure_names_the_model_and_the_residual(monkeypatch):
    """An invariant that fails inside the algebra reaches the user as InternalError with the model and the step
    (a RuntimeError, not a bare AssertionError), and the CLI prints it on one line."""
    from fdi_symbolic import polyalg

    def broken(self, *args, **kwargs):
        raise InternalError("generator system: test")
    monkeypatch.setattr(polyalg.RationalAlgebra, "generator_basis_and_indices", broken)
    m = TransferMatrixModel.from_strings(REPRODUCER, name="repro")
    with pytest.raises(InternalError, match=r"model 'repro', residual r1: generator system: test; this is a defect"):
        design_structured_residuals(m, progress=False)
    assert issubclass(InternalError, RuntimeError)


def test_library_code_has_no_assert_statements():
    """No ``assert`` guards an invariant in library code (``python -O`` drops them): every check raises."""
    found = []
    for path in (ROOT / "fdi_symbolic").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Assert):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, found


@pytest.mark.parametrize("family", FAMILIES)
def test_each_family_is_drawn(family):
    """The strategy reaches every family (a family it never drew would be a family never checked)."""
    from hypothesis import find

    c = find(cases(families=(family,)), lambda c: True, settings=settings(database=None))
    assert c.family == family
    if family in SYMBOLIC:
        assert c.G.free_symbols - {s}
    else:
        assert not (c.G.free_symbols - {s})


def test_the_shared_root_family_writes_one_root_in_several_forms():
    """The shared-root family writes one root in several forms: across its draws one root appears as ``s + 1`` and
    ``2 s + 2``."""
    from hypothesis import find

    def two_forms(c: Case) -> bool:
        dens = [sp.Poly(sp.fraction(sp.cancel(x))[1], s) for x in c.G if x != 0]
        lin = {(p.LC(), p.monic()) for p in dens if p.degree() == 1}
        return any(a != b and m == n for a, m in lin for b, n in lin)
    c = find(cases(families=("shared-root",)), two_forms, settings=settings(database=None, max_examples=500))
    assert two_forms(c)



def test_the_wind_turbine_designs_with_its_aerodynamic_torque_decoupled():
    """models/wind_turbine.toml (7 outputs, 2 inputs, the aerodynamic torque as a disturbance, 11 positive
    parameters): the default design is exact (its own check and ``verify()``), blind to the torque, one residual per
    fault, each blind to its own fault and seeing the other faults of its part of the plant (the drive train with the
    converter: 6 faults; the pitch loop: 3), and checked independently at random points."""
    m = TransferMatrixModel.from_file(ROOT / "models" / "wind_turbine.toml")
    assert (m.ny, m.nu, m.nd, len(m.parameters)) == (7, 2, 1, 11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design_structured_residuals(m, progress=False)
    assert d.verify()
    assert all(x == 0 for x in d.Rd)
    assert len(d.residuals) == 9
    assert all(d.signature.matrix[i, i] == 0 for i in range(9))
    assert [int(d.signature.matrix[i].sum()) for i in range(9)] == [5, 5, 5, 5, 5, 2, 2, 5, 2]
    check_design(Case("sym-entry", sp.Matrix(m.G), Gd=sp.Matrix(m.Gd), params=dict(m.nominal)), m, d, points=1)


def test_the_cli_reports_an_internal_error_on_one_line_with_status_1(monkeypatch, capsys):
    """A defect inside the design reaches the command line as one line ``internal error: model ..., step: ...``
    with exit status 1 (a user error is 2), the traceback only with FDI_SYMBOLIC_DEBUG=1."""
    from fdi_symbolic import cli, polyalg

    def broken(self, *args, **kwargs):
        raise InternalError("generator system: test")
    monkeypatch.setattr(polyalg.RationalAlgebra, "generator_basis_and_indices", broken)
    monkeypatch.delenv("FDI_SYMBOLIC_DEBUG", raising=False)
    assert cli.main(["design", str(ROOT / "models" / "servo.toml")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fdi-symbolic: error: internal error: model 'servo', residual r1:")
    monkeypatch.setenv("FDI_SYMBOLIC_DEBUG", "1")
    with pytest.raises(InternalError):
        cli.main(["design", str(ROOT / "models" / "servo.toml")])


@pytest.mark.parametrize("ny", [3, 4])
def test_the_row_column_family_equals_its_numeric_designs(ny):
    """``K_ij / ((a_i s + 1)(b_j s + 1))`` (the family whose output time constants are taken into the basis rows):
    the symbolic design has the orders, least orders and signature of the numeric designs at random parameter
    values, and passes the independent check."""
    import random

    p = lambda n: sp.Symbol(n, positive=True)          # noqa: E731
    G = sp.Matrix(ny, 2, lambda i, j: p(f"K{i + 1}{j + 1}") / ((p(f"a{i + 1}") * s + 1) * (p(f"b{j + 1}") * s + 1)))
    m = TransferMatrixModel(G)
    d = design_structured_residuals(m, progress=False)
    check_design(Case("sym-rowcol", G), m, d, points=1)
    rng = random.Random(11)
    for _ in range(2):
        vals = {x: sp.Rational(rng.randint(11, 99), rng.randint(3, 17)) for x in G.free_symbols - {s}}
        dn = design_structured_residuals(TransferMatrixModel(G.subs(vals)), progress=False)
        assert dn.orders == d.orders and dn.least_orders == d.least_orders
        assert (dn.signature.matrix == d.signature.matrix).all()


def test_realize_refuses_a_design_changed_since_it_was_made():
    """``realize`` (every route to generated code) repeats the design's own check: a design whose row was changed
    after it was made, or such a design pickled and loaded, is refused with InternalError, never realized."""
    import pickle

    from fdi_symbolic import realize

    m = TransferMatrixModel.from_strings(REPRODUCER, name="repro")
    d = design_structured_residuals(m, progress=False)
    assert d.check() and realize(d, Ts=0.01).nx > 0
    alg = d.algebra
    d.Q_rows[0][-1] = d.Q_rows[0][-1] + alg.one
    with pytest.raises(InternalError, match=r"model 'repro', check of residual r1: Q_y G \+ Q_u is not zero"):
        realize(d, Ts=0.01)
    with pytest.raises(InternalError, match="check of residual r1"):
        realize(pickle.loads(pickle.dumps(d)), Ts=0.01)


def test_generated_code_under_python_O_is_decoupled():
    """``python -O`` (no asserts anywhere): the shared-root plant designs right, and its realized filter on
    fault-free, noise-free data of its own simulated plant (slow inputs held between samples) stays far below the
    outputs (|y| up to 7.8)."""
    code = f"""
import numpy as np
from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.plant import simulate_model
m = TransferMatrixModel.from_strings({REPRODUCER!r})
f = realize(design_structured_residuals(m, progress=False), Ts=0.01)
t = np.arange(0, 30, 0.01)
u = np.column_stack([np.sin(0.2 * t), np.cos(0.1 * t)])
rec = simulate_model(m, u, Ts=0.01, noise=0)
r = f.simulate(np.hstack([rec.y, rec.u]))
print(float(np.max(np.abs(r[500:]))), float(np.max(np.abs(rec.y))))
"""
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r, y = (float(v) for v in out.stdout.split()[-2:])
    assert y > 0.5 and r < 1e-2 * y          # the hold between samples against the Tustin filter: about 1e-3


def _tie_model(ties: dict):
    p = lambda n: sp.Symbol(n, positive=True)          # noqa: E731
    G = sp.Matrix(3, 2, lambda i, j: p(f"K{i + 1}{j + 1}") / (p(f"T{i + 1}{j + 1}") * s + 1))
    vals = {f"K{i + 1}{j + 1}": 1.0 + i + 0.5 * j for i in range(3) for j in range(2)}
    vals.update({f"T{i + 1}{j + 1}": 1.0 + 0.3 * i + 0.7 * j for i in range(3) for j in range(2)})
    vals.update(ties)
    return TransferMatrixModel(G, params=vals, name="ties")


def test_a_symbolic_design_says_where_it_does_not_hold_and_refuses_those_values():
    """``K_ij/(T_ij s + 1)`` with nominal ``T12 = T22 = 3``: ``Rf[r4, f_y3]`` carries ``T12 - T22``.  The design
    records the condition, warns that it holds at the nominal values (StructureWarning naming the residual, the fault
    and the factor), prints it in the summary, and realize (so codegen) refuses those values with that sentence;
    at other values it realizes.  Positive parameters alone (``K11 = 0``) are no condition."""
    from fdi_symbolic import realize
    from fdi_symbolic.errors import RealizationError, StructureWarning

    m = _tie_model({"T12": 3.0, "T22": 3.0})
    with pytest.warns(StructureWarning, match=r"does not hold at the model's nominal values \(T12 = 3, T22 = 3\): "
                                              r"r4 loses f_y3 where T12 - T22 = 0"):
        d = design_structured_residuals(m, progress=False)
    at = [c for c in d.conditions if c.at_nominal]
    assert [(c.residual, c.fault, str(c.factor)) for c in at] == [("r4", "f_y3", "T12 - T22")]
    assert not any(c.factor.is_positive for c in d.conditions)
    assert any("condition: r4 loses f_y3 where T12 - T22 = 0 -- which holds at the nominal values" in line
               for line in d.summary_lines())
    with pytest.raises(RealizationError, match=r"does not hold at these parameter values: r4 loses f_y3 where "
                                               r"T12 - T22 = 0"):
        realize(d, params=m.nominal, Ts=0.01)
    with pytest.raises(RealizationError, match="nominal values"):
        realize(d, Ts=0.01)                                    # runtime parameters whose defaults are the nominal ones
    assert realize(d, params={**m.nominal, "T22": 3.5}, Ts=0.01).nx > 0
    assert d.conditions_at({"T22": 3.5}) == []


def test_a_vanishing_denominator_at_the_nominal_values_is_named():
    """Nominal ``T22 = T32``: a residual's filter divides by ``T22 - T32``; the design says so (undefined there) and
    realize refuses it, instead of a design that succeeds and a realization that fails for another reason."""
    from fdi_symbolic import realize
    from fdi_symbolic.errors import RealizationError, StructureWarning

    m = _tie_model({"T22": 3.5, "T32": 3.5})
    with pytest.warns(StructureWarning, match=r"is undefined \(a denominator of its filter vanishes\) where T22 - T32 = 0"):
        d = design_structured_residuals(m, progress=False)
    with pytest.raises(RealizationError, match=r"is undefined .* where T22 - T32 = 0"):
        realize(d, params=m.nominal, Ts=0.01)


def test_conditions_inside_the_declared_box_are_marked():
    """A condition whose factor may vanish inside the declared parameter box is marked ``in_box`` (interval
    enclosure holding 0) and said so in the summary; one the box excludes is not."""
    m = _tie_model({"T12": 3.0, "T22": 3.2})
    m.declare_uncertainty(parameters={"T12": 0.1, "T22": 0.1, "T32": 0.01})
    d = design_structured_residuals(m, progress=False)
    c = next(c for c in d.conditions if str(c.factor) == "T12 - T22")
    assert c.in_box is True and not c.at_nominal
    assert any("T12 - T22 = 0 -- possibly inside the declared parameter box" in line for line in d.summary_lines())
    far = next(c for c in d.conditions if str(c.factor) == "T12 - T32")
    assert far.in_box is False


def test_the_signature_marks_the_entries_a_condition_takes_away():
    """The signature itself says which entry is conditional: ``Rf[r4, f_y3]`` is printed ``1c`` with the condition
    under the table (text, HTML, LaTeX, JSON), a residual whose filter is undefined somewhere is ``r?``, and the
    entries a design holds unconditionally stay plain 1s."""
    from fdi_symbolic.errors import StructureWarning

    with pytest.warns(StructureWarning):
        d = design_structured_residuals(_tie_model({"T12": 3.0, "T22": 3.0}), progress=False)
    sig = d.signature
    k = sig.faults.index("f_y3")
    i = sig.residuals.index("r4")
    assert sig._cell(i, k) == "1c"
    assert ("r4", "f_y3") in sig.conditions and "T12 - T22 = 0 (at the nominal values)" in sig.conditions["r4", "f_y3"]
    marked = {key for key in sig.conditions if key[1] is not None}
    assert marked == {(c.residual, c.fault) for c in d.conditions if c.fault}
    table = sig.table()
    assert "\n1c = lost where a condition holds:\n" in table and "\n  r4 loses f_y3 where T12 - T22 = 0" in table
    plain = [(r, f) for r in sig.residuals for f in sig.faults
             if sig.matrix[sig.residuals.index(r), sig.faults.index(f)] and (r, f) not in sig.conditions]
    assert plain and all(sig._cell(sig.residuals.index(r), sig.faults.index(f)) in ("1", "1*") for r, f in plain)
    assert "1c" in sig._repr_html_() and "1$^c$" in d.signature_latex()
    js = d.to_dict()["signature"]["conditions"]
    assert {"residual": "r4", "fault": "f_y3", "where": sig.conditions["r4", "f_y3"]} in js

    with pytest.warns(StructureWarning):
        d2 = design_structured_residuals(_tie_model({"T22": 3.5, "T32": 3.5}), progress=False)
    undefined = [key for key in d2.signature.conditions if key[1] is None]
    assert undefined and f"{undefined[0][0]}?" in d2.signature.table()
    assert "r? = undefined (a denominator of its filter vanishes):" in d2.signature.table()


def test_the_cli_prints_the_conditional_entries(tmp_path, capsys):
    """``fdi-symbolic design`` on a model file whose nominal values tie ``T12 = T22``: the table shows ``1c`` and
    the legend line names the residual, the fault and the factor."""
    from fdi_symbolic import cli

    p = tmp_path / "ties.toml"
    rows = ", ".join(f'["K{i + 1}1/(T{i + 1}1*s + 1)", "K{i + 1}2/(T{i + 1}2*s + 1)"]' for i in range(3))
    vals = {f"K{i + 1}{j + 1}": 1.0 + i + 0.5 * j for i in range(3) for j in range(2)}
    vals.update({f"T{i + 1}{j + 1}": 1.0 + 0.3 * i + 0.7 * j for i in range(3) for j in range(2)})
    vals.update({"T12": 3.0, "T22": 3.0})
    params = "\n".join(f"[parameters.{k}]\nvalue = {v}\npositive = true\n" for k, v in vals.items())
    p.write_text(f'name = "ties"\ninputs = ["u1", "u2"]\noutputs = ["y1", "y2", "y3"]\n\n{params}\n'
                 f'[transfer]\nG = [{rows}]\n')
    with pytest.warns(Warning):
        assert cli.main(["design", str(p)]) == 0
    out = capsys.readouterr().out
    assert "1c" in out and "1c = lost where a condition holds:" in out and "r4 loses f_y3 where T12 - T22 = 0" in out
