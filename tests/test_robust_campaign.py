"""Robust evaluation of any model from its model file (fixed, fixed-robust, adaptive), model
campaigns with ``evaluations=`` on plants inside the declared box, ``fdi-symbolic compare MODEL.toml`` and the
model's units and time scale in its tables and figures.

The plant is the three-tank benchmark of ``models/three_tank.toml`` (Blanke et al., *Diagnosis and Fault-Tolerant
Control*, 2016, ch. 2): time constants of minutes, levels in m, declared +-5 % on its three conductances."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel
from fdi_symbolic.campaign import Scenario, default_input_profile, default_model_scenarios, run_model_campaign, time_unit_of
from fdi_symbolic.errors import ModelError, SimulationError
from fdi_symbolic.injection import ActuatorGain, SensorOffset
from fdi_symbolic.robust import EVALUATIONS, available_evaluations, model_monitors

ROOT = Path(__file__).resolve().parent.parent
TANKS = ROOT / "models" / "three_tank.toml"


@pytest.fixture(scope="module")
def tanks():
    m = TransferMatrixModel.from_file(TANKS)
    duration = m.options.campaign.duration
    profile = default_input_profile(m)
    return m, profile, duration, model_monitors(m, profile, duration)


def test_the_three_evaluations_come_from_the_model_file_alone(tanks):
    m, _, _, mons = tanks
    assert available_evaluations(m) == EVALUATIONS == mons.evaluations
    assert sorted(m.parameter_bounds) == ["c13", "c20", "c32"]
    # fixed-robust covers the model error over the profile's inputs: above the noise part everywhere
    assert np.all(mons.robust > mons.noise) and np.all(mons.noise > 0) and np.all(mons.fixed > 0)
    assert mons.input_range == {"q1": pytest.approx((0.04, 0.06)), "q2": pytest.approx((0.04, 0.06))}
    mon = mons.monitor("adaptive")
    assert mon.upper is mons.bound and mon.mask == m.mask == 120.0
    assert list(mons.monitor("fixed-robust").thresholds) == list(mons.robust)


def test_robust_evaluations_are_refused_without_declared_uncertainty():
    m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["2/(s + 3)"]])
    assert available_evaluations(m) == ("fixed",)
    with pytest.raises(SimulationError, match=r"evaluations \['adaptive'\] need declared parameter uncertainty"):
        model_monitors(m, mask=5.0, Ts=0.1, evaluations=["adaptive"])
    mons = model_monitors(m, mask=5.0, Ts=0.1)
    with pytest.raises(SimulationError, match="declares no parameter uncertainty"):
        mons.monitor("fixed-robust")
    with pytest.raises(SimulationError, match="evaluation must be one of"):
        mons.monitor("robust")
    with pytest.raises(SimulationError, match="unknown evaluations"):
        model_monitors(m, mask=5.0, Ts=0.1, evaluations=["fixed", "adaptiv"])
    with pytest.raises(SimulationError, match="input_range names unknown inputs"):
        m2 = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 1.0})
        m2.declare_uncertainty(parameters={"K": 0.1}, noise={"y1": 0.01, "y2": 0.01})
        model_monitors(m2, mask=5.0, Ts=0.1, input_range={"v": (0, 1)})


@pytest.mark.parametrize(("nuisance", "match"), [
    (0.0, "nuisance must be a positive number of seconds, got 0.0"),
    (True, "nuisance must be a positive number of seconds"),
    (float("nan"), "nuisance must be a positive number of seconds"),
    (1e6, r"nuisance = 1e\+06 s is 10000000 samples at Ts = 0.1 s; the windows take 1 ... 10000 samples"),
])
def test_model_monitors_checks_the_nuisance_window(nuisance, match):
    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 1.0})
    m.declare_uncertainty(parameters={"K": 0.1}, noise={"y1": 0.01, "y2": 0.01})
    with pytest.raises(SimulationError, match=match):
        model_monitors(m, mask=5.0, Ts=0.1, nuisance=nuisance)


def test_the_cusum_monitor_of_a_model_takes_nuisance_windows():
    """``model_monitors(..., nuisance=seconds)``: the cusum test's nuisance windows span that many seconds, and the
    monitor fits the bound's filtered terms (at most NUISANCE_TERMS per residual), leaving the rest in the dead zone:
    on a fault-free record inside the box nothing fires, and a step of y2 that the input's step reveals is found."""
    from fdi_symbolic.plant import simulate_model
    from fdi_symbolic.sequential import NUISANCE_TERMS

    m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 1.0})
    m.declare_uncertainty(parameters={"K": 0.2}, noise={"y1": 0.01, "y2": 0.01})
    u = lambda t: 1.0 + 2.0 * (t > 40)                 # noqa: E731
    mons = model_monitors(m, inputs=u, mask=5.0, Ts=0.05, nuisance=20.0)
    mon = mons.monitor("cusum")
    assert mon.sequential.nuisance == 400 and mon.sequential.nuisance_windows[-1] == 400
    assert all(int(k.sum()) <= NUISANCE_TERMS for k in mon._zone.fitted)
    t = np.arange(1600) * 0.05
    U = u(t)[:, None]
    box = m.substitute({"K": 1.2})
    clean = simulate_model(box, U, 0.05, (), dict(m.noise), None, 3)
    assert not mon.run(clean).flags.any()
    # K 10 % low and a y1 offset of 0.1 from 30 s: at u = 1 the two cancel, at u = 3 they are inside the dead zone
    from fdi_symbolic.injection import SensorOffset

    low = m.substitute({"K": 0.9})
    rec = simulate_model(low, U, 0.05, (SensorOffset("y1", 0.1, 30.0),), dict(m.noise), None, 4)
    res = mon.run(rec)
    assert res.detection_time is not None and 40.0 <= res.detected_at <= 45.0
    assert model_monitors(m, inputs=u, mask=5.0, Ts=0.05).monitor("cusum").run(rec).detection_time is None


def test_adaptive_campaign_inside_the_declared_box_has_no_false_alarm_and_no_wrong_decision(tanks):
    """Acceptance test: plants drawn inside the declared box (all 8 corners, then inside), the default
    input profile; the adaptive evaluation has 0 false-alarm runs and 0 runs whose decision named a wrong single
    fault for even one sample; the fixed evaluation's false alarms are reported, not hidden."""
    m, profile, duration, mons = tanks
    sizes = {s.name: s for s in default_model_scenarios(m, mons, duration)}
    scenarios = [Scenario("no_fault"), sizes["off_nominal"], sizes["offset_h3_x4"], sizes["offset_h1_x8"],
                 sizes["gain_q1_0.7"]]
    res = run_model_campaign(m, scenarios, runs=8 * len(scenarios), duration=duration, inputs=profile, progress=False,
                             thresholds=mons.fixed)
    assert res.runs["error"].eq("").all()
    s = res.summary.set_index(["evaluation", "scenario"])
    assert sorted(set(res.summary["evaluation"])) == sorted(EVALUATIONS)
    for ev in ("adaptive", "fixed-robust"):
        assert s.loc[ev]["false_alarm_run_rate"].eq(0).all(), ev
        faulty = s.loc[ev].drop(["no_fault", "off_nominal"])
        assert faulty["wrong_decision_run_rate"].eq(0).all(), ev
        assert faulty["missed_detection_rate"].eq(0).all(), ev
    assert s.loc[("adaptive", "offset_h3_x4"), "isolation_rate"] == 1.0
    # the fixed thresholds, calibrated on the nominal plant, false-alarm inside the box: in the table
    assert s.loc[("fixed", "off_nominal"), "false_alarm_run_rate"] > 0.5
    assert s.loc[("fixed", "no_fault"), "false_alarm_run_rate"] == 0.0
    # a run already alarming before the onset has no detection time: not a "0 s" that would read as the fastest
    runs = res.runs[(res.runs["evaluation"] == "fixed") & (res.runs["scenario"] == "gain_q1_0.7")]
    clean = runs[runs["false_alarms"] == 0]["detection_time"].dropna()
    got = s.loc[("fixed", "gain_q1_0.7"), "mean_detection_time"]
    assert (np.isnan(got) and clean.empty) or got == pytest.approx(clean.mean())
    # the model campaign states no sensors or cost (the servo's schemes do), and times in the model's seconds
    assert "sensors" not in res.summary and "cost" not in res.summary
    assert "mean detection time [s]" in res.winners_markdown()


def test_run_campaign_on_a_model_takes_evaluations_mask_and_its_default_duration(tanks):
    from fdi_symbolic.servo.campaign import run_campaign

    m, profile, _, mons = tanks
    res = run_campaign([Scenario("no_fault")], runs=1, model=m, evaluations=["fixed", "adaptive"], progress=False,
                       inputs=profile, thresholds=mons.fixed, mask=200.0)
    assert sorted(res.summary["evaluation"]) == ["adaptive", "fixed"]
    assert res.meta["duration"] == m.options.campaign.duration and res.meta["mask"] == 200.0


def test_default_scenarios_from_the_model():
    m = TransferMatrixModel.from_file(TANKS)
    mons = model_monitors(m, default_input_profile(m), 2400.0, evaluations=["fixed"])
    scen = default_model_scenarios(m, mons, 2400.0)
    names = [s.name for s in scen]
    assert names[:2] == ["no_fault", "off_nominal"]
    assert [n for n in names if n.startswith("offset_h1")] == ["offset_h1_x2", "offset_h1_x4", "offset_h1_x8"]
    assert names[-2:] == ["gain_q1_0.7", "gain_q2_0.7"]
    gain = scen[-1].faults[0]
    assert isinstance(gain, ActuatorGain) and gain.factor == 0.7 and gain.t0 == 1200.0 and gain.input == "q2"
    off = [s for s in scen if s.name == "offset_h1_x4"][0].faults[0]
    x2 = [s for s in scen if s.name == "offset_h1_x2"][0].faults[0]
    assert isinstance(off, SensorOffset) and off.size == pytest.approx(2 * x2.size, rel=1e-2)
    assert all(s.declared_box for s in scen[1:])


@pytest.mark.parametrize("table, match", [
    ("duration = -5", r"\[campaign\] duration = -5 must be a positive number of seconds"),
    ("runs = 0", r"\[campaign\] runs = 0 must be an integer"),
    ("offsets = []", r"\[campaign\] offsets must be a list of multiples"),
    ("offsets = [2, -1]", r"must be positive multiples"),
    ("gain = 1.5", r"\[campaign\] gain = 1.5 must be in \[0, 1\)"),
    ("step = 0.9", r"\[campaign\] step = 0.9 must be a fraction"),
    ("duration = 100\nonset = 200", r"onset = 200 s must be before the end of the 100 s run"),
    ("faults = 3", r"unknown keys \['faults'\] in \[campaign\]"),
])
def test_campaign_table_is_checked(tmp_path, table, match):
    text = TANKS.read_text().split("[campaign]")[0] + "[campaign]\n" + table + "\n"
    p = tmp_path / "tanks.toml"
    p.write_text(text)
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(p)


def test_time_unit_follows_the_model_time_scale():
    assert time_unit_of(120.0) == ("s", 1.0) and time_unit_of(0.5) == ("ms", 1e3)


def test_compare_on_the_three_tanks_writes_tables_in_seconds_and_metres(tmp_path):
    """``fdi-symbolic compare models/three_tank.toml`` (from the repository, as on a fresh clone)."""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "fdi_symbolic.cli", "compare", str(TANKS), "--runs", "13",
                           "--out", str(out), "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    md = (out / "campaign.md").read_text()
    assert "mean detection time [s]" in md and "adaptive" in md and "fixed-robust" in md
    assert "[ms]" not in md and "rpm" not in md and "tacho" not in md
    assert "| sensors |" not in md and "| cost |" not in md
    assert "times in s" in proc.stdout
    for png in ("campaign_detection_time_vs_size.png", "campaign_threshold_sweep.png"):
        assert (out / png).stat().st_size > 10_000
    runs = (out / "campaign_runs.csv").read_text()
    assert "offset_h3_x4" in runs and "gain_q2_0.7" in runs
    # every scenario in words, with its size in the sensor's unit and its onset
    assert "## The scenarios" in md and "- `gain_q1_0.7`: ActuatorGain q1: gain 0.7 from 1200 s ± 30 s" in md
    assert "offset_h3_x2`: SensorOffset h3: offset" in md and " m from 1200 s" in md
    assert "faults from 1200 s ± 30 s" in proc.stdout
    # the size figure's axis is in the sensors' metres
    from fdi_symbolic.campaign import model_labels
    m = TransferMatrixModel.from_file(TANKS)
    lab = model_labels(m, default_model_scenarios(m, model_monitors(m, evaluations=["fixed"]), 2400.0), m.mask)
    assert lab.size_label == "sensor offset [m]" and lab.time_unit == "s"


def test_compare_on_a_model_refuses_the_servo_options_and_names_a_bad_evaluation(capsys):
    from fdi_symbolic.cli import main

    assert main(["compare", str(TANKS), "--scenarios", "robust", "--runs", "1"]) == 2
    assert "--scenarios robust is an option of the servo's campaign" in capsys.readouterr().err
    assert main(["compare", str(TANKS), "--evaluations", "fixed,adaptve", "--runs", "1"]) == 2
    assert "--evaluations: 'adaptve' is not an evaluation" in capsys.readouterr().err
    assert main(["compare", str(TANKS), "--duration", "100", "--runs", "1"]) == 2
    assert "the run's 100 s (--duration) must be above the model's 120 s mask" in capsys.readouterr().err
    assert main(["compare", str(TANKS), "--duration", "1000", "--runs", "1"]) == 2
    assert "[campaign] onset 1200 s is after the end of the 1000 s run (--duration)" in capsys.readouterr().err


def test_monitor_summary_states_times_in_the_records_resolution():
    """A plant sampled every 0.5 s is told its delays in seconds, a 1 ms servo record in ms."""
    m = TransferMatrixModel.from_file(TANKS)
    mons = model_monitors(m, evaluations=["fixed"])
    from fdi_symbolic.plant import simulate_model

    t = np.arange(2400) * m.sample_time
    rec = simulate_model(m, default_input_profile(m)(t), faults=[SensorOffset("h3", 0.2, 600.0)], seed=1)
    text = mons.monitor("fixed").run(rec).summary()
    assert "detected at t = 600.5 s (0.5 s after the onset)" in text and "ms after" not in text
    assert "named from +0.5 s" in text
