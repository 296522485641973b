"""Decisions from everything the design knows: the practical signature, constant faults and multiple faults."""

import numpy as np
import pytest

from fdi_symbolic import FaultSignature, TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.campaign import _correct, _single_fault
from fdi_symbolic.monitor import ResidualMonitor, summarize
from fdi_symbolic.signature import decision_sets, multiple_faults, smallest_fault_sets


def test_diagnose_multiple_faults_by_hand():
    # a: r1 r4, b: r2 r4, c: r3 r4.  (1,1,0,1) is a + b exactly; (1,1,1,1) needs all three; (1,0,1,0) fits no set
    # (every fault reaches r4)
    t = FaultSignature([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], ["a", "b", "c"])
    assert t.diagnose([1, 0, 0, 1]) == "a"
    assert t.diagnose([1, 1, 0, 1]) == "more than one fault: {a, b}"
    assert t.diagnose([1, 1, 1, 1]) == "more than one fault: {a, b, c}"
    assert t.diagnose([1, 0, 1, 0]) == "unknown"
    # paper Table 5: every residual at 1 is any two of the three faults
    t5 = FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"])
    assert t5.diagnose([1, 1, 1]) == "more than one fault: {f_y1, f_y2} or {f_y1, f_u} or {f_y2, f_u}"


def test_decision_texts_round_trip():
    d = multiple_faults([("f_wr2", "f_wg2")])
    assert d == "more than one fault: {f_wr2, f_wg2}"
    assert decision_sets(d) == [frozenset({"f_wr2", "f_wg2"})]
    assert decision_sets("f_a|f_b") == [frozenset({"f_a"}), frozenset({"f_b"})]
    assert decision_sets("no fault") == [] and decision_sets("unknown") == []
    assert smallest_fault_sets([[1, 0], [0, 1]], [1, 1], [1, 0]) == []        # b ruled out: nothing reaches r2
    assert not _single_fault(d) and _single_fault("f_wr2")
    assert _correct(d, "f_wg2+f_wr2") and not _correct("f_wg2", "f_wg2+f_wr2")
    assert not _correct("more than one fault: {f_wr2, f_wg2} or {f_wr1, f_wg2}", "f_wg2+f_wr2")
    assert _correct("f_y1", "f_y1") and not _correct(d, "f_wr2")


@pytest.fixture(scope="module")
def servo_filter():
    m = TransferMatrixModel.from_file("models/servo.toml")
    return realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)


def _decide(mon, states):
    return list(mon.set_decisions(np.array(states, dtype=np.int8), np.arange(len(states)) * mon.Ts))


def test_monitor_multiple_faults_by_hand(servo_filter):
    # a: r1 r3, b: r2 r3, c: r3.  Every residual at 1: each single fault has a residual at 1 it is blind to; of the
    # pairs only {a, b} reaches r1 and r2
    sig = FaultSignature([[1, 0, 0], [0, 1, 0], [1, 1, 1]], ["a", "b", "c"])
    mon = ResidualMonitor(servo_filter, [1.0] * 3, mask=0.0, signature=sig, response_times=np.zeros((3, 3)), hold=0.0)
    assert _decide(mon, [[1, 1, 1]]) == ["more than one fault: {a, b}"]
    assert _decide(mon, [[1, 0, 1]]) == ["a"]
    # r2 quiet rules b out: r1 and r3 at 1 with r2 quiet fit a alone
    assert _decide(mon, [[0, 0, 0], [1, 0, 1]])[-1] == "a"
    res = summarize(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)),
                    np.array(["no fault", "more than one fault: {a, b}", "more than one fault: {a, b}"], dtype=object),
                    np.ones(3, bool), 1.0, np.ones(3))
    assert res.isolated == "more than one fault: {a, b}" and res.candidates == {"a", "b"}
    assert res.isolation_time is None


def test_monitor_quiet_residual_rules_out_only_what_it_sees_in_practice(servo_filter):
    # x: r1 r2, y: r1 r3 (r2 and r3 each see one of them).  r1 at 1, r2 quiet, r3 at 1: y.  r1 at 1 and r2, r3
    # quiet: nothing fits; but where r2 cannot see x in practice, its quiet says nothing: x
    sig = FaultSignature([[1, 1], [1, 0], [0, 1]], ["x", "y"])
    opts = dict(mask=0.0, signature=sig, response_times=np.zeros((3, 2)), hold=0.0)
    mon = ResidualMonitor(servo_filter, [1.0] * 3, **opts)
    assert _decide(mon, [[1, 0, 1]]) == ["y"]
    assert _decide(mon, [[1, 0, 0]]) == ["unknown"]
    weak = ResidualMonitor(servo_filter, [1.0] * 3, practical=[[1, 1], [0, 0], [0, 1]], **opts)
    assert _decide(weak, [[1, 0, 0]]) == ["x"]
    # an entry seen only transiently by a step fault (1*) is never one a quiet residual rules out by default
    sig_t = FaultSignature([[1, 1], [1, 0], [0, 1]], ["x", "y"], persistent=[[1, 1], [0, 0], [0, 1]])
    mon_t = ResidualMonitor(servo_filter, [1.0] * 3, **{**opts, "signature": sig_t})
    assert _decide(mon_t, [[1, 0, 0]]) == ["x"]
    with pytest.raises(Exception, match="practical"):
        ResidualMonitor(servo_filter, [1.0] * 3, practical=[[1, 1], [1, 1], [1, 1]], **opts)


def test_monitor_quiet_residual_less_sensitive_than_the_fired_one_rules_nothing_out(servo_filter):
    """The paper's design (Table 5: f_y1 -> r2 r3, f_u -> r1 r2).  r2 at 1 alone: a fault f_y1 just over r2's
    threshold (size 1, as threshold over gain judges it) moves r3 by 3210 x 1 = 3210, under r3's threshold of 32097:
    r3's quiet says nothing about it, and f_y1 is the decision; r1 (threshold 0.5, gain 3210 to f_u) would see any
    f_u that fires r2 (size 1/3210), so its quiet rules f_u out.  With r3 as sensitive as r2 to f_y1 its quiet rules
    f_y1 out too: nothing fits."""
    dc, _, _ = servo_filter.design.fault_gains(servo_filter.params)
    g = float(dc[2, 0])                                 # r3 per unit f_y1 (the paper's units), also r1 per unit f_u
    assert abs(g - 3209.7) < 0.1 and dc[1, 0] == 1.0
    opts = dict(mask=0.0, response_times=np.zeros((3, 3)), hold=0.0)
    weak = ResidualMonitor(servo_filter, [0.5, 1.0, 10 * g], **opts)
    assert _decide(weak, [[0, 1, 0]]) == ["f_y1"]
    sharp = ResidualMonitor(servo_filter, [0.5, 1.0, 0.5 * g], **opts)
    assert _decide(sharp, [[0, 1, 0]]) == ["unknown"]


# -------------------------------------------------------------------------- the wind turbine
@pytest.fixture(scope="module")
def turbine(tmp_path_factory):
    """The benchmark's turbine at a steady operating point (wr 1.2 rad/s, Tg 10 kN m, beta 5 deg), its design with
    filter poles at -5 rad/s (the file's default follows the slowest plant pole, 0.00096 rad/s, too slow for a 1 s
    mask) and the fixed evaluation calibrated on that run."""
    from fdi_symbolic.robust import model_monitors

    path = tmp_path_factory.mktemp("wt") / "wind_turbine.toml"
    text = open("tests/data/wind_turbine_deviations.toml").read()
    path.write_text(text.replace("[runtime]", "[design]\npoles = -5.0\n\n[runtime]"))
    m = TransferMatrixModel.from_file(str(path))
    n = 3000
    U = np.column_stack([np.full(n, 10000.0), np.full(n, 5.0)])
    D = np.full((n, 1), 1.0465e6)                       # the aerodynamic torque that holds wr at 1.2 rad/s
    mons = model_monitors(m, evaluations=["fixed"], inputs=U, disturbances=D, duration=30.0)
    return m, mons, U, D


def _run(turbine, faults):
    from fdi_symbolic.plant import simulate_model

    m, mons, U, D = turbine
    rec = simulate_model(m, U, faults=faults, disturbances=D, seed=1, start="steady")
    return mons.monitor("fixed").run(rec)


@pytest.mark.filterwarnings("ignore")
def test_turbine_converter_offset_is_the_practical_set(turbine):
    from fdi_symbolic.injection import ActuatorOffset

    # r5 sees f_Tg_ref and r8 sees f_Tg only transiently (1*): a constant offset leaves both quiet, and the quiet
    # rules neither out; every other residual sees both
    res = _run(turbine, [ActuatorOffset(2000.0, 10.0, input="Tg_ref")])
    assert res.detection_time is not None and res.detection_time <= 0.03       # 3 samples, the benchmark's requirement
    assert res.isolated == "f_Tg|f_Tg_ref" and res.candidates == {"f_Tg", "f_Tg_ref"}


@pytest.mark.filterwarnings("ignore")
def test_turbine_double_gain_fault_is_never_one_fault(turbine):
    from fdi_symbolic.injection import SensorGain

    single = _run(turbine, [SensorGain("wr2", 1.1, 10.0)])
    assert single.isolated == "f_wr2"
    # rotor-speed sensor 2 x1.1 with generator-speed sensor 2 x0.9: r2 (blind to f_wr2) and r4 (blind to f_wg2) both
    # fire, so no single fault fits; r1 and r3 stay quiet (the two errors cancel in them at steady state), so no set
    # of faults without cancellation fits either: the verdict names no fault
    res = _run(turbine, [SensorGain("wr2", 1.1, 10.0), SensorGain("wg2", 0.9, 10.0)])
    assert res.detection_time is not None and res.detection_time <= 0.1
    assert not _single_fault(res.isolated)
    assert "f_wr2" not in res.isolated.split("|") and "f_wg2" not in res.isolated.split("|")


@pytest.mark.filterwarnings("ignore")
def test_cli_turbine_in_a_pipe_is_never_cut(capsys):
    """``fdi-symbolic design tests/data/wind_turbine_deviations.toml | cat``: 7 outputs, 9 faults; the signature table
    prints every fault name whole, with the constant-fault and the practical verdicts; ``--json`` carries both."""
    import json

    from fdi_symbolic.cli import main

    assert main(["design", "tests/data/wind_turbine_deviations.toml"]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if "no fault" in line and "f_beta_ref" in line)
    assert all(f in header for f in ("f_wr1", "f_wr2", "f_wg1", "f_wg2", "f_Tg_ref", "f_beta_ref")) and "…" not in out
    assert ("isolability: strong (min distance 2); for constant faults none (min distance 0: f_Tg seen only "
            "transiently by r8; f_Tg_ref seen only transiently by r5)") in out
    # the default design (poles for the 1 s mask, one residual set per independent part): r8 sees f_Tg only for a
    # converter fault as large as the torque range, so the practical verdict is weak
    assert "structurally strong (min distance 2); for constant faults none" in out and "practically weak" in out
    assert main(["design", "tests/data/wind_turbine_deviations.toml", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["signature"]["isolability"] == "strong" and data["signature"]["isolability_constant"] == "none"
    assert data["practical"]["isolability"] == "weak"
    assert {(w["residual"], w["fault"]) for w in data["practical"]["weak"]} == {("r8", "f_Tg")}
