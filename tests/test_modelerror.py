"""Model-error bounds (``fdi_symbolic.modelerror``): a bound that provably covers every plant in the declared box.

``ModelErrorBound`` rests on the identity ``dhat r = (n(theta) - n0) u - (d(theta) - d0) xi`` (module docstring of
``fdi_symbolic.modelerror``) and on interval enclosures of the coefficient errors.  These tests check the identity
on linear plants at every corner of the box and inside it (where the bound must hold with equality up to rounding
at the worst corner: it is tight), the enclosures against dense sampling, the online/offline/generated-code twins,
and the errors.
"""

from __future__ import annotations

import itertools
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.signal import lfilter

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import DesignError, SimulationError
from fdi_symbolic.intervals import interval_range
from fdi_symbolic.modelerror import ModelErrorBound, ScheduledModelErrorBound
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.numerics import tustin_tf as _tustin_tf
from fdi_symbolic.plant import simulate_model
from fdi_symbolic.thresholds import noise_thresholds

ROOT = Path(__file__).resolve().parent.parent
TS = 1e-3


@pytest.fixture(scope="module")
def physical():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    d = design_structured_residuals(m, normalize="paper")
    f = realize(d, params=m.nominal, Ts=TS)
    return m, d, f, ModelErrorBound(d, TS, plant="tustin")      # its records are Tustin plants (_plant_outputs)


def _plant_outputs(m, values, u, Ts=TS):
    """Outputs of the linear plant at *values*, discretized with Tustin (the plant class the bound covers)."""
    Y = []
    for i in range(m.ny):
        g = sp.cancel(m.G[i, 0].subs({m.parameter(k): sp.Rational(repr(v)) for k, v in values.items()}))
        num, den = sp.fraction(g)
        b, a = _tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                          np.array(sp.Poly(den, m.s).all_coeffs(), float), Ts)
        Y.append(lfilter(b, a, u))
    return Y


def _input(seed, n=6000):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    return 0.01 + 0.01 * (t > 1) - 0.015 * (t > 3) + 0.003 * t + 0.002 * rng.standard_normal(n)


def test_bound_covers_every_corner_and_is_attained(physical):
    """At all 16 corners of the (J, b, k, gt) box |r| <= J(t) at every sample, and at the worst corner the
    bound is reached (ratio 1 up to rounding): the enclosure is exact because each coefficient is monotone."""
    m, _, f, b = physical
    u = _input(0)
    names = sorted(m.parameter_bounds)
    worst = np.zeros(3)
    for corner in itertools.product(*[m.parameter_bounds[k] for k in names]):
        values = {**m.nominal, **dict(zip(names, corner))}
        Z = np.column_stack([*_plant_outputs(m, values, u), u])
        R = f.simulate(Z)
        J = b.bound(Z) - b.offset
        assert np.all(np.abs(R) <= J * (1 + 1e-9) + 1e-300)
        worst = np.maximum(worst, np.max(np.abs(R) / np.maximum(J, 1e-300), axis=0))
    assert worst[0] > 0.999 and worst[1] > 0.999            # r1, r2: the gain corner makes the bound an equality
    assert worst[2] > 0.1                                     # r3 (tacho gain only): not absurdly loose


@pytest.mark.parametrize("seed", range(3))
def test_bound_covers_plants_inside_the_box(physical, seed):
    m, _, f, b = physical
    rng = np.random.default_rng(100 + seed)
    u = _input(seed)
    values = {**m.nominal, **{k: rng.uniform(*m.parameter_bounds[k]) for k in m.parameter_bounds}}
    Z = np.column_stack([*_plant_outputs(m, values, u), u])
    assert np.all(np.abs(f.simulate(Z)) <= (b.bound(Z) - b.offset) * (1 + 1e-9) + 1e-300)


def test_input_offset_term_covers_an_offset_plant(physical):
    """The plant sees u + delta with |delta| = the declared 0.0005: the offset term covers it."""
    m, _, f, b = physical
    u = _input(5)
    for delta in (-0.0005, 0.0005):
        names = sorted(m.parameter_bounds)
        for corner in [tuple(m.parameter_bounds[k][0] for k in names), tuple(m.parameter_bounds[k][1] for k in names)]:
            values = {**m.nominal, **dict(zip(names, corner))}
            Z = np.column_stack([*_plant_outputs(m, values, u + delta), u])
            assert np.all(np.abs(f.simulate(Z)) <= b.bound(Z) * (1 + 1e-9))
    assert b.offset[0] > 0 and b.offset[2] < 1e-3 * b.offset[0]   # r3 does not use u: the offset barely reaches it


def test_sensor_comparison_bound_is_the_tacho_gain_only(physical):
    """r3 is immune to J, b, k: its bound holds only terms of the tacho gain's 1 % (and vanishes without it)."""
    m, d, _, b = physical
    assert b.terms[0] == ["s^0/d u", "s^1/d xi"] and b.terms[1][0] == "s^0/d u"
    text = (ROOT / "models" / "servo_physical.toml").read_text()
    text = text.replace("uncertainty = 0.01\n", "").replace("offset = 0.0005", "offset = 0.0")
    path = Path(__import__("tempfile").mkdtemp()) / "exact_tacho.toml"
    path.write_text(text)
    m2 = TransferMatrixModel.from_file(path)
    assert "gt" not in m2.parameter_bounds
    b2 = ModelErrorBound(design_structured_residuals(m2, normalize="paper"), TS, plant="tustin")
    assert b2.terms[2] == [] and not np.any(b2.weights[2]) and b2.offset[2] == 0


def test_weights_enclose_the_sampled_values(physical):
    """The enclosure is never below a value actually reached; where the coefficient is monotone in every
    parameter (the gains and time constants of r1 and r2) it equals it."""
    _, _, _, b = physical
    assert np.all(b.weights >= b.inner)
    assert np.all(b.weights[:2] <= b.inner[:2] * (1 + 1e-9) + 1e-300)


@pytest.mark.parametrize("expr, box", [
    ("x/(x + y)", {"x": (1.0, 2.0), "y": (1.0, 2.0)}),
    ("x*y - x**2 + 3", {"x": (-1.0, 2.0), "y": (0.5, 1.5)}),
    ("(x - y)**2/(1 + x**2)", {"x": (-2.0, 1.0), "y": (-1.0, 1.0)}),
    ("9549296585513721/1000000000000000*x*y/(x**2 + 2/3*y)", {"x": (0.04, 0.06), "y": (3e-4, 4e-4)}),
])
def test_interval_range_encloses_dense_samples(expr, box):
    syms = {k: sp.Symbol(k) for k in box}
    e = sp.sympify(expr, locals=syms)
    bounds = {syms[k]: v for k, v in box.items()}
    lo, hi = interval_range(e, bounds)
    grid = np.meshgrid(*[np.linspace(*box[k], 201) for k in box], indexing="ij")
    vals = sp.lambdify(list(syms.values()), e, "numpy")(*grid)
    assert lo <= vals.min() and vals.max() <= hi
    assert hi - lo <= 1.2 * (vals.max() - vals.min()) + 1e-12        # and tight


def test_interval_range_refuses_a_pole_in_the_box():
    x = sp.Symbol("x")
    with pytest.raises(DesignError, match="pole inside the parameter box"):
        interval_range(1 / x, {x: (-1.0, 1.0)})


def test_online_equals_offline_and_monitor_uses_it(physical):
    m, _, f, b = physical
    u = _input(7, 3000)
    Z = np.column_stack([*_plant_outputs(m, m.nominal, u), u])
    st = b.online()
    online = np.array([st.update(z) for z in Z])
    assert np.allclose(online, b.bound(Z), rtol=1e-9, atol=0)
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    mon = ResidualMonitor(f, th, mask=0.5, upper=b)
    assert np.allclose(mon.upper_thresholds(Z), th + b.bound(Z), rtol=1e-12)
    res = mon.run(Z)
    mon.reset()
    assert [mon.step(z[:2], z[2:]).decision for z in Z] == list(res.decisions)


def test_noise_allowance_raises_thresholds_and_counts_events(physical):
    m, _, f, b = physical
    plain = noise_thresholds(f, m.noise, 0.1)
    extra = b.noise_terms(m.noise)
    th = noise_thresholds(f, m.noise, 0.1, allowance=extra)
    assert np.all(th >= plain) and th[0] > plain[0] * 1.2           # r1's bound filters a derivative of the tacho
    with pytest.raises(SimulationError, match="allowance must be a 3 x terms"):
        noise_thresholds(f, m.noise, 0.1, allowance=np.ones(3))
    with pytest.raises(SimulationError, match="allowance must be a 3 x terms"):
        noise_thresholds(f, m.noise, 0.1, allowance=-extra - 1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(Ts=0.0), "Ts must be a sample time in 1e-9 ... 1e5 s"),
    (dict(Ts=True), "Ts must be a sample time in 1e-9 ... 1e5 s"),
    (dict(max_boxes=0), "max_boxes must be a positive integer"),
])
def test_bad_arguments(physical, kwargs, match):
    _, d, _, _ = physical
    args = {"Ts": TS, **kwargs}
    with pytest.raises(DesignError, match=match):
        ModelErrorBound(d, **args)
    with pytest.raises(DesignError, match="ResidualDesign"):
        ModelErrorBound("design", TS)


def test_integrator_cancelled_by_the_filter_is_bounded():
    """An uncertain gain before an integrator: the stable filter has a zero at s = 0, so the model error is a
    stable response and the bound exists."""
    m = TransferMatrixModel.from_strings([["K/(s*(s + 1))"], ["1/(s + 1)"]], params={"K": 2.0})
    m.declare_uncertainty(parameters={"K": 0.1})
    b = ModelErrorBound(design_structured_residuals(m, poles=[-2, -3]), 0.01, plant="tustin")
    assert b.terms == [[], ["s^0/d u"], ["s^0/d u"]]


def test_unstable_plant_error_cannot_be_bounded():
    """An unstable pole whose place is uncertain: the filter cancels it only at the nominal value, so any other
    plant in the box gives a growing model error; no bound exists and the error says so."""
    m = TransferMatrixModel.from_strings([["1/(s - a)"], ["1/(s + 1)"]], params={"a": 1.0})
    m.declare_uncertainty(parameters={"a": 0.1})
    d = design_structured_residuals(m, poles=[-2, -3])
    with pytest.raises(DesignError, match="not stable for every plant"):
        ModelErrorBound(d, 0.01, plant="tustin")


def test_monitor_and_codegen_refuse_a_mismatched_bound(physical, tmp_path):
    from fdi_symbolic.codegen import emit
    from fdi_symbolic.errors import CodegenError

    m, d, f, b = physical
    th = noise_thresholds(f, m.noise, 0.1)
    other = realize(d, params=m.nominal, Ts=2e-3)
    with pytest.raises(SimulationError, match="computed for Ts = 0.001"):
        ResidualMonitor(other, noise_thresholds(other, m.noise, 0.1), mask=0.0, upper=b)
    with pytest.raises(CodegenError, match="computed for Ts = 0.001"):
        emit(other, tmp_path / "x", "x", thresholds=th, envelope=b)
    assert not (tmp_path / "x").exists()


def test_three_tank_plant_bound():
    """Any plant: three tanks with an uncertain outflow coefficient, nominal plant quiet, corners covered."""
    from tests.conftest import THREE_TANK, THREE_TANK_D

    text = THREE_TANK.replace("/D", "/" + THREE_TANK_D)
    text = text.replace("[parameters.c13]\nvalue = 0.5", "[parameters.c13]\nvalue = 0.5\nuncertainty = 0.1")
    path = Path(__import__("tempfile").mkdtemp()) / "tanks.toml"
    path.write_text(text)
    m = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(m)
    Ts = 0.5
    f = realize(d, params=m.nominal, Ts=Ts)
    b = ModelErrorBound(d, Ts, plant="tustin")                  # the records below are Tustin plants
    n = 4000
    U = np.column_stack([0.1 + 0.05 * (np.arange(n) > 1000), 0.05 * np.ones(n)])
    for c in m.parameter_bounds["c13"]:
        values = {**m.nominal, "c13": c}
        G = m.G.subs({m.parameter(k): sp.Rational(repr(v)) for k, v in values.items()})
        Y = np.zeros((n, m.ny))
        for i in range(m.ny):
            for j in range(m.nu):
                num, den = sp.fraction(sp.cancel(G[i, j]))
                if num == 0:
                    continue
                bb, aa = _tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                                    np.array(sp.Poly(den, m.s).all_coeffs(), float), Ts)
                Y[:, i] += lfilter(bb, aa, U[:, j])
        Z = np.column_stack([Y, U])
        R = f.simulate(Z)
        J = b.bound(Z)
        assert np.all(np.abs(R) <= J * (1 + 1e-6) + 1e-9 * np.abs(R).max())    # floor: round-off of the simulation


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_generated_code_with_the_bound_equals_the_monitor(physical, tmp_path):
    """emit(..., envelope=ModelErrorBound): the C thresholds (built with ASan/UBSan) and the Python Thresholds class
    give the monitor's noise + J(t) within 1e-9, sample by sample, NaN samples included (skipped: the bound's state
    and J held, as the monitor holds them)."""
    import importlib.util

    from fdi_symbolic.codegen import emit

    m, _, f, b = physical
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    emit(f, tmp_path, "srvbnd", thresholds=th, envelope=b)
    u = _input(3, 4000)
    Z = np.column_stack([*_plant_outputs(m, m.nominal, u), u])
    Z[1000, 1] = np.nan
    expect = ResidualMonitor(f, th, mask=0.5, upper=b).upper_thresholds(Z)
    assert np.array_equal(expect[1000], expect[999]) and not np.allclose(expect[1001:1500], (th + b.bound(Z))[1001:1500])
    spec = importlib.util.spec_from_file_location("srvbnd_gen", tmp_path / "srvbnd.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert np.allclose(np.array(mod.Thresholds().run(Z[:1500])), expect[:1500], rtol=1e-9, atol=0)
    main = tmp_path / "main.c"
    main.write_text('#include <stdio.h>\n#include <stdlib.h>\n#include "srvbnd.h"\nint main(void) {\n'
                    "  double s[SRVBND_NS], z[3], J[3]; srvbnd_thresholds_reset(s);\n"
                    '  while (scanf("%lf %lf %lf", &z[0], &z[1], &z[2]) == 3) {\n'
                    '    srvbnd_thresholds(s, z, J); printf("%.17g %.17g %.17g\\n", J[0], J[1], J[2]); }\n'
                    "  return 0; }\n")
    exe = tmp_path / "bnd"
    build = subprocess.run(["cc", "-O1", "-g", "-std=c99", "-Wall", "-Werror", "-fsanitize=address,undefined",
                            "-fno-sanitize-recover=all", str(main), str(tmp_path / "srvbnd.c"), "-I", str(tmp_path),
                            "-o", str(exe), "-lm"], capture_output=True, text=True)
    if build.returncode and "sanitize" in build.stderr:
        pytest.skip(f"no sanitizer runtime: {build.stderr[-200:]}")
    assert build.returncode == 0, build.stderr
    text = "\n".join(" ".join("nan" if np.isnan(v) else repr(float(v)) for v in z) for z in Z) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    got = np.array([[float(v) for v in line.split()] for line in run.stdout.splitlines()])
    assert got.shape == expect.shape and np.allclose(got, expect, rtol=1e-9, atol=0)
    assert "srvbnd_thresholds" in (tmp_path / "srvbnd.h").read_text()


# ------------------------------------------------------------------------------ the vehicle
def vehicle_model(mass=1300.0, box=("cf", "cr"), keep=("vx", "cf", "cr")):
    """``models/vehicle.toml`` with the parameters outside *keep* substituted (a 1300 kg car of our own) and a
    +-10 % box on *box* (vx keeps its declared scheduled range when it is in *box*)."""
    m0 = TransferMatrixModel.from_file(ROOT / "models" / "vehicle.toml")
    nom = {**m0.nominal, "m": mass}
    sub = {m0.parameter(k): sp.Rational(repr(v)) for k, v in nom.items() if k not in keep}
    m = TransferMatrixModel(m0.G.subs(sub), inputs=m0.inputs, outputs=m0.outputs, name="vehicle1300",
                            params={k: nom[k] for k in keep})
    m.set_signal_ranges({k: v for k, v in m0.signal_ranges.items()})
    m.declare_uncertainty(parameters={k: (m0.parameter_bounds[k] if k in m0.parameter_bounds else 0.1) for k in box},
                          noise=dict(m0.noise))
    return m


VEHICLE_STEP = 0.05            # rad: the largest steering change per 10 ms sample of the test records


@pytest.fixture(scope="module")
def vehicle():
    """The car with cf, cr +-10 % and vx over its declared scheduled range 15-35 m/s (filter frozen at 25 m/s); the
    bound includes the zero-order-hold discretization term for steering steps up to VEHICLE_STEP."""
    m = vehicle_model(box=("vx", "cf", "cr"))
    d = design_structured_residuals(m)
    return m, d, ModelErrorBound(d, 0.01, plant="zoh", input_steps={"delta": VEHICLE_STEP})


def _steps_and_ramps(seed, n, amp, Ts):
    """Steps (at most amp/2 each), a ramp and a slow sine: |u(k) - u(k-1)| <= amp (from rest included)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    T = t[-1]
    u = np.zeros(n)
    for t0 in np.sort(rng.uniform(0.05 * T, 0.9 * T, 4)):
        u += rng.uniform(-0.5, 0.5) * amp * (t >= t0)
    u += 0.2 * amp * np.sin(2 * np.pi * t / T * rng.uniform(1, 3)) + 2 * amp * (t / T)
    return u


def test_exact_nominal_coefficient_is_not_mangled_by_nsimplify(vehicle):
    """A filter pole 33376392/17904265 makes a nominal denominator coefficient 17904265/33376392, which sympy 1.14's
    nsimplify turns into an irrational product (and then a raw CoercionFailed): exact rationals stay exact.
    The default design of the car builds its bound too."""
    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 1)"]], params={"K": 2.0})
    m.declare_uncertainty(parameters={"K": 0.1})
    b = ModelErrorBound(design_structured_residuals(m, poles=[-sp.Rational(33376392, 17904265)]), 0.01, plant="tustin")
    assert b.terms == [[], ["s^0/d u"], ["s^0/d u"]]
    _, d, vb = vehicle
    assert vb.residuals == d.residuals and vb.C.shape[0] > 0 and np.all(np.isfinite(vb.weights))


@pytest.mark.parametrize("value, expected", [
    (sp.Rational(17904265, 33376392), sp.Rational(17904265, 33376392)),
    (0.7071067811865476, sp.Rational("0.7071067811865476")),          # nsimplify: sqrt(2)/2
    (sp.Float(0.5) * sp.I, sp.I / 2),
])
def test_exact_floats_never_approximates(value, expected):
    from fdi_symbolic.parsing import exact_floats

    assert exact_floats(value) == expected


def test_numeric_fault_column_stays_rational():
    """A fault column given as a float (0.7071067811865476) stays that rational, not nsimplify's sqrt(2)/2."""
    from fdi_symbolic.faults import make_faults

    m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["1/(s + 2)"]])
    f = make_faults(m, {"leak": [0.7071067811865476, 0]})[0]
    assert f.column[0] == sp.Rational("0.7071067811865476")


def _zoh_check(m, f, b, Ts, n, amp, seeds):
    """Fault-free plants simulated exactly (ZOH) at the corners, the nominal point and random points of the box:
    max over samples of |r| - J (must be <= 0) and of |r| - (J - discretization term) (the Tustin assumption)."""
    names = sorted(m.parameter_bounds)
    corners = [dict(zip(names, c)) for c in itertools.product(*[m.parameter_bounds[k] for k in names])]
    worst, tustin = -np.inf, -np.inf
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for vals in corners[:2] + [{k: rng.uniform(*m.parameter_bounds[k]) for k in names}] + corners[-2:]:
            u = _steps_and_ramps(seed, n, amp, Ts)
            assert np.max(np.abs(np.diff(np.r_[0.0, u]))) <= amp
            rec = simulate_model(m, u[:, None], Ts=Ts, noise=0, params={**m.nominal, **vals})
            Z = np.column_stack([rec.y, rec.u])
            R, J = f.simulate(Z), b.bound(Z)
            scale = J.max(axis=0).clip(1e-300)
            excess = (np.abs(R) - J) / scale - 1e-9                           # round-off of the simulation
            worst = max(worst, float(np.max(excess)))
            tustin = max(tustin, float(np.max((np.abs(R) - (J - b.discretization_bound(Z))) / scale)))
    return worst, tustin


@pytest.mark.parametrize("seed", [0, 1])
def test_zoh_plants_in_the_box_never_exceed_the_bound_vehicle(vehicle, seed):
    """Exactly discretized (ZOH) cars anywhere in the box (cf, cr +-10 %, vx 15-35 m/s, the filter
    frozen at 25 m/s) stay within J with plant='zoh'; the Tustin-plant bound alone is exceeded."""
    m, d, b = vehicle
    f = realize(d, params=m.nominal, Ts=0.01)
    assert b.plant == "zoh" and np.all(b.step_gains > 0) and "zoh" in repr(b)
    assert any(k.startswith("ddelta(t-") for k in b.terms[0])               # exact taps for a rare step
    worst, tustin = _zoh_check(m, f, b, 0.01, 1500, VEHICLE_STEP, [seed])
    assert worst <= 0
    assert tustin > 0            # without the discretization term the bound does not hold on these plants


def test_zoh_plants_in_the_box_never_exceed_the_bound_servo(physical, tmp_path):
    import importlib.util

    from fdi_symbolic.codegen import emit

    m, d, f, _ = physical
    b = ModelErrorBound(d, TS, plant="zoh", input_steps={"u": 0.004})
    worst, _ = _zoh_check(m, f, b, TS, 3000, 0.004, [2])
    assert worst <= 0 and np.all(b.step_gains[:2] > 0)
    # the taps are states of the bound's filter: the online twin and the monitor's compiled loop agree with bound()
    u = _steps_and_ramps(4, 1500, 0.004, TS)
    Z = np.column_stack([*_plant_outputs(m, m.nominal, u), u])
    st = b.online()
    assert np.allclose([st.update(z) for z in Z], b.bound(Z), rtol=1e-9, atol=0)
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    mon = ResidualMonitor(f, th, mask=0.5, upper=b)
    assert np.allclose(mon.upper_thresholds(Z), th + b.bound(Z), rtol=1e-9)
    emit(f, tmp_path, "srvzoh", thresholds=th, envelope=b)                    # and the generated thresholds
    spec = importlib.util.spec_from_file_location("srvzoh_gen", tmp_path / "srvzoh.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert np.allclose(np.array(mod.Thresholds().run(Z[:800])), (th + b.bound(Z))[:800], rtol=1e-9, atol=0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(plant="euler"), "plant must be 'zoh'"),
    (dict(plant="zoh", input_steps={"v": 1.0}), "unknown inputs"),
    (dict(plant="zoh", input_steps={"u": -1.0}), "finite number >= 0"),
    (dict(plant="zoh", input_steps=[1.0]), "input_steps must be a mapping"),
])
def test_bad_plant_arguments(physical, kwargs, match):
    _, d, _, _ = physical
    with pytest.raises(DesignError, match=match):
        ModelErrorBound(d, TS, **kwargs)


def test_zoh_needs_an_input_step_bound():
    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    m.declare_uncertainty(parameters={"K": 0.1})
    d = design_structured_residuals(m, poles=[-3])
    with pytest.raises(DesignError, match=r"largest change per sample of input 'u'"):
        ModelErrorBound(d, 0.01, plant="zoh")
    with pytest.raises(DesignError, match=r"\[runtime\] inputs = \"hold\".*plant='tustin'"):
        ModelErrorBound(d, 0.01)                 # held inputs by default: the step bound is needed
    assert ModelErrorBound(d, 0.01, plant="tustin").plant == "tustin"


# ------------------------------------------------- the bound of a filter scheduled per sample
SCHED_STEP = 0.02             # rad: the largest steering change per sample of these records (ay stays in range)
SCHED_RATE = 0.4              # m/s^2: the speed change the scheduled bound is claimed for


@pytest.fixture(scope="module")
def scheduled():
    """The car with cf, cr +-10 % and the filter scheduled on the measured speed vx (15-35 m/s, grid 15, 25, 35)."""
    m = vehicle_model(box=("vx", "cf", "cr"))
    d = design_structured_residuals(m)
    b = ScheduledModelErrorBound(d, 0.01, schedule="vx", max_rate=SCHED_RATE, points=3, plant="zoh",
                                 input_steps={"delta": SCHED_STEP})
    return m, d, realize(d, Ts=0.01), b


def _speed(kind, n, Ts=0.01):
    t = np.arange(n) * Ts
    return {"ramp": np.clip(15 + 20 * (t - 2) / 56, 15, 35),          # 0.36 m/s^2 over the whole range
            "fast": np.clip(15 + 20 * (t - 20) / 10, 15, 35),         # 2 m/s^2: faster than claimed
            "between": np.full(n, 20.0), "top": np.full(n, 35.0)}[kind]


def _corners(m):
    return [dict(zip(("cf", "cr"), c)) for c in itertools.product(*[m.parameter_bounds[k] for k in ("cf", "cr")])]


def _excess(m, f, b, vx, vals, seed, n):
    """Noise-free exactly discretized plant at *vals* with speed *vx*: (|r| - J) / max J per sample and residual."""
    u = _steps_and_ramps(seed, n, SCHED_STEP, 0.01)
    rec = simulate_model(m, u[:, None], Ts=0.01, noise=0, params={"vx": vx, **vals})
    Z = np.column_stack([rec.y, rec.u])
    R = ResidualMonitor(f, [1.0] * f.nr, mask=2.0).residuals(Z, {"vx": vx})
    J = b.bound(Z, vx)
    return (np.abs(R) - J) / np.where(np.isfinite(J), J, 0).max(axis=0).clip(1e-300) - 1e-9


@pytest.mark.parametrize("kind", ["ramp", "between", "top"])
def test_scheduled_bound_holds_on_speed_ramps_and_between_grid_points(scheduled, kind):
    """Cars anywhere in the cf, cr box, exactly discretized, driven at a speed that ramps over the whole scheduled
    range at 0.36 m/s^2 (within max_rate), or held between grid points or at the top: |r| <= J at every sample, for
    the filter fed vx per sample."""
    m, _, f, b = scheduled
    n = 6000
    vx = _speed(kind, n)
    assert not b.too_fast(vx).any()
    rng = np.random.default_rng(3)
    plants = _corners(m) + [{k: rng.uniform(*m.parameter_bounds[k]) for k in ("cf", "cr")}]
    worst = max(float(np.max(_excess(m, f, b, vx, vals, seed, n)[200:])) for seed in (0, 1) for vals in plants)
    assert worst <= 0


def test_scheduled_bound_is_infinite_where_the_speed_changes_faster_than_stated(scheduled):
    """At 2 m/s^2 (five times max_rate) the frozen-parameter view does not hold (a residual exceeds a frozen bound by
    a third): the bound is infinite from the ramp's start until its memory has passed, and holds elsewhere."""
    m, _, f, b = scheduled
    n = 6000
    vx = _speed("fast", n)
    fast = b.too_fast(vx)
    t = np.arange(n) * 0.01
    assert fast[(t > 20.05) & (t < 30)].all() and not fast[(t < 19.9) | (t > 30.05 + b.memory)].any()
    ex = _excess(m, f, b, vx, _corners(m)[0], 0, n)
    assert np.all(np.isinf(b.bound(np.zeros((n, 4)), vx)[fast]))
    assert float(np.max(ex[200:][~fast[200:]])) <= 0
    import copy

    frozen = copy.copy(b)                   # the same grid without the rate rule: exceeded during the fast ramp
    frozen.max_rate = {"vx": np.inf}
    assert float(np.max(_excess(m, f, frozen, vx, _corners(m)[0], 0, n)[fast])) > 0.05


def test_monitor_with_a_scheduled_bound_never_false_alarms_where_fixed_thresholds_do(scheduled):
    """Off-nominal cars (cf, cr at the corners of +-10 %), noisy sensors, the speed ramping 15 -> 35 m/s and the
    filter fed vx per sample: noise thresholds alone name faults on every record; with the scheduled model-error
    bound (noise thresholds widened by its noise terms) every decision is 'no fault'."""
    m, _, f, b = scheduled
    n = 6000
    vx = _speed("ramp", n)
    th0 = noise_thresholds(f, m.noise, 0.1)
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    assert np.all(th > th0) and b.noise_terms(m.noise).shape == (4, 1)
    for seed in (0, 1):
        for vals in _corners(m)[::3]:
            u = _steps_and_ramps(seed, n, SCHED_STEP, 0.01)
            rec = simulate_model(m, u[:, None], Ts=0.01, params={"vx": vx, **vals}, seed=seed)
            fixed = ResidualMonitor(f, th0, mask=2.0).run(rec, params={"vx": vx})
            robust = ResidualMonitor(f, th, mask=2.0, upper=b).run(rec, params={"vx": vx})
            assert set(fixed.decisions.tolist()) != {"no fault"}
            assert set(robust.decisions.tolist()) == {"no fault"} and robust.isolated == "no fault"


def test_monitor_with_a_scheduled_bound_names_no_wrong_fault(scheduled):
    """A second-gyro offset (0.02 rad/s, 10x its noise) during the ramp on an off-nominal car: detected, and every
    decision after it keeps f_r2 among the candidates (the bound may keep others open, never a wrong single fault)."""
    from fdi_symbolic.injection import SensorOffset

    m, _, f, b = scheduled
    n = 6000
    vx = _speed("ramp", n)
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    for seed in (0, 1):
        u = _steps_and_ramps(seed, n, SCHED_STEP, 0.01)
        rec = simulate_model(m, u[:, None], Ts=0.01, params={"vx": vx, **_corners(m)[3]}, seed=seed,
                             faults=[SensorOffset("r2", 0.02, t0=30.0)])
        res = ResidualMonitor(f, th, mask=2.0, upper=b).run(rec, params={"vx": vx})
        named = [d for d in res.decisions.tolist() if d != "no fault"]
        assert named and all("f_r2" in d.split("|") for d in named)


def test_scheduled_bound_online_equals_offline(scheduled):
    """``online().update(z, p)`` gives bound(Z, P) sample by sample, and ResidualMonitor.step with params= gives the
    decisions and robust thresholds of run(record, params=)."""
    m, _, f, b = scheduled
    n = 1500
    vx = np.clip(15 + 20 * np.arange(n) * 0.01 / 10, 15, 35)             # crosses max_rate: inf in the middle
    u = _steps_and_ramps(5, n, SCHED_STEP, 0.01)
    rec = simulate_model(m, u[:, None], Ts=0.01, params={"vx": vx, **_corners(m)[1]}, seed=5)
    Z = np.column_stack([rec.y, rec.u])
    st = b.online()
    on = np.array([st.update(z, [v]) for z, v in zip(Z, vx)])
    off = b.bound(Z, vx)
    assert np.array_equal(np.isinf(on), np.isinf(off)) and np.isinf(off).any()
    assert np.allclose(on[np.isfinite(off)], off[np.isfinite(off)], rtol=1e-9, atol=0)
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    mon = ResidualMonitor(f, th, mask=2.0, upper=b)
    res = mon.run(rec, params={"vx": vx})
    mon.reset()
    steps = [mon.step(y, uu, params={"vx": v}) for y, uu, v in zip(rec.y, rec.u, vx)]
    assert [s.decision for s in steps] == res.decisions.tolist()
    assert np.array_equal(np.array([s.flags for s in steps]), res.flags)


def _small_scheduled():
    m = TransferMatrixModel.from_strings([["K/(T*s + 1)"], ["1/(s + 2)"]], params={"K": 2.0, "T": 1.0})
    m.declare_uncertainty(parameters={"K": 0.1, "T": (0.5, 1.5)})
    return m, design_structured_residuals(m, poles=[-3])


@pytest.mark.parametrize("kwargs, match", [
    (dict(schedule="nope", max_rate=1.0), "unknown parameters \\['nope'\\]"),
    (dict(schedule=[], max_rate=1.0), "schedule must name the parameters"),
    (dict(schedule={"T": [1.0]}, max_rate=1.0), "at least 2 finite, increasing"),
    (dict(schedule={"T": [1.0, 0.5]}, max_rate=1.0), "at least 2 finite, increasing"),
    (dict(schedule="T", max_rate=-1.0), "max_rate of 'T' must be a finite number >= 0"),
    (dict(schedule="T", max_rate={"K": 1.0}), "max_rate must give every scheduled parameter"),
    (dict(schedule="T", max_rate=1.0, points=1), "points must be an integer >= 2"),
    (dict(schedule="T", max_rate=1.0, params={"T": 1.0}), "come from the grid"),
    (dict(schedule="T", max_rate=1.0, memory=-1.0), "memory must be a number of seconds"),
])
def test_scheduled_bound_refuses_bad_specifications(kwargs, match):
    _, d = _small_scheduled()
    with pytest.raises(DesignError, match=match):
        ScheduledModelErrorBound(d, 0.01, plant="tustin", **kwargs)


def test_monitor_refuses_a_scheduled_bound_used_without_its_schedule():
    m, d = _small_scheduled()
    b = ScheduledModelErrorBound(d, 0.01, schedule="T", max_rate=0.1, points=3, plant="tustin")
    assert "frozen-parameter" in b.assumption and "|dT/dt| <= 0.1/s" in b.assumption
    f = realize(d, Ts=0.01)
    mon = ResidualMonitor(f, [1.0] * 3, mask=0.5, upper=b)
    Z = np.zeros((50, 3))
    with pytest.raises(SimulationError, match="needs the runtime parameters per sample"):
        mon.run(Z)
    with pytest.raises(SimulationError, match="needs this sample's runtime parameters"):
        mon.step([0.0, 0.0], [0.0])
    with pytest.raises(SimulationError, match="schedules \\['K'\\], which the model-error bound holds"):
        mon.run(Z, params={"T": np.ones(50), "K": 2.0})
    with pytest.raises(SimulationError, match="'T' = 2 at sample 10 is outside the bound's grid \\[0.5, 1.5\\]"):
        mon.run(Z, params={"T": np.r_[np.ones(10), np.full(40, 2.0)]})
    with pytest.raises(SimulationError, match="which this filter does not take per sample"):
        ResidualMonitor(realize(d, params=m.nominal, Ts=0.01), [1.0] * 3, mask=0.5, upper=b)
    assert mon.run(Z, params={"T": np.ones(50)}).isolated == "no fault"
