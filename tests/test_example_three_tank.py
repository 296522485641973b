"""End to end on an engineer's own plant, models/three_tank.toml (three tanks in a row, two pumps, an unmeasured
inflow into tank 3 as a disturbance), designed with the defaults: a 1 cm level-sensor offset is detected against
the plant's own declared sensor noise (2 mm), the disturbance raises no alarm, and a campaign runs on the tanks.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from scipy.signal import lfilter

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.injection import ActuatorGain, SensorOffset
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.numerics import tustin_tf as _tustin_tf
from fdi_symbolic.thresholds import noise_thresholds

TS = 0.5


def _outputs(m, M, V):
    """Columns V (N x k) through the transfer matrix M (ny x k) at the nominal values, Tustin at TS."""
    G = M.subs({m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items()})
    Y = np.zeros((V.shape[0], G.rows))
    for i in range(G.rows):
        for j in range(G.cols):
            num, den = sp.fraction(sp.cancel(G[i, j]))
            if num != 0:
                b, a = _tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                                  np.array(sp.Poly(den, m.s).all_coeffs(), float), TS)
                Y[:, i] += lfilter(b, a, V[:, j])
    return Y


def test_default_design_detects_a_one_centimetre_level_offset():
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    assert m.nd == 1 and m.noise == {"h1": 0.002, "h2": 0.002, "h3": 0.002}
    d = design_structured_residuals(m)
    assert d.pole_note.startswith("filter poles at s = -0.0454") and d.verify()
    assert "duplicate residuals: r1 = r4, r2 = r5" in d.summary_lines()     # the sensor and pump of a tank look alike
    f = realize(d, params=m.nominal, Ts=TS)
    # 0.01 false alarms per hour: at most a 0.3 % chance (union bound) of a noise alarm in these 20 minutes;
    # at 0.1 per hour it is 3 %, and seed 0 is one of those runs
    th = noise_thresholds(f, m.noise, 0.01)
    n = 2400                                                  # 20 minutes
    t = np.arange(n) * TS
    U = np.column_stack([0.02 + 0.01 * (t > 300), np.full(n, 0.01)])
    q3 = 0.005 * (t > 150)                                    # the unmeasured inflow: decoupled
    Y = _outputs(m, m.G, U) + _outputs(m, m.Gd, q3[:, None])
    rng = np.random.default_rng(0)
    Y += 0.002 * rng.standard_normal(Y.shape)
    Y[t >= 600, 0] += 0.01                                    # the 1 cm offset of the h1 sensor
    res = ResidualMonitor(f, th, mask=100.0).run(np.column_stack([Y, U]))
    before = res.decisions[(t >= 100) & (t < 600)]
    assert set(before.astype(str)) == {"no fault"}           # disturbance step and pump step: no alarm
    after = set(res.decisions[t >= 700].astype(str))
    assert after and all("f_h1" in x.split("|") for x in after)   # seen, and never blamed on another fault alone
    R = res.residuals
    seen = np.abs(R[t >= 700]).mean(axis=0) / th
    assert seen[1] > 1.5 and seen[2] > 1.5                   # r2, r3 (which see f_h1) well above their thresholds


def test_campaign_on_the_tanks():
    """run_campaign(model=...) on the engineer's own plant: the default design, calibrated thresholds, the model's
    mask; fault-free runs raise no alarm, an h3 offset is isolated, an h1 offset gives the candidate pair and never a
    single wrong fault; the same seed gives the same table."""
    from fdi_symbolic.servo.campaign import ServoScenario, run_campaign

    m = TransferMatrixModel.from_file("models/three_tank.toml")
    t_end = 1200.0

    def inputs(t):
        return np.column_stack([0.02 + 0.01 * (t > 300), np.full(len(t), 0.01)])

    sc = [ServoScenario("no_fault"), ServoScenario("h3_1cm", (SensorOffset("h3", 0.01, 600.0),), onset_spread=60.0),
          ServoScenario("h1_1cm", (SensorOffset("h1", 0.01, 600.0),), onset_spread=60.0),
          ServoScenario("q2_gain_0.5", (ActuatorGain(0.5, 600.0, input="q2"),), onset_spread=60.0)]
    kw = dict(runs=12, duration=t_end, progress=False, model=m, inputs=inputs, evaluations=["fixed"])
    res = run_campaign(sc, **kw)
    s = res.summary.set_index("scenario")
    assert (s["errors"] == 0).all() and set(s["scheme"]) == {"structured-residuals"}
    assert s.loc["no_fault", "false_alarm_rate"] == 0.0
    assert s.loc["h3_1cm", "isolation_rate"] == 1.0 and s.loc["h3_1cm", "missed_detection_rate"] == 0.0
    assert s.loc["h1_1cm", "mean_candidates"] == 2.0 and s.loc["h1_1cm", "wrong_decision_run_rate"] == 0.0
    assert s.loc["q2_gain_0.5", "missed_detection_rate"] == 0.0
    again = run_campaign(sc, **kw)
    assert again.to_markdown() == res.to_markdown()
    with pytest.raises(SimulationError, match="needs its scenarios"):
        run_campaign(model=m, duration=t_end)
    with pytest.raises(SimulationError, match="onsets after the end"):
        run_campaign(sc, **{**kw, "duration": 500.0})
