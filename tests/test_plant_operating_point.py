"""Physical signals at the edges, deviations inside; faults on the physical signals.

The plant is the quadruple-tank process of K. H. Johansson (IEEE Trans. Control Systems Technology 8(3), 2000) at
its minimum-phase operating point P-: levels h1 = 12.4 cm, h2 = 12.7 cm read in V (kc = 0.5 V/cm: 6.2 V and
6.35 V), pumps at v1 = v2 = 3.0 V (Table II).  The model is linear about that point; records, ranges and thresholds
are in the absolute volts the sensors read.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.injection import ActuatorGain, SensorGain, SensorOffset, SensorStuck
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.plant import simulate_model
from fdi_symbolic.thresholds import calibrate_thresholds
from tests.test_codegen_accuracy_plants import four_tank_text

Y0 = {"h1": 6.2, "h2": 6.35}
U0 = {"v1": 3.0, "v2": 3.0}


def four_tank_at_operating_point(tmp_path) -> TransferMatrixModel:
    path = tmp_path / "four_tank_op.toml"
    path.write_text(four_tank_text("minimum_phase", "four_tank_op", 10.0, """[runtime]
Ts = 1.0
mask = 600.0
operating_point = { h1 = 6.2, h2 = 6.35, v1 = 3.0, v2 = 3.0 }
"""))
    return TransferMatrixModel.from_file(path)


@pytest.fixture
def tanks(tmp_path):
    m = four_tank_at_operating_point(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design_structured_residuals(m)
    return m, d, realize(d, params=m.nominal)


def _inputs(n, seed=0, around=3.0):
    rng = np.random.default_rng(seed)
    steps = rng.uniform(-0.3, 0.3, size=(n // 300 + 1, 2))
    return around + np.repeat(steps, 300, axis=0)[:n]


def test_records_are_absolute_and_start_at_the_operating_point(tanks):
    m, _, _ = tanks
    rec = simulate_model(m, np.full((200, 2), 3.0), noise=0)
    assert np.allclose(rec.y, [Y0["h1"], Y0["h2"]])          # held at the operating point: the levels stay
    assert np.allclose(rec.u, 3.0)


def test_a_pump_at_70_percent_held_at_its_operating_point_is_detected_and_isolated(tanks):
    m, d, f = tanks
    calib = [simulate_model(m, _inputs(4000, seed=k), seed=k) for k in range(3)]
    th = calibrate_thresholds(f, calib)
    rec = simulate_model(m, np.full((3000, 2), 3.0), faults=[ActuatorGain(0.7, 1000.0, input="v1")], seed=7)
    # the pump delivers 2.1 V of its 3 V: a step of -0.9 V on the deviation, although the command never moves
    res = ResidualMonitor(f, thresholds=th).run(rec)
    onset = int(1000.0 / f.Ts)
    assert set(res.decisions[:onset]) <= {"no fault"}
    assert res.decisions[-1] == "f_v1"
    first = onset + int(np.argmax(res.decisions[onset:] == "f_v1"))
    assert (first - onset) * f.Ts < 300.0                   # isolated within a few time constants


def test_thresholds_on_absolute_records_equal_those_on_deviations(tanks):
    m, _, f = tanks
    recs = [simulate_model(m, _inputs(3000, seed=k), seed=k) for k in range(2)]
    z0 = np.array([Y0["h1"], Y0["h2"], U0["v1"], U0["v2"]])
    absolute = calibrate_thresholds(f, recs)
    deviations = calibrate_thresholds(f, [np.column_stack([r.y, r.u]) - z0 for r in recs], z_offset=[0.0] * 4)
    assert np.allclose(absolute, deviations, rtol=1e-9, atol=0)


def test_signal_ranges_are_checked_in_absolute_units(tanks):
    m, _, f = tanks
    th = calibrate_thresholds(f, [simulate_model(m, _inputs(3000, seed=1), seed=1)])
    rec = simulate_model(m, _inputs(3000, seed=2), seed=2)
    assert "unknown" not in set(ResidualMonitor(f, thresholds=th).run(rec).decisions)     # 6 V levels: in range
    y = rec.y.copy()
    y[2000:, 0] = 10.5                                       # above [signals.h1] max = 10 V
    out = ResidualMonitor(f, thresholds=th).run(np.column_stack([y, rec.u]))
    assert out.decisions[-1] == "f_h1"


@pytest.mark.parametrize("fault, expect", [
    (SensorGain("h1", 0.9, 100.0), 0.9 * Y0["h1"]),            # 90 % of the absolute level
    (SensorOffset("h1", 0.5, 100.0), Y0["h1"] + 0.5),
    (SensorStuck("h1", 100.0), Y0["h1"]),
])
def test_sensor_faults_act_on_the_absolute_reading(tanks, fault, expect):
    m, _, _ = tanks
    rec = simulate_model(m, np.full((300, 2), 3.0), faults=[fault], noise=0)
    assert rec.y[-1, 0] == pytest.approx(expect)


def test_a_model_without_operating_point_is_taken_about_zero():
    m = TransferMatrixModel.from_strings([["2/(s + 1)"]])
    rec = simulate_model(m, np.ones((2000, 1)), Ts=0.01, faults=[ActuatorGain(0.5, 10.0)], noise=0)
    assert rec.y[-1, 0] == pytest.approx(1.0, abs=1e-3)      # half of 2 x 1
