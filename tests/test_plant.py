"""Records and a linear simulator for any model (``fdi_symbolic.plant``), and the monitor on an engineer's own
plant (the three tanks of models/three_tank.toml: three level sensors, two pumps, ~90 s time constants, an
unmeasured inflow as a disturbance), scheduled parameters, plant-owned sensor aliases.
"""

from __future__ import annotations

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.injection import (
    ActuatorGain,
    ActuatorOffset,
    ProcessFault,
    SensorDrift,
    SensorDropout,
    SensorGain,
    SensorOffset,
    SensorStuck,
)
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.plant import simulate_model
from fdi_symbolic.records import Record
from fdi_symbolic.thresholds import calibrate_thresholds


@pytest.fixture(scope="module")
def tanks():
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    f = realize(design_structured_residuals(m), params=m.nominal)          # Ts from [runtime]
    n = 2400                                                                 # 20 minutes at 0.5 s
    t = np.arange(n) * 0.5
    U = np.column_stack([0.02 + 0.01 * (t > 300), np.full(n, 0.01)])          # a pump step at 300 s
    q3 = (0.005 * (t > 150))[:, None]                                         # the unmeasured inflow steps at 150 s
    return m, f, t, U, q3


def test_three_tank_monitor_detects_and_isolates_a_level_offset(tanks):
    """Calibrated from a fault-free array record (not a servo record), with the mask and sample time of the model
    file: no false alarm in 20 fault-free minutes, a 1 cm offset of the h3 sensor isolated as f_h3, and one of the
    h1 sensor reported as the candidate set {f_h1, f_q1} (a tank's sensor and pump look alike), never as one
    wrong fault."""
    m, f, t, U, q3 = tanks
    assert f.Ts == 0.5 and m.mask == 120.0
    th = calibrate_thresholds(f, [simulate_model(m, U, disturbances=q3, seed=1).z()])
    mon = ResidualMonitor(f, th)
    free = mon.run(simulate_model(m, U, disturbances=q3, seed=2))
    assert free.false_alarm_count == 0 and free.isolated == "no fault"
    rec = simulate_model(m, U, faults=[SensorOffset("h3", 0.01, 600.0)], disturbances=q3, seed=3)
    assert rec.fault_onset == 600.0 and rec.fault_labels[-1] == "f_h3"
    res = mon.run(rec)
    assert res.isolated == "f_h3" and res.false_alarm_count == 0 and res.detection_time < 30.0
    singles = {d for d in res.decisions.astype(str) if d not in ("no fault", "unknown") and "|" not in d}
    assert singles == {"f_h3"}
    res1 = mon.run(simulate_model(m, U, faults=[SensorOffset("h1", 0.01, 600.0)], disturbances=q3, seed=4))
    assert res1.candidates == {"f_h1", "f_q1"} and res1.false_alarm_count == 0
    assert all("f_h1" in d.split("|") for d in res1.decisions[t >= 700].astype(str) if d != "no fault")


def test_unlabelled_arrays_do_not_call_the_fault_a_false_alarm(tanks):
    m, f, t, U, q3 = tanks
    th = calibrate_thresholds(f, [simulate_model(m, U, disturbances=q3, seed=1)])
    rec = simulate_model(m, U, faults=[SensorOffset("h3", 0.01, 600.0)], disturbances=q3, seed=3)
    text = ResidualMonitor(f, th).run(rec.z()).summary()
    assert "alarm onsets" in text and "carry no fault labels" in text and "false alarms" not in text.split(";")[2]


def test_zero_order_hold_is_exact_and_faults_act_as_named():
    m = TransferMatrixModel.from_strings([["2/(s + 1)", "0"], ["1/(s + 2)", "1/(s + 1)"]], inputs=["a", "b"])
    Ts, n = 0.1, 400
    t = np.arange(n) * Ts
    U = np.ones((n, 2))
    rec = simulate_model(m, U, Ts=Ts, noise=0)
    assert np.allclose(rec.y[:, 0], 2 * (1 - np.exp(-t)), atol=1e-12)          # a step through ZOH: exact
    base = rec.y
    cases = [
        (SensorDrift("y1", 0.5, 10.0), lambda y: np.allclose(y[t >= 10, 0] - base[t >= 10, 0], 0.5 * (t[t >= 10] - 10))),
        (SensorGain("y2", 2.0, 10.0), lambda y: np.allclose(y[t >= 10, 1], 2 * base[t >= 10, 1])),
        (SensorStuck("y1", 10.0), lambda y: np.all(y[t >= 10, 0] == base[t == 10, 0])),
        (SensorDropout("y2", 10.0), lambda y: np.all(y[t >= 10, 1] == 0)),
        (ActuatorGain(0.0, 10.0, input="b"), lambda y: abs(y[-1, 1] - 0.5) < 1e-6),          # only a's 1/(s+2) left
        (ActuatorOffset(1.0, 10.0, input="a"), lambda y: abs(y[-1, 0] - 4.0) < 1e-6),
        (ProcessFault("leak", ["0", "-1/(s + 3)"], 3.0, 10.0), lambda y: abs(y[-1, 1] - (base[-1, 1] - 1)) < 1e-6),
    ]
    for fault, ok in cases:
        r = simulate_model(m, U, Ts=Ts, faults=[fault], noise=0)
        assert ok(r.y), fault
        assert r.fault_labels[-1] == fault.fault and r.fault_labels[0] == "no fault"
    assert np.all(rec.u == U)                                                    # the record keeps the command
    noisy = simulate_model(m, U, Ts=Ts, noise={"y2": 0.1}, seed=5)
    assert np.all(noisy.y[:, 0] == base[:, 0]) and 0.08 < np.std(noisy.y[:, 1] - base[:, 1]) < 0.12


@pytest.mark.parametrize("kwargs, match", [
    (dict(faults=[SensorOffset("h9", 0.01, 1.0)]), "not an output of model 'three_tank'"),
    (dict(faults=[ActuatorGain(0.5, 1.0)]), r"'u': not an input of model 'three_tank' \(inputs \['q1', 'q2'\]\)"),
    (dict(faults=[SensorOffset("h1", 0.01, 1.0), SensorOffset("h1", 0.02, 2.0)]), "two SensorOffset faults on 'h1'"),
    (dict(faults=[ProcessFault("leak", ["1/s"], 1.0, 1.0)]), "column has 1 entries, the model 3 outputs"),
    (dict(faults=["f_h1"]), "unknown fault 'f_h1'"),
    (dict(u=np.zeros((10, 3))), r"u must be an \(N, 2\) array"),
    (dict(u=np.full((10, 2), np.nan)), "must be finite"),
    (dict(noise={"x": 1.0}), "noise names unknown outputs"),
    (dict(noise=-1.0), "finite and >= 0"),
    (dict(disturbances=np.zeros((5, 1))), r"disturbances must be an \(10, 1\) array"),
    (dict(Ts=0.0), "Ts must be a sample time in 1e-9 ... 1e5 s"),
    (dict(start="hot"), "start must be"),
    (dict(params={"Ar": -1.0}), "parameter .Ar. is declared positive"),
])
def test_simulate_model_bad_input(kwargs, match):
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    args = {"u": np.zeros((10, 2)), **kwargs}
    with pytest.raises(SimulationError, match=match):
        simulate_model(m, **args)


def test_record_conversions_and_strict_csv(tmp_path):
    rec = Record.from_array(np.arange(12.0).reshape(4, 3), Ts=0.5, outputs=["h1", "h2"], inputs=["q1"],
                            fault_labels=["no fault", "no fault", "f_h1", "f_h1"])
    back = Record.from_csv(rec.to_csv(tmp_path / "r.csv"), ["h1", "h2"], ["q1"])
    assert np.array_equal(back.z(), rec.z()) and list(back.fault_labels) == list(rec.fault_labels)
    df = rec.to_frame()
    assert list(df.columns) == ["t", "h1", "h2", "q1", "fault_label"]
    again = Record.from_frame(df[["q1", "t", "h2", "h1", "fault_label"]], ["h1", "h2"], ["q1"])   # any column order
    assert np.array_equal(again.z(), rec.z()) and again.fault_onset == 1.0
    bad = [("t,h1,q1\n0,1,2\n", "lacks \\['h2'\\]"), ("t,h1,h2,q1\n0,1,2\n", "3 fields, expected 4"),
           ("t,h1,h2,q1\n0,1,x,2\n", "non-numeric"), ("t,h1,h2,q1\n1,1,2,3\n1,1,2,3\n", "strictly increasing"),
           ("t,h1,h1,h2,q1\n0,1,1,2,3\n", "repeats \\['h1'\\]"), ("t,h1,h2,q1\nnan,1,2,3\n", "not finite")]
    for k, (text, match) in enumerate(bad):
        p = tmp_path / f"bad{k}.csv"
        p.write_text(text)
        with pytest.raises(SimulationError, match=match):
            Record.from_csv(p, ["h1", "h2"], ["q1"])
    with pytest.raises(SimulationError, match="no signal"):
        rec.z(["h3"])
    with pytest.raises(SimulationError, match="not signal names"):
        Record.from_array(np.zeros((2, 2)), 1.0, ["h 1"], ["q1"])


def test_monitor_refuses_a_record_at_another_rate(tanks):
    m, f, t, U, q3 = tanks
    rec = simulate_model(m, U[:100], Ts=1.0, disturbances=q3[:100])
    with pytest.raises(SimulationError, match="sampled every 1 s, the filter every 0.5 s"):
        ResidualMonitor(f, 1.0).run(rec)


def _shifted(rec: Record, t0: float) -> Record:
    return Record(rec.t + t0, rec.y, rec.u, rec.outputs, rec.inputs, rec.fault_labels)


@pytest.mark.parametrize("Ts", [0.5, 1.0])
def test_three_tanks_at_any_start_time_give_the_same_diagnosis(tanks, Ts):
    """The mask and every delay count from the record's first sample and the sample time holds at epoch
    magnitudes, so the same fault-free and faulty tank records at t0 = 0, 100, -20 and 1.7e9 s (epoch seconds; at
    the model's 0.5 s and at 1 s) give the same flags, decisions, delays and thresholds."""
    m, _, t, U, q3 = tanks
    f = realize(design_structured_residuals(m), params=m.nominal, Ts=Ts)
    k = slice(None, None, int(Ts / 0.5))
    U, q3 = U[k], q3[k]
    cal = simulate_model(m, U, Ts=Ts, disturbances=q3, seed=1)
    recs = [simulate_model(m, U, Ts=Ts, disturbances=q3, seed=2),
            simulate_model(m, U, Ts=Ts, faults=[SensorOffset("h3", 0.01, 600.0)], disturbances=q3, seed=3)]
    th = calibrate_thresholds(f, [cal])
    ref = [ResidualMonitor(f, th).run(r) for r in recs]
    assert ref[0].isolated == "no fault" and ref[1].isolated == "f_h3" and ref[1].detection_time < 30.0
    for t0 in (100.0, -20.0, 1.7e9):
        assert np.array_equal(calibrate_thresholds(f, [_shifted(cal, t0)]), th)
        for want, rec in zip(ref, recs):
            got = ResidualMonitor(f, th).run(_shifted(rec, t0))
            assert np.array_equal(got.flags, want.flags) and list(got.decisions) == list(want.decisions)
            assert (got.isolated, got.false_alarm_count, got.detection_time, got.isolation_time, got.candidates) == \
                (want.isolated, want.false_alarm_count, want.detection_time, want.isolation_time, want.candidates)
            assert got.t[0] == rec.t[0] + t0 and got.summary().split(";")[1:] == want.summary().split(";")[1:]


# ---------------------------------------------------------------- parameters that vary while running
def _steering(n, Ts=0.01):
    t = np.arange(n) * Ts
    return (0.02 * np.sin(2 * np.pi * 0.2 * t) + 0.01 * np.sign(np.sin(2 * np.pi * 0.05 * t)))[:, None]


def test_simulate_model_constant_schedule_equals_constant_parameter_run(vehicle_vx):
    m = vehicle_vx[0]
    u = _steering(1500)
    const = simulate_model(m, u, params={"vx": 20.0}, seed=4)
    assert np.array_equal(simulate_model(m, u, params={"vx": np.full(1500, 20.0)}, seed=4).y, const.y)
    assert np.array_equal(simulate_model(m, u, params={"vx": lambda t: 20.0 + 0 * t}, seed=4).y, const.y)
    # the parameter-varying path (the value changes at 10 s) equals the constant run before the change
    step = simulate_model(m, u, params={"vx": np.where(np.arange(1500) < 1000, 20.0, 30.0)}, seed=4)
    assert np.max(np.abs(step.y[:1000] - const.y[:1000])) < 1e-9 * np.max(np.abs(const.y))
    assert np.max(np.abs(step.y[1000:] - const.y[1000:])) > 1e-3
    assert step.meta["scheduled"]["vx"][-1] == 30.0


def test_simulate_model_schedule_array_and_callable_agree(vehicle_vx):
    m = vehicle_vx[0]
    u = _steering(800)
    ramp = simulate_model(m, u, params={"vx": 15.0 + 2.5 * np.arange(800) * 0.01}, noise=0)
    fn = simulate_model(m, u, params={"vx": lambda t: 15.0 + 2.5 * t}, noise=0)
    scalar_fn = simulate_model(m, u, params={"vx": lambda t: 15.0 + 2.5 * float(t)}, noise=0)
    assert np.allclose(ramp.y, fn.y, rtol=0, atol=1e-12) and np.allclose(fn.y, scalar_fn.y, rtol=0, atol=1e-12)
    # slowly varying: close to the frozen plant at the same speed at each instant (steady state of a constant input)
    u1 = np.full((3000, 1), 0.01)
    slow = simulate_model(m, u1, params={"vx": np.linspace(20.0, 22.0, 3000)}, noise=0)
    frozen = simulate_model(m, u1, params={"vx": 22.0}, noise=0)
    assert np.allclose(slow.y[-1], frozen.y[-1], rtol=0.02)


@pytest.mark.parametrize("params, match", [
    ({"vx": np.ones(5)}, "one value per sample"),
    ({"vx": np.full(100, np.nan)}, "finite"),
    ({"vx": np.linspace(-1.0, 1.0, 100)}, "declared positive"),
    ({"vx": lambda t: t / 0}, "callable failed|finite"),
    ({"nope": np.ones(100)}, "nope"),
    ({"vx": "fast"}, "number"),
])
def test_simulate_model_bad_schedule_refused(vehicle_vx, params, match):
    with pytest.raises(SimulationError, match=match):
        simulate_model(vehicle_vx[0], np.zeros((100, 1)), params=params)


_ALIAS_PROBE = r"""
import sys, numpy as np
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.injection import SensorOffset
from fdi_symbolic.model import TransferMatrixModel
from fdi_symbolic.plant import simulate_model
tank = TransferMatrixModel.from_file("models/three_tank.toml")
try:
    simulate_model(tank, np.zeros((20, tank.nu)), Ts=1.0, faults=[SensorOffset("tacho", 5.0, 1.0)], noise=0)
    print("accepted")
except SimulationError as exc:
    print("refused:", exc)
servo = TransferMatrixModel.from_file("models/servo.toml")
rec = simulate_model(servo, np.full((3000, 1), 0.01), faults=[SensorOffset("tacho", 5.0, 1.0)], noise=0)
free = simulate_model(servo, np.full((3000, 1), 0.01), noise=0)
print("label:", rec.fault_labels[-1], "offset:", (rec.y[-1] - free.y[-1]).round(9).tolist())
print("servo imported:", "fdi_symbolic.servo" in sys.modules)
import fdi_symbolic.servo
try:
    simulate_model(tank, np.zeros((20, tank.nu)), Ts=1.0, faults=[SensorOffset("tacho", 5.0, 1.0)], noise=0)
    print("after importing the servo: accepted")
except SimulationError:
    print("after importing the servo: refused")
"""


def test_sensor_aliases_belong_to_the_plant_not_to_a_process_wide_table():
    """"tacho" names y2 on the servo because models/servo.toml declares it ([signals.y2] alias),
    without any import of the servo package; a plant without that alias (the three-tank) refuses it naming its
    outputs, and importing the servo registers nothing process-wide."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", _ALIAS_PROBE], cwd=root, capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "PYTHONPATH": str(root)})
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("refused: SensorOffset on 'tacho': not an output of model 'three_tank' (outputs ['h1',")
    assert lines[1] == "label: f_y2 offset: [0.0, 5.0]"
    assert lines[2] == "servo imported: False"
    assert lines[3] == "after importing the servo: refused"
