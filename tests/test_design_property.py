"""Property test: random rational matrices with integer coefficients decouple exactly."""

import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_symbolic import DesignError, TransferMatrixModel, design_structured_residuals
from fdi_symbolic.faults import make_faults

s = sp.Symbol("s")

coef = st.integers(min_value=-4, max_value=4)
pole = st.integers(min_value=-5, max_value=5)


@st.composite
def entries(draw):
    if draw(st.integers(0, 5)) == 0:
        return sp.Integer(0)
    nd = draw(st.integers(1, 2))
    den = sp.Mul(*[s - draw(pole) for _ in range(nd)])
    num = sum(draw(coef) * s**k for k in range(draw(st.integers(0, nd)) + 1))
    return sp.cancel(num / den)


@st.composite
def models(draw):
    ny = draw(st.integers(2, 3))
    nu = draw(st.integers(1, 2))
    G = sp.Matrix(ny, nu, lambda i, j: draw(entries()))
    if G.is_zero_matrix:
        G[0, 0] = 1 / (s + 1)
    return G


def _independent_check(G, d):
    ny, nu = G.shape
    Z = sp.Matrix.vstack(G, sp.eye(nu))
    assert all(sp.cancel(x) == 0 for x in d.Q * Z)
    for i, spec in enumerate(d.specs):
        for k, f in enumerate(d.faults):
            col = d.fault_columns[k].column
            val = sp.cancel((d.W.row(i) * col)[0])
            assert (val == 0) == (f in spec.blind or d.signature.matrix[i, k] == 0)
            if f in spec.blind:
                assert val == 0
    for q in d.Q:
        num, den = sp.fraction(sp.cancel(q))
        assert sp.degree(num, s) <= sp.degree(den, s)
        assert all(sp.re(r) < 0 for r in sp.roots(sp.Poly(den, s), multiple=True))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(models())
def test_random_models_decouple_exactly(G):
    m = TransferMatrixModel(G)
    try:
        d = design_structured_residuals(m, poles=-2)
    except DesignError as exc:
        # only legitimate infeasibility: a column set of full rank, or a fault no residual sees
        msg = str(exc)
        assert "no residual exists" in msg or "undetectable" in msg
        if "undetectable" in msg:
            name = msg.split("fault(s) ")[1].split(" undetectable")[0].split(", ")[0]
            f = next(f for f in make_faults(m) if f.name == name)
            # with one single-column blind set per residual, it must be parallel to every other fault column
            others = [g.column for g in make_faults(m) if g.name != name]
            assert all(sp.Matrix.hstack(f.column, o).rank(simplify=True) <= 1 for o in others)
        return
    assert d.verify()
    _independent_check(G, d)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(models(), st.data())
def test_random_single_blind_sets(G, data):
    m = TransferMatrixModel(G)
    names = [f"f_{y}" for y in m.outputs] + [f"f_{u}" for u in m.inputs]
    blind = data.draw(st.sampled_from(names))
    try:
        d = design_structured_residuals(m, structure=[{blind}], poles=-3)
    except DesignError as exc:
        assert "undetectable" in str(exc) or "no residual exists" in str(exc)
        return
    assert d.Rf[0, names.index(blind)] == 0
    _independent_check(G, d)
