"""The paper's experiment 1 (``fdi_symbolic.servo.experiments``): paper-size faults detected and isolated within
the stated times, Table 5's pattern, the evaluations on a plant 10 % off the model.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fdi_symbolic.errors import SimulationError
from fdi_symbolic.servo import ActuatorGain, MagneticDisturbance, SensorDropout, SensorGain, SensorOffset, ServoParams
from fdi_symbolic.servo.experiments import experiment1


# detection-time bounds stated for the paper-size faults (documented in the README)
@pytest.mark.parametrize(
    "fault, expected, within",
    [
        (SensorOffset("tacho", 5.0, 15.0), "f_y2", 0.05),       # the paper's fault
        (SensorOffset("encoder", 5.0, 15.0), "f_y1", 0.05),
        (ActuatorGain(0.8, 15.0), "f_u", 0.5),
        (SensorGain("tacho", 1.25, 15.0), "f_y2", 0.05),         # moves the speed by 25 %
        (SensorDropout("encoder", 15.0), "f_y1", 0.05),
        (MagneticDisturbance(5.0, 15.0), "f_y2", 0.05),
    ],
)
def test_faults_are_detected_and_isolated(fault, expected, within):
    res = experiment1([fault], duration=25.0, seed=7)
    assert res.isolated == expected
    assert res.false_alarm_count == 0
    assert res.detection_time is not None and 0 <= res.detection_time <= within


def test_tacho_fault_pattern_matches_table5():
    """r1 and r3 fire, r2 stays silent (Fig. 8), for as long as the fault lasts."""
    res = experiment1([SensorOffset("tacho", 5.0, 15.0)], duration=30.0, seed=0)
    after = res.t >= 16.0
    assert np.all(res.flags[after][:, 0] == 1) and np.all(res.flags[after][:, 2] == 1)
    assert np.mean(res.flags[after][:, 1]) < 0.01
    assert np.all(res.flags[res.t < 3.0] == 0)                   # the 3 s mask


def _moving_reference(t):
    t = np.asarray(t)
    return 20.0 + 20.0 * (t > 10) - 10.0 * (t > 20)


@pytest.fixture(scope="module")
def off_plant():
    p = ServoParams()
    return dataclasses.replace(p, J=p.J * 1.1, b=p.b * 0.9, k=p.k * 1.08)


def test_experiment1_evaluations_on_a_plant_ten_percent_off(off_plant):
    """Setpoint steps 20 -> 40 -> 30 rpm on a rig 10 % off its model: the paper's fixed thresholds false-alarm,
    the robust ones do not, and the robust monitors isolate a tacho fault without naming another fault.

    From t = 20 s the reference is 30 rpm and the tacho reads 30 rpm too much: the loop stalls the motor, and at
    standstill Coulomb friction holds it (stiction), which no linear model with a constant friction offset
    describes.  The adaptive monitor, whose bound is tight, then finds the data consistent with no single fault
    and says so ("unknown", or the sets of several faults that would fit) rather than a name; the fixed-robust
    thresholds are loose enough to keep "f_y2"."""
    from fdi_symbolic.servo.experiments import experiment1
    from fdi_symbolic.signature import MULTIPLE_FAULTS, decision_sets

    fixed = experiment1(duration=30.0, plant=off_plant, reference=_moving_reference)
    assert fixed.false_alarm_count > 0
    for ev in ("fixed-robust", "adaptive"):
        free = experiment1(duration=30.0, plant=off_plant, reference=_moving_reference, evaluation=ev)
        assert free.false_alarm_count == 0 and free.isolated == "no fault"
        res = experiment1([SensorOffset("tacho", 30.0, 15.0)], duration=30.0, plant=off_plant,
                          reference=_moving_reference, evaluation=ev)
        moving = (res.t >= 15.5) & (res.t < 20.0)
        assert set(res.decisions[moving].astype(str)) == {"f_y2"} and res.detection_time < 0.05
        assert not (set(res.decisions[res.t >= 15.0].astype(str)) & {"f_y1", "f_u"})
        if ev == "fixed-robust":
            assert res.isolated == "f_y2" and res.candidates == frozenset({"f_y2"})
        else:
            # no single fault fits the stalled motor: "unknown", or the smallest sets that would fit it (a pattern of
            # several faults), never a wrong single name
            assert res.isolated in ("f_y2", "unknown") or (res.isolated.startswith(MULTIPLE_FAULTS)
                                                           and any("f_y2" in c for c in decision_sets(res.isolated)))
        assert res.extra["evaluation"] == ev


@pytest.mark.parametrize("kwargs, match", [
    (dict(evaluation="robust"), "evaluation must be one of"),
    (dict(plant="heavy"), "plant must be a ServoParams"),
    (dict(evaluation="adaptive", debounce=(2, 3)), "debounce applies"),
])
def test_experiment1_bad_evaluation_arguments(kwargs, match):
    from fdi_symbolic.servo.experiments import experiment1

    with pytest.raises(SimulationError, match=match):
        experiment1(duration=4.0, **kwargs)
