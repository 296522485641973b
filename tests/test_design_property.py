"""Property test: random rational matrices with integer coefficients decouple exactly."""

import pytest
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


# ---------------------------------------------------------------------------------------------------------------
# least order from the primary basis equals the stacked (Varga) minimal basis


def _stacked_least_orders(m, d):
    """The reference: per residual, the minimal basis of the stacked ``[[G, Gd, G_B], [I, 0, 0]]`` by the exact
    degree-by-degree search over the parameters (independent of the design's primary basis) and the least degree
    of a combination of its rows that sees the residual's targets; with all its minimal indices."""
    from fdi_symbolic import design as dz
    from fdi_symbolic.structures import _least_order, _row_response

    P = dz._problem(m, d.fault_columns)
    alg, ny, nu = P.alg, m.ny, m.nu
    ident = [[alg.one if k == j else alg.zero for k in range(nu)] for j in range(nu)]
    stack_g = [alg.clear_column([P.G[i][j] for i in range(ny)] + ident[j]) for j in range(nu)]
    stack_gd = [alg.clear_column(list(c) + [alg.zero] * nu) for c in P.Gd_cols if any(c)]
    out = []
    for spec in d.specs:
        prim = dz._primary_residual(P, spec)
        cols = stack_g + stack_gd + [alg.clear_column(list(P.gcols[f]) + [alg.zero] * nu)
                                     for f in prim.blind if any(P.gcols[f])]
        gen = alg.left_minimal_basis(cols, ny + nu, exact_search=True)
        gsens = {f.name: [_row_response(alg, m, v, f, P.gcols[f.name]) for _, v in gen]
                 for f in P.fault_list if f.name in prim.target}
        out.append((_least_order(gen, gsens, prim.target), tuple(dd for dd, _ in gen)))
    return out


@st.composite
def plants(draw):
    """Random numeric plants: unstable poles included, with a disturbance or a process fault at times."""
    ny = draw(st.integers(2, 3))
    nu = draw(st.integers(0, 2))
    G = sp.Matrix(ny, nu, lambda i, j: draw(entries()))
    if nu and G.is_zero_matrix:
        G[0, 0] = 1 / (s + 1)
    kind = draw(st.sampled_from(["plain", "disturbance", "process"]))
    col = sp.Matrix(ny, 1, lambda i, j: draw(entries()))
    if col.is_zero_matrix:
        col[0] = 1 / (s + 2)
    return G, kind, col


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plants())
def test_least_orders_equal_the_stacked_minimal_basis_on_random_plants(case):
    """On 60 random numeric plants (unstable poles, disturbances, process faults) the least order
    (``generator_orders``) and every minimal index equal the stacked basis's, found by the exact search."""
    G, kind, col = case
    ny, nu = G.shape
    if nu == 0:
        G = sp.zeros(ny, 0)
    Gd = col if kind == "disturbance" else None
    extra = {"f_p": list(col)} if kind == "process" else None
    m = TransferMatrixModel(G, Gd=Gd, inputs=None if nu else [])
    try:
        d = design_structured_residuals(m, poles=-2, extra_faults=extra)
    except DesignError:
        return                  # infeasible specifications are test_random_models_decouple_exactly's subject
    ref = _stacked_least_orders(m, d)
    assert d.generator_orders == tuple(r[0] for r in ref)
    assert d.generator_indices == tuple(r[1] for r in ref)


#: the 3 x 2 plant is checked against the numeric design only: the exact stacked search takes 7 minutes on it
SYMBOLIC = [
    (["K1/(T1*s + 1)", "K2/(T2*s + 1)", "K3/(T3*s + 1)"], None),
    pytest.param([["K11/(T11*s + 1)", "K12/(T12*s + 1)"], ["K21/(T21*s + 1)", "K22/(T22*s + 1)"],
                  ["K31/(T31*s + 1)", "K32/(T32*s + 1)"]], None, id="3x2-numeric-only"),
    ([["K1/(T1*s + 1)", "0"], ["K2/(s*(T2*s + 1))", "K3/(T3*s + 1)"], ["0", "K4/(T4*s - 1)"]], ["1/(T1*s + 1)", "1", "0"]),
    ([["K1/(s**2 + a*s + b)"], ["K2*s/(s**2 + a*s + b)"], ["K3/(T3*s + 1)"]], ["0", "1/(T3*s + 1)", "1"]),
]


@pytest.mark.parametrize("G, Gd", SYMBOLIC)
def test_symbolic_least_orders_equal_the_stacked_basis_and_the_numeric_design(G, Gd):
    """On small symbolic plants (an unstable and an integrating entry, disturbances) the least
    orders equal the stacked basis's exact search, and the symbolic design equals the numeric design at random
    parameter values (orders, least orders, signature)."""
    import random

    rows = [g if isinstance(g, list) else [g] for g in G]
    names = sorted({str(x) for r in rows for e in r for x in sp.sympify(e).free_symbols} - {"s"}
                   | ({str(x) for e in Gd for x in sp.sympify(e).free_symbols} - {"s"} if Gd else set()))
    m = TransferMatrixModel.from_strings(rows, Gd=[[x] for x in Gd] if Gd else None, positive=names)
    d = design_structured_residuals(m, poles=-2)
    if m.ny * max(m.nu, 1) < 6:
        ref = _stacked_least_orders(m, d)
        assert d.generator_orders == tuple(r[0] for r in ref)
        assert d.generator_indices == tuple(r[1] for r in ref)
    rng = random.Random(7)
    for _ in range(2):
        vals = {sp.Symbol(n, positive=True): sp.Rational(rng.randint(11, 99), rng.randint(3, 17)) for n in names}
        Gn = m.G.subs(vals)
        mn = (TransferMatrixModel(Gn, Gd=m.Gd.subs(vals)) if Gd else TransferMatrixModel(Gn))
        dn = design_structured_residuals(mn, poles=-2)
        assert dn.orders == d.orders and dn.least_orders == d.least_orders
        assert (dn.signature.matrix == d.signature.matrix).all()


def test_modular_rank_bounds_the_dimensions_from_above():
    """The design's dimension bounds of integer systems: the rank modulo its 31-bit prime equals sympy's rational
    rank on random small matrices, and is lower where the prime divides the only minor (rank can only drop)."""
    import random

    from fdi_symbolic.polyalg import _P, _rank_mod_p

    rng = random.Random(1)
    for _ in range(200):
        n, m = rng.randint(1, 7), rng.randint(1, 7)
        M = [[rng.randint(-3, 3) if rng.random() < 0.6 else 0 for _ in range(m)] for _ in range(n)]
        if n > 1 and rng.random() < 0.3:
            M[-1] = [a + b for a, b in zip(M[0], M[1])]
        assert _rank_mod_p(M, _P) == sp.Matrix(M).rank()
    assert sp.Matrix([[_P, 0], [0, 1]]).rank() == 2 and _rank_mod_p([[_P, 0], [0, 1]], _P) == 1


def test_integer_null_space_is_domainmatrix_s_up_to_positive_scaling():
    """The sparse integer null space (``polyalg._nullspace``) gives, per free column, a positive multiple of
    ``DomainMatrix.nullspace``'s vector (the same reduced echelon form; the rows are made primitive later), on
    random integer matrices with repeated rows, zero rows and large entries."""
    import random

    from sympy import QQ, ZZ
    from sympy.polys.matrices import DomainMatrix

    from fdi_symbolic.polyalg import _nullspace

    rng = random.Random(7)
    for _ in range(400):
        n, m = rng.randint(1, 6), rng.randint(1, 8)
        rows = [[ZZ(rng.choice([0, 0, 1, -1, 2, -5, rng.randint(-10**6, 10**6)])) for _ in range(m)] for _ in range(n)]
        if rng.random() < 0.3:
            rows.append(list(rows[0]))
        if rng.random() < 0.1:
            rows.append([ZZ(0)] * m)
        ref = DomainMatrix(rows, (len(rows), m), ZZ).nullspace().to_list()
        ours = _nullspace(rows, m, ZZ)
        assert len(ours) == len(ref)
        for x, y in zip(ref, ours):
            k = next(i for i, v in enumerate(x) if v)
            ratio = QQ(int(y[k]), int(x[k]))
            assert ratio > 0 and all(QQ(int(b)) == ratio * QQ(int(a)) for a, b in zip(x, y))
    assert _nullspace([[ZZ(0), ZZ(0)]], 2, ZZ) == [[1, 0], [0, 1]]


def test_constant_gcd_is_sympys_where_it_answers():
    """``polyalg._constant_gcd`` proves a multivariate gcd constant from univariate specializations (sound: a common
    factor of positive degree survives a specialization that keeps the leading coefficient), and then equals
    sympy's ``gcd`` (the integer gcd of the contents); it declines (None) whenever a factor is shared."""
    import random

    from sympy import ZZ
    from sympy.polys.rings import ring

    from fdi_symbolic.polyalg import _constant_gcd

    R, s, K, T, c = ring("s,K,T,c", ZZ)
    rng = random.Random(11)
    gens = [s, K, T, c]

    def poly():
        p = R(0)
        for _ in range(rng.randint(1, 4)):
            mono = R(rng.choice([1, -1, 2, -3, 5]))
            for g in gens:
                mono *= g ** rng.choice([0, 0, 1, 2])
            p += mono
        return p

    answered = declined = 0
    for _ in range(3000):
        a, b = poly(), poly()
        shared = rng.random() < 0.4
        if shared:
            f = poly()
            a, b = a * f, b * f
        if rng.random() < 0.3:
            a, b = a * rng.choice([2, -4, 6]), b * rng.choice([3, -6, 4])
        if not a or not b:
            continue
        g = _constant_gcd(R, a, b)
        if g is None:
            declined += 1
            continue
        answered += 1
        assert g == a.gcd(b) and g.is_ground
    assert answered > 500 and declined > 500
    assert _constant_gcd(R, K * T * s + K, K * c * s + K) is None           # K is a common factor
    assert _constant_gcd(R, T * s + 1, c * s + 1) == R(1)
