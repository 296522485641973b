"""The comparison campaign: metrics on cases with a known answer, reproducibility, Dask equals local."""

import contextlib
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.evaluate import Scenario, default_scenarios, run_campaign
from fdi_symbolic.servo import MagneticDisturbance, SensorOffset

SMALL = [Scenario("no_fault"), Scenario("huge_offset", (SensorOffset("tacho", 15.0, 8.0),), onset_spread=1.0),
         Scenario("magnetic", (MagneticDisturbance(5.0, 8.0),), onset_spread=1.0)]


@pytest.fixture(scope="module")
def small():
    """The paper's schemes as they were: the fixed evaluation (the robust ones have their own tests)."""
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
    bad = Scenario("bad", (SensorOffset("tacho", 5.0, 8.0), SensorOffset("tacho", 1.0, 9.0)))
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
        (dict(scenarios=[Scenario("a"), Scenario("a")]), "unique"),
        (dict(schemes=("magic",)), "unknown schemes"),
        (dict(runs=0), "positive integer"),
        (dict(duration=2.0), "above the 3 s mask"),
    ],
)
def test_bad_campaign_arguments(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        run_campaign(**{"scenarios": SMALL[:1], "progress": False, **kwargs})


def test_onsets_after_the_end_are_refused_and_the_cli_says_so(capsys):
    """Issue 13 point 5: a 10 s run cannot see a fault that starts at 15 +- 3 s; the API refuses, the CLI leaves those
    scenarios out with a warning (or fails when none is left) and says when runs are rounded up."""
    from fdi_symbolic.cli import main

    late = Scenario("tacho", (SensorOffset("tacho", 5.0, 15.0),))
    with pytest.raises(SimulationError, match=r"onsets after the end of the 10 s run .*tacho \(up to 18 s\)"):
        run_campaign([late], runs=1, duration=10.0, progress=False)
    assert main(["compare", "--duration", "10", "--runs", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "every fault scenario starts after the end of the 10 s run" in err


def test_progress_without_a_terminal_writes_lines_not_frames(capsys):
    """Issue 13 point 5: in a log file (stderr not a terminal) progress is a plain line per tenth, no carriage
    returns."""
    run_campaign([Scenario("no_fault")], runs=3, duration=4.0, schemes=("triplex-vote",), workers=1)
    err = capsys.readouterr().err
    assert "\r" not in err and "campaign runs: 3/3" in err.splitlines()


def test_bad_scenarios():
    with pytest.raises(SimulationError, match="model_error"):
        Scenario("x", model_error=-0.1)
    with pytest.raises(SimulationError, match="below 0.5"):
        Scenario("x", model_error=0.7)


def test_campaign_reports_wrong_single_fault_decisions():
    """The paper's tacho offset: isolated correctly, but the transient names f_u for some milliseconds in every
    run (issue 10): the campaign measures it instead of hiding it in the majority vote."""
    res = run_campaign([Scenario("tacho", (SensorOffset("tacho", 5.0, 10.0),), onset_spread=0.0)], runs=2,
                       duration=14.0, progress=False, workers=1, schemes=("hardware+model", "model-bank"),
                       evaluations=("fixed",))
    s = res.summary.set_index("scheme")
    assert s.loc["hardware+model", "isolation_rate"] == 1.0 and s.loc["hardware+model", "wrong_isolation_rate"] == 0.0
    assert s.loc["hardware+model", "wrong_decision_run_rate"] == 1.0
    assert 0.0 < s.loc["hardware+model", "mean_isolation_time"] < 0.2
    assert s.loc["model-bank", "wrong_decision_run_rate"] == 0.0 and s.loc["model-bank", "mean_candidates"] == 1.0


def test_robust_campaign_evaluations():
    """Issue 10's campaign in miniature: plants inside the declared set on the 10-50 rpm profile. The paper's
    fixed thresholds false-alarm in every run; the robust evaluations never do, and never name a wrong fault."""
    from fdi_symbolic.evaluate import robust_scenarios

    pick = {s.name: s for s in robust_scenarios()}
    scen = [pick["robust_no_fault_noise2"], pick["robust_tacho_offset_30rpm"]]
    res = run_campaign(scen, runs=2, duration=24.0, progress=False, workers=1, schemes=("hardware+model",))
    s = res.summary.set_index(["evaluation", "scenario"])
    assert s.loc[("fixed", "robust_no_fault_noise2"), "false_alarm_run_rate"] == 1.0
    for ev in ("fixed-robust", "adaptive"):
        assert s.loc[(ev, "robust_no_fault_noise2"), "false_alarm_run_rate"] == 0.0
        assert s.loc[(ev, "robust_tacho_offset_30rpm"), "wrong_decision_run_rate"] == 0.0
        assert s.loc[(ev, "robust_tacho_offset_30rpm"), "missed_detection_rate"] == 0.0
    assert s.loc[("adaptive", "robust_tacho_offset_30rpm"), "isolation_rate"] == 1.0
    assert set(res.summary["evaluation"]) == {"fixed", "fixed-robust", "adaptive"}
    assert res.to_markdown().startswith("| scheme | evaluation | scenario |")


@pytest.mark.parametrize("kwargs, match", [
    (dict(reference="fast"), "reference must be None"),
    (dict(reference=((1.0, 10.0), (0.0, 20.0))), "non-decreasing"),
    (dict(reference=float("inf")), "finite"),
    (dict(tacho_error=0.7), "tacho_error"),
])
def test_bad_scenario_references(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        Scenario("x", **kwargs)


def test_unknown_evaluation_refused():
    with pytest.raises(SimulationError, match="unknown evaluations"):
        run_campaign([Scenario("no_fault")], runs=1, progress=False, evaluations=("magic",))


def test_profile_reference_steps_and_ramps():
    from fdi_symbolic.evaluate import STEP_RAMP_PROFILE, _reference_function

    f = _reference_function(Scenario("p", reference=STEP_RAMP_PROFILE).reference)
    v = f(np.array([0.0, 5.9, 6.0, 8.0, 10.5, 12.0, 15.0, 16.0, 19.0, 29.0]))
    assert np.allclose(v, [30, 30, 10, 10, 30, 50, 50, 20, 30, 40])
    assert v.min() >= 10 and v.max() <= 50


def test_adaptive_detects_half_the_gain_loss_of_fixed_robust_after_a_low_speed_onset():
    """Issue 10: a PWM gain loss starting in the profile's 10 rpm phase.  Measured with 20 runs per size (README):
    the smallest loss detected in >= 95 % of runs is 0.15 adaptive, 0.4 fixed-robust.  Here 4 runs per case:
    a 0.2 loss is detected by the adaptive monitor in every run and missed by the fixed-robust one in every run."""
    from fdi_symbolic.evaluate import LOW_SPEED_ONSET, STEP_RAMP_PROFILE, Scenario
    from fdi_symbolic.servo import ActuatorGain

    kw = dict(model_error=0.1, tacho_error=0.01, reference=STEP_RAMP_PROFILE)
    scen = [Scenario("gain_0.8_low", (ActuatorGain(0.8, LOW_SPEED_ONSET),), **kw)]
    res = run_campaign(scen, schemes=("hardware+model",), runs=4, progress=False, workers=2,
                       evaluations=("fixed-robust", "adaptive"))
    s = res.summary.set_index("evaluation")
    assert s.loc["adaptive", "missed_detection_rate"] == 0.0 and s.loc["fixed-robust", "missed_detection_rate"] == 1.0
    assert s.loc["adaptive", "wrong_decision_run_rate"] == 0.0 and s.loc["adaptive", "false_alarm_run_rate"] == 0.0


def test_compare_hours_gives_false_alarm_rates_with_poisson_intervals(tmp_path, capsys):
    """Issue 13 point 3: ``compare --hours H`` runs H hours of fault-free operation; the interval is Garwood's exact
    Poisson interval (for 0 alarms in T hours: [0, 3.689 / T] at 95 %)."""
    from fdi_symbolic.cli import main
    from fdi_symbolic.evaluate import false_alarm_rates

    assert main(["compare", "--hours", "0.01", "--duration", "6", "--evaluations", "fixed", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "false alarms in 12 fault-free runs of 6 s (0.0 hours" in out and "triplex-vote" in out
    res = run_campaign([Scenario("no_fault")], runs=4, duration=6.0, schemes=("triplex-vote",), progress=False,
                       workers=1)
    r = false_alarm_rates(res).iloc[0]
    assert r["false_alarms"] == 0 and r["ci_low"] == 0.0 and r["ci_high"] == pytest.approx(3.6889 / r["hours"], rel=1e-4)


def test_scenario_classes_and_winners(small):
    """Issue 13 point 4: the "which scheme wins where" table names its units and one winner per class."""
    from fdi_symbolic.evaluate import scenario_class

    assert [scenario_class(n) for n in ("no_fault", "tacho_offset_5rpm", "tacho_offset_5rpm_model10",
                                        "robust_encoder_offset_5rpm", "magnetic_5rpm", "actuator_gain_0.8")] == \
        ["fault-free", "tacho faults", "model error", "encoder faults", "magnetic field", "actuator faults"]
    w = small.winners()
    assert {"isolation rate [%]", "mean detection time [ms]", "false alarms [1/h]"} <= set(w.columns)
    assert (w.groupby("scenario class")["wins"].sum() == 1).all()
    assert "**" in small.winners_markdown()


_ORPHAN_SCRIPT = """
from fdi_symbolic.evaluate import Scenario, run_campaign
run_campaign([Scenario("no_fault")], runs=2000, duration=10.0, schemes=("hardware+model",), evaluations=("fixed",),
             progress=False, workers=2)
"""


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    stat = fh.read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_campaign_workers_end_when_the_parent_is_killed():
    """Issue 20 item 7: SIGKILL of the parent (no handler can run) ends its pool workers within a few seconds."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", _ORPHAN_SCRIPT], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            mine = open(f"/proc/{proc.pid}/cmdline", "rb").read()
            workers = [c for c in _children(proc.pid) if _cmdline(c) == mine]
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        assert len(workers) >= 2, "the campaign never started its workers"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)], "campaign workers outlived their parent"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:
            with contextlib.suppress(OSError):
                if _alive(w):
                    os.kill(w, signal.SIGKILL)


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read()
    except OSError:
        return b""


@pytest.mark.parametrize("call, match", [
    (lambda: run_campaign(runs=10**12, progress=False), r"above the limit of 1000000 runs .*MAX_CAMPAIGN_RUNS"),
    (lambda: run_campaign([Scenario("no_fault")], runs=10, duration=3600.0, Ts=1e-4, progress=False),
     r"3600000\d samples, above the limit of 10000000 \(evaluate.MAX_RUN_SAMPLES"),
    (lambda: run_campaign([Scenario("no_fault")], runs=100_000, duration=3600.0, progress=False),
     r"3.6e\+11 samples.*MAX_CAMPAIGN_SAMPLES"),
    (lambda: run_campaign([Scenario("no_fault")], model=TransferMatrixModel.from_file("models/three_tank.toml"),
                          runs=10**12, duration=1200.0, progress=False), "MAX_CAMPAIGN_RUNS"),
])
def test_campaign_sizes_are_refused_at_once(call, match):
    """Issue 20 item 9: bounds checked before any task is built or run (runs=10**12 used to die of MemoryError)."""
    with pytest.raises(SimulationError, match=match):
        call()


def _double(x: int) -> int:
    return 2 * x


def test_campaign_tasks_go_to_the_pool_in_bounded_batches():
    """Issue 20 item 9: the pool takes tasks as earlier ones finish, a few per worker ahead, never all up front."""
    from fdi_symbolic.evaluate import _IN_FLIGHT_PER_WORKER, _pool_map

    pulled = []

    def items():
        for k in range(1000):
            pulled.append(k)
            yield k

    results = _pool_map(_double, items(), 2)
    first = next(results)
    assert first == (0, 0) and len(pulled) <= _IN_FLIGHT_PER_WORKER * 2 + 1
    assert [out for _, out in results] == [2 * k for k in range(1, 1000)]


def test_campaign_workers_are_capped_by_cores_and_memory(monkeypatch):
    """Issue 20 item 9: --workers 1024 is lowered to the cores, and to what the available memory holds, with a note;
    run_campaign warns when it lowers an explicit request."""
    import fdi_symbolic.campaign as ev
    from fdi_symbolic.errors import CampaignWarning

    monkeypatch.setattr(ev, "_cores", lambda: 4)
    monkeypatch.setattr(ev, "_available_memory", lambda: 64 << 30)
    assert ev.campaign_workers(1024, 30_000) == (4, "workers = 1024 lowered to 4 (4 cores)")
    assert ev.campaign_workers(None, 30_000) == (4, "")
    monkeypatch.setattr(ev, "_available_memory", lambda: 1 << 30)       # 0.8 GiB / (64 MiB + 400 B x 1e6) = 1
    n, note = ev.campaign_workers(3, 1_000_000)
    assert n == 1 and "1.0 GiB of available memory at about 445 MiB per worker" in note
    monkeypatch.setattr(ev, "_cores", lambda: 1)
    with pytest.warns(CampaignWarning, match="workers = 2 lowered to 1"):
        run_campaign([Scenario("no_fault")], runs=1, duration=4.0, schemes=("triplex-vote",), progress=False,
                     workers=2)


def _figure_texts(monkeypatch):
    """Record every title and axis label of the figures a campaign saves (the PNG files hold no text)."""
    import fdi_symbolic.campaign as campaign

    texts, save = [], campaign.save_figure

    def recording(fig, path, *args):
        texts.append(fig._suptitle.get_text() if fig._suptitle else "")
        texts.extend(t for ax in fig.axes for t in (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()))
        return save(fig, path, *args)

    monkeypatch.setattr(campaign, "save_figure", recording)
    return texts


def test_model_campaign_tables_and_figures_are_in_the_models_units(tmp_path, monkeypatch):
    """Issue 21 (H3): a campaign on models/three_tank.toml writes tables and figures in the model's units (seconds,
    metres), with none of the servo's ms, rpm or tacho; the servo's campaign keeps its own labels."""
    import re

    from fdi_symbolic.campaign import Scenario as ModelScenario
    from fdi_symbolic.campaign import run_model_campaign
    from fdi_symbolic.injection import SensorOffset as Offset

    m = TransferMatrixModel.from_file("models/three_tank.toml")
    sc = [ModelScenario("no_fault"), *(ModelScenario(f"h3_{k}cm", (Offset("h3", k / 100, 600.0),), onset_spread=60.0)
                                       for k in (1, 2))]
    res = run_model_campaign(m, sc, runs=3, duration=1200.0, progress=False)
    texts = _figure_texts(monkeypatch)
    assert len(res.plot(tmp_path)) == 2
    res.to_csv(tmp_path / "summary.csv")
    written = [res.to_markdown(), res.winners_markdown(), (tmp_path / "summary.csv").read_text().splitlines()[0]]
    servo_words = re.compile(r"\bms\b|rpm|tacho|encoder", re.IGNORECASE)
    assert texts and not [t for t in texts + written if servo_words.search(t)]
    assert "mean detection time [s]" in res.winners_markdown()
    assert "fault size [m]" in texts and "time after the fault onset [s] (log above 1 s)" in texts
    assert res.winners().set_index("scenario class").loc["h3_2cm", "mean detection time [s]"] < 60.0
    servo_texts = _figure_texts(monkeypatch)
    small_res = run_campaign([Scenario("no_fault"), Scenario("tacho_offset_10rpm", (SensorOffset("tacho", 10.0, 8.0),),
                                                             onset_spread=1.0)],
                             runs=2, duration=12.0, schemes=("triplex-vote",), progress=False, workers=1)
    small_res.plot(tmp_path / "servo")
    assert "tacho offset [rpm]" in servo_texts and "time after the fault onset [ms] (log above 1 ms)" in servo_texts
    assert "mean detection time [ms]" in small_res.winners_markdown()


def test_campaign_module_names_no_servo():
    """Issue 21 (H3): the generic campaign module names no servo, rpm, encoder or tachogenerator (code, strings and
    docstrings) and imports nothing of the servo's; the servo's campaign builds on it."""
    import ast
    import re
    from pathlib import Path

    import fdi_symbolic.campaign as campaign

    src = Path(campaign.__file__).read_text()
    assert not re.findall(r"servo|rpm|tacho|encoder", src, re.IGNORECASE)
    imported = {n.module for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom) and n.module}
    assert not {m for m in imported if "servo" in m or "experiments" in m or "modelbank" in m}


@pytest.mark.parametrize("name, home", [
    ("run_campaign", "servo.campaign"), ("Scenario", "servo.campaign"), ("default_scenarios", "servo.campaign"),
    ("MAX_DURATION", "servo.campaign"), ("run_model_campaign", "campaign"), ("CampaignResult", "campaign"),
    ("campaign_workers", "campaign"), ("_pool_map", "campaign"), ("MAX_RUN_SAMPLES", "campaign"),
])
def test_evaluate_forwards_old_names_to_their_new_home(name, home):
    """Issue 21 (H3): fdi_symbolic.evaluate is a forwarding module: old names are the new homes' objects; an unknown
    name fails with one line saying where the names went."""
    import importlib

    import fdi_symbolic.evaluate as ev

    assert getattr(ev, name) is getattr(importlib.import_module(f"fdi_symbolic.{home}"), name)
    with pytest.raises(AttributeError, match=r"^fdi_symbolic.evaluate.nothing does not exist; .* moved to "):
        _ = ev.nothing
