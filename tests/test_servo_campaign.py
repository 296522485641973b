"""The servo's campaign (``fdi_symbolic.servo.campaign``): the paper's schemes on scenarios with a known answer,
reproducibility, pool and Dask equal to serial, robust and adaptive evaluations, scenario checks, the compare
command.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.servo import MagneticDisturbance, SensorOffset
from fdi_symbolic.servo.campaign import ServoScenario, default_scenarios, run_campaign

SMALL = [ServoScenario("no_fault"),
         ServoScenario("huge_offset", (SensorOffset("tacho", 15.0, 8.0),), onset_spread=1.0),
         ServoScenario("magnetic", (MagneticDisturbance(5.0, 8.0),), onset_spread=1.0)]


@pytest.fixture(scope="module")
def small():
    """The paper's schemes as published: the fixed evaluation (the robust ones have their own tests)."""
    return run_campaign(SMALL, runs=6, duration=14.0, progress=False, workers=1, seed=3, evaluations=("fixed",))


def _row(res, scheme, scenario):
    s = res.summary
    return s[(s.scheme == scheme) & (s.scenario == scenario)].iloc[0]


def test_no_fault_gives_no_detections(small):
    for scheme in ("hardware+model", "model-bank", "triplex-vote"):
        r = _row(small, scheme, "no_fault")
        assert r.false_alarm_rate == 0.0 and r.isolation_rate == 1.0 and r.errors == 0
        assert math.isnan(r.missed_detection_rate)


def test_huge_offset_is_always_detected(small):
    for scheme in ("hardware+model", "model-bank", "triplex-vote"):
        r = _row(small, scheme, "huge_offset")
        assert r.missed_detection_rate == 0.0 and r.mean_detection_time < 0.05
    assert _row(small, "hardware+model", "huge_offset").isolation_rate == 1.0
    assert _row(small, "triplex-vote", "huge_offset").isolation_rate == 1.0
    assert _row(small, "model-bank", "huge_offset").isolation_rate == 0.0      # outside the bank: "unknown"


def test_common_mode_field_defeats_identical_sensors(small):
    """Three identical tachos see one magnetic field alike: voting misses it; diverse sensors do not."""
    assert _row(small, "triplex-vote", "magnetic").missed_detection_rate == 1.0
    assert _row(small, "hardware+model", "magnetic").isolation_rate == 1.0


def test_sensor_counts_and_run_rows(small):
    assert dict(zip(small.summary.scheme, small.summary.sensors)) == {"hardware+model": 2, "model-bank": 1,
                                                                     "triplex-vote": 3}
    assert len(small.runs) == 3 * 2 * 3
    assert "| scheme | evaluation | scenario |" in small.to_markdown()


def test_same_seed_same_table_and_other_seed_differs(small):
    again = run_campaign(SMALL, runs=6, duration=14.0, progress=False, workers=1, seed=3, evaluations=("fixed",))
    cols = ["scheme", "scenario", "isolated", "detection_time", "false_alarms", "onset"]
    assert again.runs[cols].equals(small.runs[cols])
    other = run_campaign(SMALL[1:2], runs=2, duration=14.0, progress=False, workers=1, seed=4, evaluations=("fixed",))
    assert not np.allclose(other.runs["onset"].to_numpy(dtype=float),
                           small.runs[small.runs.scenario == "huge_offset"]["onset"].to_numpy(dtype=float)[:6])


def test_process_pool_equals_serial(small):
    pooled = run_campaign(SMALL, runs=6, duration=14.0, progress=False, workers=2, seed=3, evaluations=("fixed",))
    cols = ["scheme", "scenario", "run", "isolated", "detection_time", "false_alarms"]
    assert pooled.runs[cols].equals(small.runs[cols])


def test_dask_local_cluster_equals_local_run(small):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = run_campaign(SMALL, runs=6, duration=14.0, progress=False, seed=3, scheduler=client,
                              evaluations=("fixed",))
    cols = ["scheme", "scenario", "run", "isolated", "detection_time", "false_alarms"]
    assert remote.runs[cols].equals(small.runs[cols])
    assert remote.summary.equals(small.summary)


def test_failing_scenario_is_reported_not_dropped():
    bad = ServoScenario("bad", (SensorOffset("tacho", 5.0, 8.0), SensorOffset("tacho", 1.0, 9.0)))
    res = run_campaign([bad], runs=1, duration=13.0, progress=False, workers=1)
    assert int(res.summary["errors"].sum()) == 3 and "two SensorOffset" in res.runs["error"].iloc[0]


def test_plots(small, tmp_path):
    paths = small.plot(tmp_path)
    assert len(paths) == 2 and all(p.stat().st_size > 1000 for p in paths)


def test_default_scenarios_cover_the_list():
    names = {s.name for s in default_scenarios()}
    for key in ("no_fault", "tacho_offset_5rpm", "tacho_drift", "tacho_gain", "tacho_stuck", "encoder", "actuator",
                "magnetic", "model10", "noise2"):
        assert any(key in n for n in names), key


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(scenarios=[]), "non-empty"),
        (dict(scenarios=[ServoScenario("a"), ServoScenario("a")]), "unique"),
        (dict(schemes=("magic",)), "unknown schemes"),
        (dict(runs=0), "positive integer"),
        (dict(duration=2.0), "above the 3 s mask"),
    ],
)
def test_bad_campaign_arguments(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        run_campaign(**{"scenarios": SMALL[:1], "progress": False, **kwargs})


def test_onsets_after_the_end_are_refused_and_the_cli_says_so(capsys):
    """A 10 s run cannot see a fault that starts at 15 +- 3 s; the API refuses, the CLI leaves those
    scenarios out with a warning (or fails when none is left) and says when runs are rounded up."""
    from fdi_symbolic.cli import main

    late = ServoScenario("tacho", (SensorOffset("tacho", 5.0, 15.0),))
    with pytest.raises(SimulationError, match=r"onsets after the end of the 10 s run .*tacho \(up to 18 s\)"):
        run_campaign([late], runs=1, duration=10.0, progress=False)
    assert main(["compare", "--duration", "10", "--runs", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "every fault scenario starts after the end of the 10 s run" in err


def test_bad_scenarios():
    with pytest.raises(SimulationError, match="model_error"):
        ServoScenario("x", model_error=-0.1)
    with pytest.raises(SimulationError, match="below 0.5"):
        ServoScenario("x", model_error=0.7)


def test_campaign_reports_wrong_single_fault_decisions():
    """The paper's tacho offset: isolated correctly, but the transient names f_u for some milliseconds in every
    run: the campaign measures it instead of hiding it in the majority vote."""
    res = run_campaign([ServoScenario("tacho", (SensorOffset("tacho", 5.0, 10.0),), onset_spread=0.0)], runs=2,
                       duration=14.0, progress=False, workers=1, schemes=("hardware+model", "model-bank"),
                       evaluations=("fixed",))
    s = res.summary.set_index("scheme")
    assert s.loc["hardware+model", "isolation_rate"] == 1.0 and s.loc["hardware+model", "wrong_isolation_rate"] == 0.0
    assert s.loc["hardware+model", "wrong_decision_run_rate"] == 1.0
    assert 0.0 < s.loc["hardware+model", "mean_isolation_time"] < 0.2
    assert s.loc["model-bank", "wrong_decision_run_rate"] == 0.0 and s.loc["model-bank", "mean_candidates"] == 1.0


def test_robust_campaign_evaluations():
    """The robust campaign (``robust_scenarios``) in miniature: plants inside the declared set on the 10-50 rpm profile.
    The paper's fixed thresholds false-alarm in every run; the robust and sequential evaluations never do, and never
    name a wrong single fault."""
    from fdi_symbolic.servo.campaign import robust_scenarios

    pick = {s.name: s for s in robust_scenarios()}
    scen = [pick["robust_no_fault_noise2"], pick["robust_tacho_offset_30rpm"]]
    res = run_campaign(scen, runs=2, duration=24.0, progress=False, workers=1, schemes=("hardware+model",))
    s = res.summary.set_index(["evaluation", "scenario"])
    assert s.loc[("fixed", "robust_no_fault_noise2"), "false_alarm_run_rate"] == 1.0
    for ev in ("fixed-robust", "adaptive", "cusum"):
        assert s.loc[(ev, "robust_no_fault_noise2"), "false_alarm_run_rate"] == 0.0
        assert s.loc[(ev, "robust_tacho_offset_30rpm"), "wrong_decision_run_rate"] == 0.0
        assert s.loc[(ev, "robust_tacho_offset_30rpm"), "missed_detection_rate"] == 0.0
    assert s.loc[("adaptive", "robust_tacho_offset_30rpm"), "isolation_rate"] == 1.0
    # the 30 rpm offset drives the motor through standstill, where Coulomb friction leaves the model: r2 (blind to
    # the tacho) sees it, and the cusum monitor's 4 s nuisance windows keep that evidence: more than one fault,
    # never a wrong single one
    runs = res.runs[(res.runs["evaluation"] == "cusum") & (res.runs["scenario"] == "robust_tacho_offset_30rpm")]
    assert all(d == "f_y2" or d.startswith("more than one fault") for d in runs["isolated"])
    assert set(res.summary["evaluation"]) == {"fixed", "fixed-robust", "adaptive", "cusum"}
    assert res.to_markdown().startswith("| scheme | evaluation | scenario |")


@pytest.mark.parametrize("kwargs, match", [
    (dict(reference="fast"), "reference must be None"),
    (dict(reference=((1.0, 10.0), (0.0, 20.0))), "non-decreasing"),
    (dict(reference=float("inf")), "finite"),
    (dict(tacho_error=0.7), "tacho_error"),
])
def test_bad_scenario_references(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        ServoScenario("x", **kwargs)


def test_unknown_evaluation_refused():
    with pytest.raises(SimulationError, match="unknown evaluations"):
        run_campaign([ServoScenario("no_fault")], runs=1, progress=False, evaluations=("magic",))


def test_profile_reference_steps_and_ramps():
    from fdi_symbolic.servo.campaign import STEP_RAMP_PROFILE, _reference_function

    f = _reference_function(ServoScenario("p", reference=STEP_RAMP_PROFILE).reference)
    v = f(np.array([0.0, 5.9, 6.0, 8.0, 10.5, 12.0, 15.0, 16.0, 19.0, 29.0]))
    assert np.allclose(v, [30, 30, 10, 10, 30, 50, 50, 20, 30, 40])
    assert v.min() >= 10 and v.max() <= 50


def test_adaptive_detects_half_the_gain_loss_of_fixed_robust_after_a_low_speed_onset():
    """A PWM gain loss starting in the profile's 10 rpm phase.  Measured with 20 runs per size (README):
    the smallest loss detected in >= 95 % of runs is 0.15 adaptive, 0.4 fixed-robust.  Here 4 runs per case:
    a 0.2 loss is detected by the adaptive monitor in every run and missed by the fixed-robust one in every run."""
    from fdi_symbolic.servo import ActuatorGain
    from fdi_symbolic.servo.campaign import LOW_SPEED_ONSET, STEP_RAMP_PROFILE

    kw = dict(model_error=0.1, tacho_error=0.01, reference=STEP_RAMP_PROFILE)
    scen = [ServoScenario("gain_0.8_low", (ActuatorGain(0.8, LOW_SPEED_ONSET),), **kw)]
    res = run_campaign(scen, schemes=("hardware+model",), runs=4, progress=False, workers=2,
                       evaluations=("fixed-robust", "adaptive"))
    s = res.summary.set_index("evaluation")
    assert s.loc["adaptive", "missed_detection_rate"] == 0.0 and s.loc["fixed-robust", "missed_detection_rate"] == 1.0
    assert s.loc["adaptive", "wrong_decision_run_rate"] == 0.0 and s.loc["adaptive", "false_alarm_run_rate"] == 0.0


def test_compare_hours_gives_false_alarm_rates_with_poisson_intervals(tmp_path, capsys):
    """``compare --hours H`` runs H hours of fault-free operation; the interval is Garwood's exact
    Poisson interval (for 0 alarms in T hours: [0, 3.689 / T] at 95 %)."""
    from fdi_symbolic.campaign import false_alarm_rates
    from fdi_symbolic.cli import main

    assert main(["compare", "--hours", "0.01", "--duration", "6", "--evaluations", "fixed", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "false alarms in 12 fault-free runs of 6 s (0.0 hours" in out and "triplex-vote" in out
    res = run_campaign([ServoScenario("no_fault")], runs=4, duration=6.0, schemes=("triplex-vote",), progress=False,
                       workers=1)
    r = false_alarm_rates(res).iloc[0]
    assert r["false_alarms"] == 0 and r["ci_low"] == 0.0 and r["ci_high"] == pytest.approx(3.6889 / r["hours"], rel=1e-4)


def test_scenario_classes_and_winners(small):
    """The "which scheme wins where" table names its units and one winner per class."""
    from fdi_symbolic.servo.campaign import scenario_class

    assert [scenario_class(n) for n in ("no_fault", "tacho_offset_5rpm", "tacho_offset_5rpm_model10",
                                        "robust_encoder_offset_5rpm", "magnetic_5rpm", "actuator_gain_0.8")] == \
        ["fault-free", "tacho faults", "model error", "encoder faults", "magnetic field", "actuator faults"]
    w = small.winners()
    assert {"isolation rate [%]", "mean detection time [ms]", "false alarms [1/h]"} <= set(w.columns)
    assert (w.groupby("scenario class")["wins"].sum() == 1).all()
    assert "**" in small.winners_markdown()


@pytest.mark.parametrize("call, match", [
    (lambda: run_campaign(runs=10**12, progress=False), r"above the limit of 1000000 runs .*MAX_CAMPAIGN_RUNS"),
    (lambda: run_campaign([ServoScenario("no_fault")], runs=10, duration=3600.0, Ts=1e-4, progress=False),
     r"3600000\d samples, above the limit of 10000000 \(campaign.MAX_RUN_SAMPLES"),
    (lambda: run_campaign([ServoScenario("no_fault")], runs=100_000, duration=3600.0, progress=False),
     r"3.6e\+11 samples.*MAX_CAMPAIGN_SAMPLES"),
    (lambda: run_campaign([ServoScenario("no_fault")], model=TransferMatrixModel.from_file("models/three_tank.toml"),
                          runs=10**12, duration=1200.0, progress=False), "MAX_CAMPAIGN_RUNS"),
])
def test_campaign_sizes_are_refused_at_once(call, match):
    """Bounds checked before any task is built or run (unchecked, runs=10**12 dies of MemoryError)."""
    with pytest.raises(SimulationError, match=match):
        call()


@pytest.mark.parametrize("kwargs, match", [
    ({"duration": math.inf}, "duration"),
    ({"duration": float("nan")}, "duration"),
    ({"duration": 1e9}, "duration"),
    ({"workers": -1}, "workers"),
    ({"seed": -3}, "seed"),
    ({"Ts": 0.0}, "Ts"),
])
def test_campaign_arguments_refused_up_front(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        run_campaign([ServoScenario("no_fault")], runs=1, progress=False, **kwargs)


@pytest.mark.parametrize("faults", [("tacho offset",), (3.0,), "tacho", (None,)])
def test_scenario_with_non_fault_refused(faults):
    with pytest.raises(SimulationError, match="not a fault|sequence of fault"):
        ServoScenario("bad", faults)


def test_scenario_accepts_faults():
    assert ServoScenario("ok", (SensorOffset("tacho", 5.0, 10.0),)).truth == "f_y2"
