"""The residual monitor (``fdi_symbolic.monitor``) on the simulated servo (paper section VII, Figs. 5-8) and the
vehicle: no false alarms, online equals offline, non-finite and absurd samples, debounce and decisions on evidence
that holds, isolation times and candidate sets, scheduled parameters, plain record objects.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fdi_symbolic import FaultSignature, TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.servo import (
    SensorOffset,
    SensorStuck,
    encoder,
    pwm,
    simulate,
    simulate_many,
    tacho,
)
from fdi_symbolic.servo.experiments import setup_experiment1
from fdi_symbolic.thresholds import calibrate_thresholds


@pytest.fixture(scope="module")
def setup():
    return setup_experiment1()


def test_twenty_fault_free_runs_give_no_false_alarm(setup):
    recs = simulate_many(20, duration=30.0, seeds=list(range(100, 120)))
    mon = setup.monitor()
    for rec in recs:
        res = mon.run(rec)
        assert res.false_alarm_count == 0 and res.isolated == "no fault" and res.detection_time is None


def test_online_step_equals_batch_run(setup):
    rec = simulate(duration=6.0, faults=[SensorOffset("tacho", 5.0, 4.0)], seed=9)
    mon = setup.monitor()
    batch = mon.run(rec)
    mon.reset()
    steps = [mon.step(y, u) for y, u in zip(rec.y, rec.u)]
    R = np.array([s.residuals for s in steps])
    assert np.allclose(R, batch.residuals, rtol=1e-9, atol=1e-9 * np.max(np.abs(R), axis=0))
    assert [s.decision for s in steps] == list(batch.decisions)


def test_nonfinite_samples_are_flagged_and_do_not_poison(setup):
    rec = simulate(duration=6.0, seed=10)
    tacho(rec)[4000] = np.nan
    pwm(rec)[4500] = np.inf
    res = setup.monitor().run(rec)
    assert res.invalid_samples == 2 and res.false_alarm_count == 0
    assert np.all(np.isfinite(res.residuals[4501:]))
    mon = setup.monitor()
    for _ in range(3):
        mon.step([30.0, 30.0], [0.0136])
    out = mon.step([np.nan, 30.0], [0.0])
    assert not out.valid and np.all(np.isnan(out.residuals)) and np.all(np.isfinite(mon.x))


def test_debounce_trades_detection_time_for_false_alarms(setup):
    rec = simulate(duration=20.0, faults=[SensorOffset("tacho", 5.0, 15.0)], seed=11)
    plain = setup.monitor().run(rec)
    slow = setup.monitor(debounce=(20, 25)).run(rec)
    assert slow.isolated == "f_y2"
    assert slow.detection_time >= plain.detection_time + 0.019


def test_calibrated_thresholds_cover_calibration_runs():
    m = TransferMatrixModel.from_file("models/servo.toml")
    f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)
    recs = simulate_many(2, duration=5.0, seeds=[1, 2])
    th = calibrate_thresholds(f, recs, margin=1.0, mask=2.0)
    th2 = calibrate_thresholds(f, recs, margin=1.0, quantile=0.5, mask=2.0)
    assert np.all(th2 < th)
    mon = ResidualMonitor(f, th * 1.0001, mask=2.0)
    assert all(mon.run(r).false_alarm_count == 0 for r in recs)


def test_unknown_pattern_is_reported_as_unknown():
    sig = FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"])
    m = TransferMatrixModel.from_file("models/servo.toml")
    f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)
    mon = ResidualMonitor(f, [1.0, 1.0, 1e9], mask=0.0, signature=sig, response_times=np.zeros((3, 3)),
                          practical=sig.matrix)
    assert mon.step([5.0, 0.0], [0.0]).decision == "unknown"     # only r2 fires: no column matches
    # at a threshold of 1e9, r3 sees no fault of plausible size: its quiet rules nothing out, and f_y1 fits
    mon = ResidualMonitor(f, [1.0, 1.0, 1e9], mask=0.0, signature=sig, response_times=np.zeros((3, 3)))
    assert mon.step([5.0, 0.0], [0.0]).decision == "f_y1"
    # with the design's response times, r1 and r3 (first-order, 2.36 s) may not have responded yet: both faults that
    # r2 sees stay candidates, and no single one is named
    mon = ResidualMonitor(f, [1.0, 1.0, 1e9], mask=0.0, signature=sig, practical=sig.matrix)
    assert mon.step([5.0, 0.0], [0.0]).decision == "f_y1|f_u"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(thresholds=[1.0, 1.0]), "2 thresholds for 3 residuals"),
        (dict(thresholds=[1.0, -1.0, 1.0]), "positive finite"),
        (dict(thresholds=1.0, mask=-1.0), "mask must be"),
        (dict(thresholds=1.0, mask=1.0, debounce=(3, 2)), "debounce must be"),
        (dict(thresholds=1.0, mask=1.0, z_offset=[0.0]), "z_offset must be 3"),
        (dict(thresholds=1.0), r"no mask: give mask= .*settles to 1 % in 3.\d+ s"),   # no servo constant by default
    ],
)
def test_bad_monitor_arguments(setup, kwargs, match):
    with pytest.raises(SimulationError, match=match):
        ResidualMonitor(setup.filter, **kwargs)


def test_bad_data_shapes(setup):
    mon = setup.monitor()
    with pytest.raises(SimulationError, match="hold 3 values"):
        mon.step([1.0], [0.0])
    with pytest.raises(SimulationError, match="must be an \\(N, 3\\) array"):
        mon.run(np.zeros((5, 2)))
    with pytest.raises(SimulationError, match="fault-free"):
        calibrate_thresholds(setup.filter, [simulate(duration=1.0, faults=[SensorOffset("tacho", 1, 0.5)])], mask=0.5)
    m = TransferMatrixModel.from_file("models/servo.toml")
    sym = realize(design_structured_residuals(m, normalize="paper"), Ts=1e-3)
    sym_free = realize(design_structured_residuals(TransferMatrixModel.from_strings(
        [["K/(s+1)"], ["1/(s+2)"]]), poles=-3), Ts=1e-3)
    assert sym.numeric
    with pytest.raises(SimulationError, match="runtime parameters"):
        ResidualMonitor(sym_free, 1.0)


def test_stuck_encoder_at_a_regulated_speed_is_invisible(setup):
    """A limit of every residual scheme: frozen at the value it should read, the encoder stays consistent."""
    rec = simulate(duration=25.0, faults=[SensorStuck("encoder", 15.0)], seed=7)
    assert setup.monitor().run(rec).isolated == "no fault"


def test_first_decision_isolation_time_and_candidates():
    """The tacho offset is detected at once; while r3 (a filtered comparison) has not responded yet the decision is
    the candidate set f_y2|f_u, not a single fault; the final single fault f_y2 holds from about 20 ms on."""
    from fdi_symbolic.servo import experiment1

    res = experiment1([SensorOffset("tacho", 5.0, 15.0)], duration=20.0)
    assert res.candidates == frozenset({"f_y2"}) and res.isolated == "f_y2"
    assert res.first_decision == "f_y2|f_u" and res.detection_time == pytest.approx(0.0)
    assert 0.0 < res.isolation_time < 0.2
    after = res.decisions[(res.t >= 15.0) & (res.t < 15.0 + res.isolation_time)]
    assert set(after) - {"f_y2"}                      # something else was decided before the isolation time
    assert "first decision: f_y2|f_u" in res.summary() and "named from +" in res.summary()


def test_indistinguishable_faults_give_a_candidate_set():
    import numpy as np

    from fdi_symbolic.monitor import summarize

    t = np.arange(6) * 1.0
    dec = np.array(["no fault", "no fault", "f_a|f_b", "f_a", "f_a|f_b", "f_a|f_b"], dtype=object)
    res = summarize(t, np.zeros((6, 1)), np.zeros((6, 1)), dec, np.ones(6, bool), 2.0, np.ones(1))
    assert res.candidates == frozenset({"f_a", "f_b"}) and res.isolated == "f_a|f_b" and res.isolation_time is None


def test_isolation_time_when_the_first_alarm_is_already_final():
    import numpy as np

    from fdi_symbolic.monitor import summarize

    t = np.arange(6) * 1.0
    dec = np.array(["no fault", "no fault", "no fault", "f_a", "f_a", "f_a"], dtype=object)
    res = summarize(t, np.zeros((6, 1)), np.zeros((6, 1)), dec, np.ones(6, bool), 2.0, np.ones(1))
    assert res.isolation_time == 1.0 and res.detection_time == 1.0 and res.first_decision == "f_a"


def test_any_plant_records_as_arrays_and_named_columns():
    """A plant that is not the servo: calibrate from arrays, run on a dict of named columns (pandas works alike)."""
    import numpy as np
    import pandas as pd

    from fdi_symbolic.thresholds import calibrate_thresholds

    m = TransferMatrixModel.from_strings([["2/(s + 1)"], ["1/(s + 3)"]], outputs=["p", "q"], inputs=["v"])
    f = realize(design_structured_residuals(m, poles=-4), params={}, Ts=0.01)
    rng = np.random.default_rng(0)
    n = 3000
    v = np.sin(np.arange(n) * 0.01)
    from scipy.signal import lsim

    tt = np.arange(n) * 0.01
    p = lsim(([2.0], [1.0, 1.0]), v, tt)[1] + 0.01 * rng.standard_normal(n)
    q = lsim(([1.0], [1.0, 3.0]), v, tt)[1] + 0.01 * rng.standard_normal(n)
    th = calibrate_thresholds(f, [np.column_stack([p, q, v])], mask=1.0, margin=2.0)
    mon = ResidualMonitor(f, th, mask=1.0)
    assert mon.run({"p": p, "q": q, "v": v}).false_alarm_count == 0
    faulty = pd.DataFrame({"v": v, "q": q, "p": p + 1.0 * (tt > 20)})
    res = mon.run(faulty)
    assert res.candidates == frozenset({"f_p"}) and res.detected_at == pytest.approx(20.01, abs=0.05)
    with pytest.raises(SimulationError, match="no columns \\['v'\\]"):
        mon.run({"p": p, "q": q})


def test_monitor_pickles_and_deep_copies_mid_record(setup):
    """A monitor that has run a record (its compiled filter, a ctypes library, in use) and is in
    the middle of an online record round-trips through pickle and deepcopy; the copy continues the online record
    with the same residuals and decisions, and runs a whole record with the same result."""
    import copy
    import pickle

    rec = simulate(duration=5.0, faults=[SensorOffset("tacho", 5.0, 3.5)], seed=12)
    mon = setup.monitor()
    batch = mon.run(rec)
    mon.reset()
    z = list(zip(encoder(rec), tacho(rec), pwm(rec)))
    half = len(z) // 2
    for a, b, c in z[:half]:
        mon.step([a, b], [c])
    copies = [pickle.loads(pickle.dumps(mon)), copy.deepcopy(mon)]
    rest = [(a, b, c) for a, b, c in z[half:]]
    want = [mon.step([a, b], [c]) for a, b, c in rest]
    for cp in copies:
        got = [cp.step([a, b], [c]) for a, b, c in rest]
        assert [s.decision for s in got] == [s.decision for s in want]
        assert np.array_equal(np.array([s.residuals for s in got]), np.array([s.residuals for s in want]))
        res = cp.run(rec)
        assert np.array_equal(res.residuals, batch.residuals) and list(res.decisions) == list(batch.decisions)
        assert res.isolated == batch.isolated == "f_y2"


def test_same_servo_record_at_any_start_time_gives_the_same_diagnosis(setup):
    """The mask counts from the record's first sample, not from t = 0 (counted from t = 0, a fault-free record at
    t0 = 100 gives 57 alarms and f_y1|f_u, and at t0 = -20 the 5 rpm tacho offset is missed), online, offline and in the
    calibration, at t0 = 0, 100, -20 and epoch seconds (1.7e9, 1 ms steps rounded to 2.4e-7 s)."""
    import dataclasses

    free = simulate(duration=6.0, seed=3)
    fault = simulate(duration=12.0, faults=[SensorOffset("tacho", 5.0, 6.0)], seed=4)
    mon = setup.monitor()
    ref = [mon.run(r) for r in (free, fault)]
    assert ref[0].isolated == "no fault" and ref[0].false_alarm_count == 0 and ref[1].isolated == "f_y2"
    th = calibrate_thresholds(setup.filter, [free], mask=3.0, z_offset=setup.z_offset)
    for t0 in (100.0, -20.0, 1.7e9):
        for want, rec in zip(ref, (free, fault)):
            got = mon.run(dataclasses.replace(rec, t=rec.t + t0))
            assert np.array_equal(got.flags, want.flags) and list(got.decisions) == list(want.decisions)
            assert (got.isolated, got.false_alarm_count, got.detection_time, got.isolation_time) == \
                (want.isolated, want.false_alarm_count, want.detection_time, want.isolation_time)
            assert got.detected_at == (None if want.detected_at is None else want.detected_at + t0)
        shifted = dataclasses.replace(free, t=free.t + t0)
        assert np.array_equal(calibrate_thresholds(setup.filter, [shifted], mask=3.0, z_offset=setup.z_offset), th)


def test_sensor_invalid_longer_than_the_filter_bridges_is_a_diagnosis(setup):
    """A sensor that is NaN throughout does not read as 'no fault'.  A gap of non-finite samples longer than max_gap
    (default: the filter's settling time) names that sensor's fault (or 'unknown' for an input or several signals)
    until a valid sample ends it, offline and online alike; short gaps are bridged."""
    mon = setup.monitor()
    limit = setup.filter.settling_time
    assert mon.max_gap == limit and 3.0 < limit < 4.0
    for column, name, want in ((tacho, "y2", "f_y2"), (encoder, "y1", "f_y1"), (pwm, "u", "unknown")):
        rec = simulate(duration=6.0, seed=5)
        column(rec)[:] = np.nan
        res = mon.run(rec)
        k = int(np.argmax(np.arange(1, 6001) * 1e-3 > limit))   # the first sample past the bridged gap
        assert set(res.decisions[:k]) == {"no fault"} and set(res.decisions[k:]) == {want}
        assert res.isolated == want and res.unbridged_samples == 6000 - k
        assert res.invalid_signals == {name: 6000} and f"non-finite: {name} 6000" in res.summary()
        mon.reset()
        online = [mon.step(y, u).decision for y, u in zip(rec.y, rec.u)]
        assert online == list(res.decisions)
    rec = simulate(duration=6.0, seed=6)
    tacho(rec)[4000:4100] = np.nan                             # 100 ms: bridged
    tacho(rec)[4200:] = np.nan                                 # to the end: 1.8 s, still within the limit
    encoder(rec)[4200:] = np.nan
    res = mon.run(rec)
    assert res.isolated == "no fault" and res.unbridged_samples == 0 and res.false_alarm_count == 0
    short = ResidualMonitor(setup.filter, setup.thresholds, mask=3.0, z_offset=setup.z_offset, max_gap=0.5).run(rec)
    assert set(short.decisions[4701:]) == {"unknown"} and set(short.decisions[4000:4100]) == {"no fault"}
    for bad in (-1.0, float("nan"), "1", True):
        with pytest.raises(SimulationError, match="max_gap must be"):
            ResidualMonitor(setup.filter, 1.0, mask=0.0, max_gap=bad)


# ---------------------------------------------------------------- parameters that vary while running
@pytest.fixture(scope="module")
def speed_ramp(vehicle_vx):
    """A fault-free 60 s drive with the speed ramping 15 -> 35 m/s (noise from the model file), and the same drive
    with a 0.02 rad/s offset (10x the noise) of the second gyro from 30 s."""
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.plant import simulate_model

    m = vehicle_vx[0]
    n, Ts = 6000, 0.01
    t = np.arange(n) * Ts
    u = (0.02 * np.sin(2 * np.pi * 0.2 * t) + 0.01 * np.sign(np.sin(2 * np.pi * 0.05 * t)))[:, None]
    vx = np.linspace(15.0, 35.0, n)
    clean = simulate_model(m, u, params={"vx": vx}, seed=11)
    faulty = simulate_model(m, u, params={"vx": vx}, seed=12, faults=[SensorOffset("r2", 0.02, 30.0)])
    return vx, clean, faulty


def test_speed_ramp_runtime_parameter_filter_fed_per_sample_has_no_false_alarm(vehicle_vx, speed_ramp):
    from fdi_symbolic.thresholds import noise_thresholds

    m, _, d, f = vehicle_vx
    vx, clean, faulty = speed_ramp
    th = noise_thresholds(f, m.noise, 0.1)          # the worst over the scheduled range 15 ... 35 m/s
    frozen = ResidualMonitor(realize(d, params={"vx": 25.0}), th).run(clean)
    assert frozen.false_alarm_count > 10                  # a filter frozen at 25 m/s alarms on a fault-free drive
    scheduled = ResidualMonitor(f, th).run(clean, params={"vx": vx})
    assert scheduled.false_alarm_count == 0 and scheduled.detected_at is None
    hit = ResidualMonitor(f, th).run(faulty, params={"vx": vx})
    assert hit.false_alarm_count == 0 and hit.detection_time is not None and hit.detection_time < 0.5
    assert "f_r2" in str(hit.isolated)
    # a callable of t gives the same as the array
    again = ResidualMonitor(f, th).run(faulty, params={"vx": lambda t: 15.0 + 20.0 * t / 59.99})
    assert np.allclose(again.residuals, hit.residuals, rtol=0, atol=1e-12)


def test_monitor_step_with_params_equals_run_sample_by_sample(vehicle_vx, speed_ramp):
    m, _, _, f = vehicle_vx
    vx, _, faulty = speed_ramp
    th = [1.0, 0.02, 0.02, 0.01]
    mon = ResidualMonitor(f, th, debounce=(2, 3))
    off = mon.run(faulty, params={"vx": vx})
    mon.reset()
    ks = range(2900, 3200)
    for k in range(3200):
        step = mon.step(faulty.y[k], faulty.u[k], params={"vx": vx[k]})
        if k in ks:
            assert np.allclose(step.residuals, off.residuals[k], rtol=0, atol=1e-12)
            assert step.decision == off.decisions[k]
    # without params the filter runs at its nominal values; a baked filter takes none
    with pytest.raises(SimulationError, match="baked in"):
        ResidualMonitor(f.at({"vx": 25.0}), th).run(faulty, params={"vx": vx})
    with pytest.raises(SimulationError, match="baked in"):
        ResidualMonitor(f.at({"vx": 25.0}), th).step(faulty.y[0], faulty.u[0], params={"vx": 20.0})


@pytest.mark.parametrize("params, match", [
    ({"vx": np.ones(3)}, "one value per sample"),
    ({"vx": np.full(6000, np.inf)}, "finite"),
    ({"vx": np.full(6000, -20.0)}, "declared positive"),
    ({"m": 1.0}, "unknown parameters"),
    ([25.0], "mapping"),
])
def test_monitor_run_bad_schedule_refused(vehicle_vx, speed_ramp, params, match):
    with pytest.raises(SimulationError, match=match):
        ResidualMonitor(vehicle_vx[3], 1.0).run(speed_ramp[1], params=params)


def test_calibrate_thresholds_on_scheduled_records(vehicle_vx, speed_ramp):
    _, _, d, f = vehicle_vx
    vx, clean, _ = speed_ramp
    frozen = calibrate_thresholds(realize(d, params={"vx": 25.0}), [clean], margin=1.0)
    scheduled = calibrate_thresholds(f, [clean], margin=1.0, params={"vx": vx})
    assert np.all(scheduled < 0.7 * frozen)          # the frozen filter's thresholds carry its model error
    per_record = calibrate_thresholds(f, [clean, clean], margin=1.0, params=[{"vx": vx}, {"vx": vx}])
    assert np.array_equal(per_record, scheduled)
    with pytest.raises(SimulationError, match="one per record"):
        calibrate_thresholds(f, [clean, clean], params=[{"vx": vx}])


def test_noise_thresholds_are_the_worst_over_the_scheduled_range(vehicle_vx):
    from fdi_symbolic.thresholds import noise_gains, noise_thresholds

    m, _, d, f = vehicle_vx
    g = noise_gains(f)
    ends = [noise_gains(realize(d, params={"vx": v})) for v in (15.0, 25.0, 35.0)]
    # the baked filters are balanced (realize.balanced_realization): a blind signal's gain is zero there only to the
    # rounding of the coefficients, about 1e-10 of the largest gain
    tol = 1e-9 * float(np.max(ends))
    assert np.all(g >= np.max(ends, axis=0) - tol)
    assert np.any(g > 1.2 * ends[1])      # the nominal speed is not the worst
    th = noise_thresholds(f, m.noise, 0.1)
    worst = noise_thresholds(realize(d, params={"vx": 35.0}), m.noise, 0.1)
    assert np.all(th >= worst - 1e-9 * float(np.max(worst)))


# ---------------------------------------------------------------- decisions on evidence that holds
# The vehicle of models/vehicle.toml at its nominal speed (numeric: the design takes 0.1 s), a steering input within
# range, thresholds calibrated on fault-free records; gyro and accelerometer offsets of 10x their noise, each in turn.
# STRONG is a strong structure given explicitly, so that these tests do not depend on the default structure's rows:
# r3 = r - r2 is static, r4 sees the gyro r only through its dynamics (so it flickers: fires, dips, fires again).
STRONG = [[0, 0, 1, 1], [0, 1, 1, 0], [1, 0, 1, 0], [1, 1, 0, 1]]       # residuals x (f_r, f_ay, f_r2, f_delta)
VEHICLE_FAULTS = [("r", 0.02), ("ay", 0.5), ("r2", 0.02)]


def _steering(n, Ts, seed):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    return sum(a * np.sin(2 * np.pi * f * t) for a, f in zip(rng.uniform(0.01, 0.04, 3), rng.uniform(0.1, 0.5, 3)))[:, None]


@pytest.fixture(scope="module")
def vehicle():
    from fdi_symbolic.plant import simulate_model

    m = TransferMatrixModel.from_file("models/vehicle.toml")
    m = m.substitute(m.nominal)
    n = int(40 / m.sample_time)
    out = {"model": m, "n": n}
    for name, structure in (("default", None), ("strong", STRONG)):
        f = realize(design_structured_residuals(m, structure=structure), Ts=m.sample_time)
        cal = [simulate_model(m, _steering(n, m.sample_time, 100 + k), seed=100 + k) for k in range(3)]
        out[name] = (f, calibrate_thresholds(f, cal))
    return out


def _wrong_single(decisions, truth):
    return [d for d in set(decisions) if d not in ("no fault", "unknown", truth) and "|" not in d
            and not d.startswith("more than one fault")]


def _consistent_summary(res):
    """MonitorResult's summary agrees with itself: a single isolated fault is its own only candidate, with an
    isolation time no earlier than the detection and at a sample whose decision named it."""
    if res.isolated in ("no fault", "unknown"):
        return res.candidates == frozenset() and res.isolation_time is None
    if "|" in res.isolated:
        return res.candidates == frozenset(res.isolated.split("|")) and res.isolation_time is None
    if res.candidates != {res.isolated} or res.isolation_time is None or res.isolation_time < res.detection_time:
        return False
    onset = res.record.fault_onset
    return res.decisions[np.searchsorted(res.t, onset + res.isolation_time - 1e-9)] == res.isolated


@pytest.mark.parametrize("debounce", [None, (3, 5)])
@pytest.mark.parametrize("design", ["default", "strong"])
def test_no_wrong_single_fault_on_a_flicker_vehicle(vehicle, design, debounce):
    """A residual that fired and dips under its threshold for a sample (or whose alarm pauses)
    rules nothing out, so no sample names a wrong single fault (a rule that trusts every dip names f_r2 on up to 141
    samples for a gyro-r offset with the strong structure and debounce (3, 5), f_r on 9 samples for an accelerometer
    offset with the default design); with the strong structure the yaw-rate faults are isolated and the accelerometer
    offset (0.5 m/s^2, at 1.006 times the smallest res4 shows) is f_ay or, while res4 dips, f_ay|f_r2: res2 alone
    also fits an f_r2 of 0.007 rad/s, which res1 and res3 (needing 0.013 and 0.017) would not show; the summary
    agrees with itself."""
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.plant import simulate_model

    m, n = vehicle["model"], vehicle["n"]
    f, th = vehicle[design]
    mon = ResidualMonitor(f, th, debounce=debounce)
    for signal, size in VEHICLE_FAULTS:
        for seed in range(3):
            rec = simulate_model(m, _steering(n, m.sample_time, seed), faults=[SensorOffset(signal, size, 30.0)],
                                 seed=seed)
            res = mon.run(rec)
            truth = f"f_{signal}"
            assert _wrong_single(res.decisions, truth) == [], (signal, seed)
            assert _consistent_summary(res), (signal, seed, res.isolated, res.candidates, res.isolation_time)
            assert res.false_alarm_count == 0
            if design == "strong":
                if signal == "ay":        # 0.5 against res4's 0.497: while res4 dips, res2 alone also fits a small
                    assert truth in res.candidates and res.candidates <= {truth, "f_r2"}, (seed, res.isolated)
                else:
                    assert res.isolated == truth and res.candidates == {truth}, (signal, seed)


@pytest.mark.parametrize("debounce", [None, (3, 5)])
def test_no_wrong_single_fault_servo_nominal_plant(debounce):
    """The servo's model simulated as it is (models/servo.toml, 1 kHz): encoder and tacho offsets of 10x the noise
    (2 rpm), four seeds each: no sample names a wrong single fault, each fault is isolated within 20 ms of the
    onset (the first sample naming it, not 2.46 s for the encoder, when the decision has stopped changing)."""
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.plant import simulate_model

    m = TransferMatrixModel.from_file("models/servo.toml")
    f = realize(design_structured_residuals(m, **m.design_options()), params=m.nominal, Ts=m.sample_time)
    t = np.arange(8000) * m.sample_time

    def u(seed):
        return (0.0093 + 0.003 * np.sin(2 * np.pi * np.random.default_rng(seed).uniform(0.1, 0.5) * t))[:, None]
    # records in absolute PWM: simulate_model subtracts the model's operating point (u0 = 0.00426) before the plant,
    # the monitor and the calibration subtract it again (physical signals at the edges, deviations inside)
    th = calibrate_thresholds(f, [simulate_model(m, u(50 + k), seed=50 + k) for k in range(2)])
    mon = ResidualMonitor(f, th, debounce=debounce)
    for signal in ("y1", "y2"):
        for seed in range(4):
            res = mon.run(simulate_model(m, u(seed), faults=[SensorOffset(signal, 2.0, 5.0)], seed=seed))
            assert _wrong_single(res.decisions, f"f_{signal}") == []
            assert res.isolated == f"f_{signal}" and _consistent_summary(res) and res.isolation_time < 0.02


@pytest.mark.parametrize("debounce", [None, (3, 5)])
def test_online_decisions_equal_offline_sample_by_sample(vehicle, debounce):
    """step() and run() decide alike at every sample, on a gyro offset that flickers in r4 (strong structure)."""
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.plant import simulate_model

    m, n = vehicle["model"], vehicle["n"]
    f, th = vehicle["strong"]
    mon = ResidualMonitor(f, th, debounce=debounce)
    rec = simulate_model(m, _steering(n, m.sample_time, 1), faults=[SensorOffset("r", 0.02, 30.0)], seed=1)
    offline = mon.run(rec).decisions
    Z = rec.z(f.inputs)
    mon.reset()
    online = [mon.step(z[:3], z[3:]).decision for z in Z]
    assert len(set(offline)) > 3 and list(online) == list(offline)


def test_online_state_decisions_equal_offline_on_random_states(vehicle):
    """The two decision paths on random residual states (0, 1 and undecided 2, with alarms that pause), for the
    default hold and the one-sample rule (hold=0)."""
    from fdi_symbolic import FaultSignature

    f, _ = vehicle["strong"]
    sig = FaultSignature(np.array(STRONG), ["f_r", "f_ay", "f_r2", "f_delta"], list(f.residuals))
    rt = np.array([[0, 0, 0.05, 0.03], [0, 0.03, 0.06, 0], [0, 0, 0, 0], [0.02, 0.04, 0, 0.04]])
    rng = np.random.default_rng(3)
    state = rng.choice([0, 1, 2], size=(3000, 4), p=[0.75, 0.2, 0.05])
    state[rng.random(3000) < 0.3] = 0                            # pauses of the alarm
    t = np.arange(3000) * f.Ts
    for hold in (None, 0.0):
        mon = ResidualMonitor(f, 1.0, mask=0.0, signature=sig, response_times=rt, hold=hold)
        offline = mon.set_decisions(state, t)
        online = [mon._decide(tuple(int(v) for v in row), float(tk)) for row, tk in zip(state, t)]
        assert list(online) == list(offline) and len(set(offline)) > 5


# hand-made residual states of the strong structure (r1: f_r2, f_delta; r2: f_ay, f_r2; r3: f_r, f_r2;
# r4: f_r, f_ay, f_delta), 10 ms samples; each row is (from sample, r1..r4 state) until the next row
_DIP = [(0, (0, 0, 1, 1)), (30, (0, 0, 1, 0)), (31, (0, 0, 1, 1))]           # r4 dips for one sample at 0.30 s
_QUIET = [(0, (0, 0, 1, 0))]                                                   # r3 alone: r4 never responds
_BLIP = [(0, (0, 0, 1, 1)), (90, (0, 1, 1, 1)), (91, (0, 0, 1, 1))]          # r2, blind to f_r, fires once
_PAUSE = [(0, (0, 0, 1, 1)), (80, (0, 0, 0, 0)), (83, (0, 0, 1, 0))]         # the alarm pauses for 30 ms


@pytest.mark.parametrize("rows, k, want", [
    (_DIP, 30, "f_r|f_r2"),          # a dip after firing: f_r stays (not f_r2 named alone)
    (_DIP, 80, "f_r"),               # isolated once r1, r2 have been quiet for their response times
    (_QUIET, 30, "f_r|f_r2"),        # f_r ruled out by a quiet r4, f_r2 not yet confirmed: not named alone (not f_r2)
    (_QUIET, 80, "unknown"),         # r1, r2 quiet for their response times too: neither fault fits
    (_BLIP, 90, "more than one fault: {f_r, f_ay}"),   # a residual at 1 rules out the faults it is blind to at
                                     # once: no single fault fits, r1 quiet rules out f_r2 and f_delta
    (_PAUSE, 109, "f_r"),            # the alarm goes on: r4 fired in it (is still undecided), r1 and r2 have been
                                     # quiet since it began (the clocks do not restart after the pause: not f_r2)
    (_PAUSE, 160, "unknown"),        # r4 quiet for longer than hold: f_r ruled out after all
])
def test_a_residual_rules_a_fault_out_only_on_evidence_that_holds(vehicle, rows, k, want):
    from fdi_symbolic import FaultSignature

    f, _ = vehicle["strong"]
    sig = FaultSignature(np.array(STRONG), ["f_r", "f_ay", "f_r2", "f_delta"], list(f.residuals))
    rt = np.array([[0, 0, 0.5, 0.34], [0, 0.34, 0.64, 0], [0, 0, 0, 0], [0.25, 0.41, 0, 0.41]])
    state = np.zeros((200, 4), dtype=int)
    for (start, row), nxt in zip(rows, [r[0] for r in rows[1:]] + [200]):
        state[start:nxt] = row
    mon = ResidualMonitor(f, 1.0, mask=0.0, signature=sig, response_times=rt)
    assert mon.hold == pytest.approx(0.64)
    t = np.arange(200) * 0.01
    assert mon.set_decisions(state, t)[k] == want


@pytest.mark.parametrize("decisions, isolated, candidates, isolation_time", [
    # most samples name f_r, the record ends on "unknown": candidates {f_r} and an isolation time, not {} and None
    (["no fault", "f_r", "f_r", "f_r", "unknown"], "f_r", {"f_r"}, 0.0),
    # named at once, one sample of a set later (a debounced flag dropping): isolation time 0, not +3 s
    (["no fault", "f_a", "f_a", "f_a|f_b", "f_a", "f_a"], "f_a", {"f_a"}, 0.0),
    (["no fault", "f_a|f_b", "f_a", "f_a", "f_a|f_b"], "f_a|f_b", {"f_a", "f_b"}, None),
    # mostly unknown, ending on f_a: the verdict "unknown" with no candidates (not candidates {f_a})
    (["no fault", "unknown", "unknown", "f_a"], "unknown", set(), None),
    (["no fault", "no fault", "no fault"], "no fault", set(), None),
])
def test_summary_isolated_candidates_and_isolation_time_agree(decisions, isolated, candidates, isolation_time):
    from fdi_symbolic.monitor import summarize

    n = len(decisions)
    t = np.arange(n) * 1.0
    res = summarize(t, np.zeros((n, 1)), np.zeros((n, 1)), np.array(decisions, dtype=object), np.ones(n, bool), 1.0,
                    np.ones(1))
    assert (res.isolated, res.candidates, res.isolation_time) == (isolated, frozenset(candidates), isolation_time)


def test_hold_must_be_seconds(vehicle):
    f, th = vehicle["strong"]
    for bad in (-1.0, math.nan, "1", True):
        with pytest.raises(SimulationError, match="hold must be a finite number of seconds >= 0"):
            ResidualMonitor(f, th, hold=bad)


def test_model_error_bound_is_not_combined_with_a_schedule(vehicle_vx):
    """A model-error bound (upper=) is built for the filter at fixed parameter values: run/step with params= per
    sample refuse it (its band would not cover the scheduled filter); constant upper thresholds still combine."""
    from fdi_symbolic.modelerror import ModelErrorBound

    _, _, d, f = vehicle_vx
    mon = ResidualMonitor(f, [1.0] * 4, upper=ModelErrorBound(d, Ts=0.01))
    Z = np.zeros((10, 4))
    with pytest.raises(SimulationError, match="does not cover the filter scheduled per sample"):
        mon.run(Z, params={"vx": np.full(10, 20.0)})
    with pytest.raises(SimulationError, match="does not cover the filter scheduled per sample"):
        mon.step([0.0, 0.0, 0.0], [0.0], params={"vx": 20.0})
    assert ResidualMonitor(f, [1.0] * 4, upper=[2.0] * 4).run(Z, params={"vx": np.full(10, 20.0)}).isolated == "no fault"


# ------------------------------------------------------------------ the monitor's home and its protocol
class _PlainRecord:
    """Not a Record: a time vector ``t``, ``z(names)`` and ``fault_onset``, nothing else."""

    def __init__(self, columns, Ts, onset=None):
        self.columns, self.fault_onset, self.asked = columns, onset, []
        self.t = 100.0 + np.arange(len(next(iter(columns.values())))) * Ts

    def z(self, names):
        self.asked.append(list(names))
        return np.column_stack([self.columns[n] for n in names])


def test_monitor_runs_a_plain_object_with_t_and_z_names():
    from fdi_symbolic.records import Record

    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    f = realize(design_structured_residuals(m, poles=[-3]), params=m.nominal, Ts=0.01)
    n = 600
    u = np.ones(n)
    y1 = 2.0 * (1 - np.exp(-0.01 * np.arange(n))) + 0.5 * (np.arange(n) >= 300)       # an offset on y1 at 3 s
    y2 = 0.5 * (1 - np.exp(-0.02 * np.arange(n)))
    plain = _PlainRecord({"u": u, "y2": y2, "y1": y1}, 0.01, onset=103.0)
    mon = ResidualMonitor(f, thresholds=0.2, mask=1.0)
    res = mon.run(plain)
    assert plain.asked == [list(f.inputs)]                   # asked once, by name, in the filter's order
    rec = Record.from_array(np.column_stack([y1, y2, u]), Ts=0.01, outputs=["y1", "y2"], inputs=["u"], t0=100.0)
    ref = mon.run(rec)
    assert np.array_equal(res.residuals, ref.residuals) and list(res.decisions) == list(ref.decisions)
    assert res.detected_at is not None and res.detection_time == pytest.approx(res.detected_at - 103.0)
    with pytest.raises(SimulationError, match="fault-free"):
        calibrate_thresholds(f, [plain], mask=1.0)
    plain.fault_onset = None
    assert calibrate_thresholds(f, [plain], mask=1.0).shape == (f.nr,)


def test_monitor_z_of_maps_a_record_of_another_layout():
    """``z_of=`` maps a record of the protocol, or a Record, to the filter input (a model bank's monitor); not a
    callable: refused."""
    from fdi_symbolic.records import Record

    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    f = realize(design_structured_residuals(m, poles=[-3]), params=m.nominal, Ts=0.01)
    n = 300
    cols = {"a": np.ones(n), "b": np.linspace(0.0, 1.0, n), "c": np.zeros(n)}
    plain = _PlainRecord(cols, 0.01)
    ref = ResidualMonitor(f, thresholds=0.2, mask=1.0).run(np.column_stack([cols["b"], cols["c"], cols["a"]]))
    res = ResidualMonitor(f, thresholds=0.2, mask=1.0, z_of=lambda r: r.z(["b", "c", "a"])).run(plain)
    assert np.array_equal(res.residuals, ref.residuals) and plain.asked == [["b", "c", "a"]]
    rec = Record.from_array(np.column_stack([cols["a"], cols["b"], cols["c"]]), 0.01, ["a", "b"], ["c"])
    res = ResidualMonitor(f, thresholds=0.2, mask=1.0, z_of=lambda r: r.z(["b", "c", "a"])).run(rec)
    assert np.array_equal(res.residuals, ref.residuals)
    with pytest.raises(SimulationError, match="z_of must be a callable"):
        ResidualMonitor(f, thresholds=0.2, mask=1.0, z_of="b, c, a")


@pytest.mark.parametrize("data", [
    [[1.0, 2.0, 3.0], [1.0, 2.0]],
    [["a", "b", "c"]],
    np.zeros((4, 2)),
    "abc",
])
def test_monitor_run_on_bad_data(servo_filter, data):
    mon = ResidualMonitor(servo_filter, thresholds=1.0, mask=0.0)
    with pytest.raises(SimulationError, match="data must be"):
        mon.run(data)


def test_absurd_sensor_reading_is_a_fault_of_that_sensor(servo_filter):
    rec = simulate(duration=8.0)
    tacho(rec)[5000:] = 1e308
    mon = ResidualMonitor(servo_filter, thresholds=[1e6, 1e6, 1e6], mask=0.0)
    res = mon.run(rec.z())
    assert set(res.decisions[5000:]) == {"f_y2"} and res.detected_at == pytest.approx(5.0)
    assert mon.step([0.0, 1e308], [0.0]).decision == "f_y2"
    assert mon.step([0.0, 20000.0], [0.0]).decision == "f_y2"     # servo.toml: |y2| <= 10000 rpm
    assert mon.step([1e300, 1e300], [0.0]).decision == "unknown"   # two sensors at once: no single culprit
    assert mon.step([0.0, 0.0], [5.0]).decision == "unknown"       # PWM outside [-1, 1]
    assert mon.step([0.0, 0.0], [0.0]).valid                      # and the state was not corrupted


def test_default_ranges_for_a_plant_without_signals_table():
    m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["2/(s + 1)"]])
    f = realize(design_structured_residuals(m), params={}, Ts=0.01)
    mon = ResidualMonitor(f, thresholds=1.0, mask=0.0)
    assert mon.step([1e200, 0.0], [0.0]).decision == "f_y1"
    assert mon.step([1e11, 0.0], [0.0]).valid                     # large but within the default 1e12


@pytest.mark.parametrize("y, u, match", [
    ("12", [0.0], r"y must be a sequence of real numbers .*got str '12'"),
    (b"12", [0.0], r"y must be .*got bytes"),
    ({1.0, 2.0}, [0.0], r"y must be .*got set"),
    (None, [0.0], r"y must be .*got NoneType None"),
    ([1.0, "2"], [0.0], r"y must be .*an element '2' \(str\)"),
    ([1.0, True], [0.0], r"y must be .*an element True \(bool\)"),
    ([1.0, 2.0], {"u": 1.0}, r"u must be .*got dict"),
    ([1.0, 2.0], [1 + 2j], r"u must be .*\(complex\)"),
    (np.zeros((2, 1)), [0.0], r"y must be .*an array of shape \(2, 1\)"),
    (1.0, [0.0], r"y and u must hold 3 values together"),
])
def test_step_reads_only_sequences_of_real_numbers(y, u, match):
    """A sample as text, bytes, a set, a mapping, None, booleans or complex numbers is refused with the culprit named,
    never read character by character or in a set's order; a wrong count says how many it needs."""
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    from fdi_symbolic.errors import SimulationError
    from fdi_symbolic.monitor import ResidualMonitor

    m = TransferMatrixModel.from_file("models/servo.toml")
    mon = ResidualMonitor(realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001),
                          thresholds=[1.0, 1.0, 1.0])
    before = list(mon.x)
    with pytest.raises(SimulationError, match=match):
        mon.step(y, u)
    assert list(mon.x) == before and mon.k == 0
    assert mon.step(np.array([0.0, 0.0]), 0.0).valid        # an array, and one number for the single input


@pytest.mark.parametrize("label", ["no fault", "No fault", "no fault ", "none", "0", "ok", "NO_FAULT"])
def test_fault_free_labels_as_tools_write_them_count_false_alarms(label):
    """A fault-free record labelled ``No fault``, ``no fault `` (a CSV reader keeps the space), ``none``, ``0`` or
    ``ok`` is read as fault-free (records.normalize_label): the same false alarms and no fault onset as ``no fault``,
    never every sample a fault."""
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    from fdi_symbolic.monitor import ResidualMonitor
    from fdi_symbolic.records import Record

    m = TransferMatrixModel.from_file("models/servo.toml")
    f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    rng = np.random.default_rng(0)
    n = 3000
    y, u = rng.normal(0, 1.0, (n, 2)), np.zeros((n, 1))
    rec = Record(np.arange(n) * 0.001, y, u, m.outputs, m.inputs, [label] * n)
    assert rec.fault_onset is None and set(rec.fault_labels) == {"no fault"}
    ref = Record(np.arange(n) * 0.001, y, u, m.outputs, m.inputs)
    mon = ResidualMonitor(f, thresholds=[0.5, 0.5, 0.5], mask=0.1)
    a, b = mon.run(rec), mon.run(ref)
    assert a.false_alarm_count == b.false_alarm_count > 0


def test_a_label_that_is_no_fault_of_the_design_is_refused():
    """A label that is neither fault-free nor faults of the design (a typo, a tool's own code) is refused by the
    monitor with the label and the design's faults named; ``f_y1+f_y2`` (a double fault) is accepted."""
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    from fdi_symbolic.errors import SimulationError
    from fdi_symbolic.monitor import ResidualMonitor
    from fdi_symbolic.records import Record

    m = TransferMatrixModel.from_file("models/servo.toml")
    mon = ResidualMonitor(realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001),
                          thresholds=[0.5, 0.5, 0.5])
    t, y, u = np.arange(100) * 0.001, np.zeros((100, 2)), np.zeros((100, 1))
    with pytest.raises(SimulationError, match=r"record label 'f_tacho' is neither 'no fault' .* nor faults of the "
                                              r"design \['f_y1', 'f_y2', 'f_u'\]"):
        mon.run(Record(t, y, u, m.outputs, m.inputs, ["no fault"] * 50 + ["f_tacho"] * 50))
    assert mon.run(Record(t, y, u, m.outputs, m.inputs, ["ok"] * 50 + ["f_y1+f_y2"] * 50)).labelled


@pytest.mark.parametrize("value", [1e101, 1e300, 1e-120])
def test_step_refuses_runtime_parameters_realize_would_refuse(value):
    """``step(..., params=)`` takes the magnitudes ``realize`` and codegen take (modelfile.PARAMETER_RANGE): 1e101
    ... 1e300 are refused with the parameter named, the state untouched."""
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    from fdi_symbolic.errors import SimulationError
    from fdi_symbolic.monitor import ResidualMonitor

    m = TransferMatrixModel.from_file("models/servo.toml")
    mon = ResidualMonitor(realize(design_structured_residuals(m, normalize="paper"), Ts=0.001),
                          thresholds=[1.0, 1.0, 1.0])
    assert mon.step([0.0, 0.0], [0.0], params=dict(m.nominal)).valid
    with pytest.raises(SimulationError, match=r"parameter 'K1' = .* is outside the supported magnitudes"):
        mon.step([0.0, 0.0], [0.0], params={**m.nominal, "K1": value})
    assert mon.k == 1
