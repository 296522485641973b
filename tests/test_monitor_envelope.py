"""The monitor with a model-error envelope J(t) (``fdi_symbolic.monitor`` and ``thresholds``): three-valued
residuals, set-valued isolation, and the envelope's thresholds in generated code.

The worked example is the physical servo model (J, b, k +-10 %, tacho gain +-1 %) monitoring a simulated rig whose
J, b and k are 10 %, -10 % and 8 % off the model: the plant the paper's fixed thresholds cannot stand.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.signal import lfilter

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.modelerror import ModelErrorEnvelope
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.numerics import tustin_tf as _tustin_tf
from fdi_symbolic.servo import SensorOffset, ServoParams, simulate_many
from fdi_symbolic.thresholds import noise_thresholds

ROOT = Path(__file__).resolve().parent.parent
SINGLE = {"f_y1", "f_y2", "f_u"}


@pytest.fixture(scope="module")
def setup():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    d = design_structured_residuals(m, normalize="paper")
    f = realize(d, params=m.nominal, Ts=1e-3)
    # the plant taken as Tustin-discretized, as the servo's paper experiment does (servo.experiments)
    return m, d, f, noise_thresholds(f, m.noise, 0.1), ModelErrorEnvelope(d, 1e-3, plant="tustin")


def _monitor(setup, **kw):
    _, _, f, th, env = setup
    return ResidualMonitor(f, th, mask=3.0, z_offset=[0.0, 0.0, ServoParams().friction_offset()], upper=env, **kw)


def _run(faults, seed=0):
    p = ServoParams()
    plant = dataclasses.replace(p, J=p.J * 1.1, b=p.b * 0.9, k=p.k * 1.08)
    return simulate_many(1, 30.0, 1e-3, [faults], [seed], p, plants=[plant])[0]


@pytest.mark.parametrize("seed", range(4))
def test_envelope_covers_every_plant_in_the_box(setup, seed):
    """Linear plants drawn in the declared box, driven by steps and ramps: |r(t)| <= J(t) at every sample."""
    m, d, f, _, env = setup
    rng = np.random.default_rng(seed)
    n = 8000
    t = np.arange(n) * 1e-3
    u = 0.01 + 0.01 * (t > 1) - 0.015 * (t > 4) + 0.002 * t + 0.002 * rng.standard_normal(n)
    theta = {k: rng.uniform(*m.parameter_bounds[k]) for k in m.parameter_bounds}
    values = {**m.nominal, **theta}
    Y = []
    for i in range(m.ny):
        g = sp.cancel(m.G[i, 0].subs({m.parameter(k): sp.Rational(repr(v)) for k, v in values.items()}))
        num, den = sp.fraction(g)
        bd, ad = _tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                            np.array(sp.Poly(den, m.s).all_coeffs(), float), 1e-3)
        Y.append(lfilter(bd, ad, u))
    R = f.simulate(np.column_stack([*Y, u]))
    J = env.bound(u[:, None])
    assert np.all(np.abs(R) <= J * (1 + 1e-9) + 1e-300)
    assert np.max(np.abs(R[:, 0]) / J[:, 0]) > 0.05            # and not absurdly loose


def test_online_step_equals_offline_run(setup):
    rec = _run([SensorOffset("tacho", 30.0, 5.0)])
    n = 9000
    mon = _monitor(setup)
    res = mon.run(rec.z()[:n])
    mon.reset()
    online = [mon.step(z[:2], z[2:]).decision for z in rec.z()[:n]]
    assert online == list(res.decisions)


def test_fault_free_plant_ten_percent_off_gives_no_alarm(setup):
    _, _, f, th, _ = setup
    rec = _run([])
    assert _monitor(setup).run(rec).false_alarm_count == 0
    fixed = ResidualMonitor(f, th, mask=3.0, z_offset=[0.0, 0.0, ServoParams().friction_offset()]).run(rec)
    assert fixed.false_alarm_count > 10                   # the noise thresholds alone do not stand the model error


@pytest.mark.parametrize("sensor, size, truth", [("tacho", 30.0, "f_y2"), ("encoder", 30.0, "f_y1")])
def test_large_sensor_faults_isolated_and_never_misnamed(setup, sensor, size, truth):
    res = _monitor(setup).run(_run([SensorOffset(sensor, size, 15.0)]))
    assert res.isolated == truth and res.candidates == frozenset({truth}) and res.false_alarm_count == 0
    assert res.detection_time < 0.05 and res.isolation_time < 0.2
    after = set(res.decisions[res.t >= 15.0].astype(str))
    assert not (after & (SINGLE - {truth}))               # no sample names another single fault


def test_small_tacho_offset_is_reported_as_one_of_the_sensors(setup):
    """5 rpm at 30 rpm: only r3 (immune to J, b, k) can see it above the +-10 % model error, and r3 compares the two
    sensors, so the data say 'a sensor', and the monitor says f_y1|f_y2 instead of guessing."""
    res = _monitor(setup).run(_run([SensorOffset("tacho", 5.0, 15.0)]))
    assert res.detection_time is not None and res.detection_time < 1.0 and res.false_alarm_count == 0
    after = set(res.decisions[res.t >= 15.0].astype(str))
    assert "f_y1|f_y2" in after and not (after & {"f_y1", "f_u"})
    assert res.first_decision == "f_y1|f_y2"


def test_constant_upper_thresholds_and_bad_arguments(setup):
    _, _, f, th, env = setup
    mon = ResidualMonitor(f, th, mask=0.0, upper=th * 10)
    s = mon.step([th[1] * 3, 0.0], [0.0])                 # r2 between the thresholds: undecided, no alarm
    assert s.decision == "no fault"
    assert mon.step([th[1] * 30, 0.0], [0.0]).decision != "no fault"
    with pytest.raises(SimulationError, match="must not be below"):
        ResidualMonitor(f, th, mask=0.0, upper=th / 2)
    with pytest.raises(SimulationError, match="response_times must be a 3 x 3"):
        ResidualMonitor(f, th, mask=0.0, response_times=np.zeros((2, 3)))
    other = TransferMatrixModel.from_strings([["1/(s+1)", "1/(s+2)"], ["1/(s+3)", "1/(s+4)"]],
                                             params={})
    other.declare_uncertainty()
    with pytest.raises(SimulationError, match="z_offset must be 3 finite numbers"):
        ResidualMonitor(f, th, mask=0.0, z_offset=[ServoParams().friction_offset, 0.0, 0.0])


def test_envelope_for_a_three_tank_plant():
    """A 3x2 plant (three tanks, two pumps) whose default residuals have triple filter poles near z = 1 and a slow
    plant pole: the envelope is built through poles and zeros (polynomial coefficients in z lose every digit here
    and once reported an unstable response), and the adaptive monitor stays quiet on the nominal plant."""
    from tests.conftest import THREE_TANK, THREE_TANK_D

    text = THREE_TANK.replace("/D", "/" + THREE_TANK_D)
    text = text.replace("[parameters.c13]\nvalue = 0.5", "[parameters.c13]\nvalue = 0.5\nuncertainty = 0.1")
    text = text.replace("[transfer]", "[signals.h1]\nnoise = 0.01\n[signals.h2]\nnoise = 0.01\n[signals.h3]\n"
                                      "noise = 0.01\n[transfer]")
    import tempfile

    path = Path(tempfile.mkdtemp()) / "tanks.toml"
    path.write_text(text)
    m = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(m)
    f = realize(d, params=m.nominal, Ts=0.01)
    env = ModelErrorEnvelope(d, 0.01, plant="tustin")            # no declared input ranges: a Tustin plant
    assert np.all(np.isfinite(env.gain)) and np.all(env.rho < 1) and env.gain.max() > 0
    mon = ResidualMonitor(f, noise_thresholds(f, m.noise, 0.1), mask=5.0, upper=env)
    n = 3000
    U = np.column_stack([np.full(n, 0.1), np.full(n, 0.05)])
    G = m.G.subs({m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items()})
    Y = np.zeros((n, m.ny))
    for i in range(m.ny):                                 # the nominal plant's outputs (Tustin, as the filter)
        for j in range(m.nu):
            num, den = sp.fraction(sp.cancel(G[i, j]))
            if num != 0:
                b, a = _tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                                  np.array(sp.Poly(den, m.s).all_coeffs(), float), 0.01)
                Y[:, i] += lfilter(b, a, U[:, j])
    assert mon.run(np.column_stack([Y, U])).false_alarm_count == 0


@pytest.mark.skipif(__import__("shutil").which("cc") is None, reason="no C compiler")
def test_generated_code_computes_the_robust_thresholds(setup, tmp_path):
    """emit(..., thresholds=, envelope=): C <name>_thresholds and the Python Thresholds class give the monitor's
    J(t) + noise thresholds sample by sample, so an embedded target gets the thresholds with the residuals."""
    import ctypes
    import importlib.util
    import subprocess

    from fdi_symbolic.codegen import emit

    m, d, f, th, env = setup
    emit(f, tmp_path, "srvrob", thresholds=th, envelope=env)
    header = (tmp_path / "srvrob.h").read_text()
    assert "void srvrob_thresholds(double *s, const double *z, double *J);" in header and "#define SRVROB_NS 6" in header
    lib_path = tmp_path / "libsrvrob.so"
    subprocess.run(["cc", "-O2", "-std=c99", "-Wall", "-Werror", "-shared", "-fPIC", str(tmp_path / "srvrob.c"),
                    "-o", str(lib_path), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(lib_path))
    P = ctypes.POINTER(ctypes.c_double)
    rec = _run([SensorOffset("tacho", 30.0, 5.0)])
    # the code takes z less the model's operating point (none here): the monitor then subtracts nothing either, so
    # that both check the declared ranges on the same values (the PWM saturates at its range's end, -1)
    mon = ResidualMonitor(f, th, mask=3.0, upper=env)
    Z = rec.z()[:7000]
    assert np.min(Z[:, 2]) == -1.0
    expect = mon.upper_thresholds(Z)
    s = np.zeros(6)
    J = np.zeros(3)
    got = np.empty_like(expect)
    for k, z in enumerate(np.ascontiguousarray(Z)):
        zz = np.ascontiguousarray(z)
        lib.srvrob_thresholds(s.ctypes.data_as(P), zz.ctypes.data_as(P), J.ctypes.data_as(P))
        got[k] = J
    assert np.allclose(got, expect, rtol=1e-10, atol=0)
    spec = importlib.util.spec_from_file_location("srvrob_gen", tmp_path / "srvrob.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert np.allclose(np.array(mod.Thresholds().run(Z[:2000])), expect[:2000], rtol=1e-10, atol=0)


def test_emit_threshold_arguments_checked(setup, tmp_path):
    from fdi_symbolic.codegen import emit
    from fdi_symbolic.errors import CodegenError

    _, d, f, th, env = setup
    with pytest.raises(CodegenError, match="needs the noise thresholds"):
        emit(f, tmp_path, "x1", envelope=env)
    with pytest.raises(CodegenError, match="3 positive finite"):
        emit(f, tmp_path, "x2", thresholds=[1.0, 2.0])
    with pytest.raises(CodegenError, match="ModelErrorEnvelope"):
        emit(f, tmp_path, "x3", thresholds=th, envelope="wide")
    other = realize(d, params=d.model.nominal, Ts=2e-3)
    with pytest.raises(CodegenError, match="Ts"):
        emit(other, tmp_path, "x4", thresholds=th, envelope=env)
    assert list(tmp_path.iterdir()) == []
