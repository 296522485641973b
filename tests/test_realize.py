"""Minimal joint realization and discretization (``fdi_symbolic.realize``)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal as sig

from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.errors import RealizationError
from fdi_symbolic.realize import realize

DISTINCT = {"K1": 300.0, "T1": 0.5, "K2": 310.0, "T2": 0.6}


@pytest.fixture(scope="module")
def servo():
    m = TransferMatrixModel.from_file("models/servo.toml")
    return m, design_structured_residuals(m, normalize="paper")


def _exact_Q(design, values, s_value):
    m = design.model
    sub = {m.parameter(k): v for k, v in values.items()}
    sub[m.s] = s_value
    return np.array(design.Q.subs(sub).evalf(), dtype=complex)


def test_mcmillan_degree_paper(servo):
    """residual-math.md section 6: poles -1/T1, -1/T2 each with a rank-2 residue -> 4 states;
    T1 = T2 -> one pole with a rank-2 residue -> 2 states (one realization per residual would use 4)."""
    m, d = servo
    assert realize(d, params=DISTINCT, Ts=1e-3).nx == 4
    assert realize(d, params={**DISTINCT, "T2": 0.5}, Ts=1e-3).nx == 2


@pytest.mark.parametrize("w", [0.01, 1.0, 7.0, 200.0])
def test_continuous_realization_matches_transfer_matrix(servo, w):
    m, d = servo
    f = realize(d, params=DISTINCT, Ts=1e-3)
    A, B, C, D = f.continuous
    H = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
    assert np.allclose(H, _exact_Q(d, DISTINCT, 1j * w), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("method, scipy_method", [("tustin", "bilinear"), ("zoh", "zoh")])
def test_discretization_agrees_with_scipy_and_control(servo, method, scipy_method):
    m, d = servo
    f = realize(d, params=DISTINCT, Ts=1e-3, method=method)
    A, B, C, D = f.continuous
    Ad, Bd, Cd, Dd, _ = sig.cont2discrete((A, B, C, D), 1e-3, method=scipy_method)
    assert np.allclose(f.A, Ad) and np.allclose(f.B, Bd) and np.allclose(f.C, Cd) and np.allclose(f.D, Dd)
    sd = control.sample_system(control.ss(A, B, C, D), 1e-3, method=method)
    for w in (0.5, 30.0):
        z = np.exp(1j * w * 1e-3)
        Hf = f.C @ np.linalg.solve(z * np.eye(f.nx) - f.A, f.B) + f.D
        assert np.allclose(Hf, sd(z), rtol=1e-9, atol=1e-9)


def test_tustin_equals_exact_bilinear_substitution(servo):
    m, d = servo
    Ts = 1e-3
    f = realize(d, params=DISTINCT, Ts=Ts)
    z = np.exp(1j * 2.0 * Ts)
    s_equiv = 2 / Ts * (z - 1) / (z + 1)
    Hf = f.C @ np.linalg.solve(z * np.eye(f.nx) - f.A, f.B) + f.D
    assert np.allclose(Hf, _exact_Q(d, DISTINCT, s_equiv), rtol=1e-9, atol=1e-9)


def test_simulate_equals_dlsim(servo):
    m, d = servo
    f = realize(d, params=DISTINCT, Ts=1e-3)
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(2000, 3))
    _, R, _ = sig.dlsim((f.A, f.B, f.C, f.D, f.Ts), Z)
    assert np.allclose(f.simulate(Z), R, rtol=1e-10, atol=1e-10)


def test_unstable_plant_filter_is_realized_stable():
    m = TransferMatrixModel.from_strings([["2/(s - 1)"], ["1/(s + 2)"]])
    d = design_structured_residuals(m, poles=[-3])
    f = realize(d, Ts=0.01)
    assert f.spectral_radius() < 1
    # blind to u: a pure input gives no r3 (the plant output is consistent with it)
    t = np.arange(0, 2, 0.01)
    u = np.sin(3 * t)
    y1 = control.forced_response(control.tf([2], [1, -1]), t, u).outputs
    y2 = control.forced_response(control.tf([1], [1, 2]), t, u).outputs
    R = f.simulate(np.column_stack([y1, y2, u]))
    assert np.max(np.abs(R[:, 2])) < 1e-2 * np.max(np.abs(y1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(Ts=0.0), "Ts must be a sample time in 1e-9 ... 1e5 s"),
        (dict(Ts=-1e-3), "Ts must be a sample time in 1e-9 ... 1e5 s"),
        (dict(Ts=float("nan")), "Ts must be a sample time in 1e-9 ... 1e5 s"),
        (dict(method="euler"), "method must be one of"),
        (dict(params={"K9": 1.0}), "unknown parameter 'K9'"),
        (dict(params={"K1": float("inf")}), "not finite"),
        (dict(params={"K1": "big"}), "not a number"),
    ],
)
def test_bad_realize_arguments(servo, kwargs, match):
    m, d = servo
    with pytest.raises(RealizationError, match=match):
        realize(d, **kwargs)


def test_unbound_parameters():
    m = TransferMatrixModel.from_strings([["K/(T*s + 1)"], ["1/(s + 2)"]], positive=["K", "T"])
    d = design_structured_residuals(m)
    with pytest.raises(RealizationError, match="unbound parameters \\['K', 'T'\\]"):
        realize(d, params={}, Ts=1e-3)
    assert realize(d, params={"K": 2.0, "T": 0.5}, Ts=1e-3).nx >= 1
    with pytest.raises(RealizationError, match="must be a ResidualDesign"):
        realize("design", Ts=1e-3)  # type: ignore[arg-type]


def test_simulate_validates_data(servo):
    m, d = servo
    f = realize(d, params=DISTINCT, Ts=1e-3)
    with pytest.raises(RealizationError, match="shape"):
        f.simulate(np.zeros((10, 2)))
    with pytest.raises(RealizationError, match="NaN"):
        f.simulate(np.full((3, 3), np.nan))


def test_runtime_parameters_stay_symbolic():
    """params=None keeps K, T symbolic: the coefficients are rational functions evaluated later."""
    m = TransferMatrixModel.from_strings([["K/(T*s + 1)"], ["1/(s + 2)"]], positive=["K", "T"])
    d = design_structured_residuals(m, poles=-3)
    f = realize(d, Ts=1e-3)
    assert f.runtime_parameters == ("K", "T") and not f.numeric
    assert set().union(*(M.free_symbols for M in f.symbolic)) == {m.parameter('K'), m.parameter('T')}
    with pytest.raises(RealizationError, match="have no values"):
        f.simulate(np.zeros((3, 3)))
    g = f.at({"K": 2.0, "T": 0.5})
    h = realize(d, params={"K": 2.0, "T": 0.5}, Ts=1e-3)
    Z = np.random.default_rng(0).normal(size=(400, 3))
    assert np.allclose(g.simulate(Z), h.simulate(Z), rtol=1e-10, atol=1e-10)
    with pytest.raises(RealizationError, match="needs numeric parameters"):
        realize(d, Ts=1e-3, method="zoh")
    with pytest.raises(RealizationError, match="unbound parameters"):
        f.at({"K": 2.0})


def test_runtime_parameters_generic_mcmillan_degree(servo):
    """Generic minimality over QQ(K1, K2, T1, T2): 4 states, although T1 = T2 at the nominal values needs 2."""
    m, d = servo
    f = realize(d, Ts=1e-3)
    assert f.nx == 4 and f.numeric                     # evaluated at the model file's nominal values
    Z = np.random.default_rng(1).normal(size=(300, 3))
    assert np.allclose(f.simulate(Z), realize(d, params=m.nominal, Ts=1e-3).simulate(Z), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("runtime", [False, True])
def test_filter_pickles_and_deep_copies_with_the_same_outputs(servo, runtime):
    """A filter (with its design, and after CompiledFilter.shared has cached a ctypes library on
    it) round-trips through pickle and deepcopy; the copy gives the same residuals on a record, and a copy with
    runtime parameters binds them like the original."""
    import copy
    import pickle

    from fdi_symbolic.codegen import CompiledFilter

    m, d = servo
    f = realize(d, params=None if runtime else DISTINCT, Ts=1e-3)
    g = f.at(DISTINCT) if runtime else f
    Z = np.random.default_rng(3).normal(size=(300, 3))
    CompiledFilter.shared(g).run(Z)                   # leaves a compiled library on the filter object
    for c in (pickle.loads(pickle.dumps(f)), copy.deepcopy(f)):
        assert c.runtime_parameters == f.runtime_parameters and c.inputs == f.inputs and c.Ts == f.Ts
        assert c.design.residual_equations() == d.residual_equations()
        h = c.at(DISTINCT) if runtime else c
        assert np.array_equal(h.simulate(Z), g.simulate(Z))
        assert np.array_equal(CompiledFilter.shared(h).run(Z), CompiledFilter(g).run(Z))
        if runtime:
            assert c.symbolic == f.symbolic


@pytest.mark.parametrize("entry, params", [("1/(s+1)^14", {}), ("K/(s+1)^14", None), ("1/s^64", {})])
def test_realization_beyond_its_state_limit_is_refused_before_the_reduction(entry, params):
    """A realization of more than realize.MAX_REALIZATION_STATES states before reduction is
    refused at once with the limit and why (the exact reduction of 48 states takes 32 s, of 96 states hours), with numeric
    and runtime parameters; codegen goes through realize."""
    m = TransferMatrixModel.from_strings([[entry], ["1/(s + 2)"]], positive=["K"] if "K" in entry else ())
    d = design_structured_residuals(m, poles=[-3])      # poles apart from the plant's: nothing cancels exactly
    with pytest.raises(RealizationError, match=r"realization of \d+ states before reduction: at most 40 are reduced "
                                                r"exactly \(realize.MAX_REALIZATION_STATES\), because"):
        realize(d, params=params, Ts=1e-3)


def test_long_reduction_says_so_on_stderr_when_asked(capfd):
    """From 24 states on, progress=True writes one line with the estimated time first."""
    m = TransferMatrixModel.from_strings([["1/(s+1)^8"], ["1/(s + 2)"]])
    f = realize(design_structured_residuals(m, poles=[-3]), params={}, Ts=1e-3, progress=True)
    assert f.nx == 16
    assert capfd.readouterr().err.startswith("realize: reducing 24 states exactly (up to about")
    with pytest.raises(RealizationError, match="progress must be"):
        realize(design_structured_residuals(m), params={}, Ts=1e-3, progress=1)


def test_tiny_sample_time_refused(servo_filter):
    from fdi_symbolic.errors import RealizationError

    design = servo_filter.design
    with pytest.raises(RealizationError, match="Ts must be a sample time in 1e-9 ... 1e5 s"):
        realize(design, params=design.model.nominal, Ts=1e-300)
    slow = design_structured_residuals(design.model, poles=[-0.05])      # within the range, below the slowest pole
    for params in (design.model.nominal, None):
        with pytest.raises(RealizationError, match="too small for the filter's slowest pole"):
            realize(slow, params=params, Ts=1e-9)
