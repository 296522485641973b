"""The sequential evaluation: two-sided CUSUM tests on whitened residuals, their stated false-alarm rate,
their dead zone from the model-error bound, and the monitor's ``"cusum"`` evaluation online and offline."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.codegen import CompiledFilter
from fdi_symbolic.errors import SimulationError
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.sequential import CusumTest, WhitenedBound, cusum_arl, cusum_threshold

ROOT = Path(__file__).resolve().parent.parent
SERVO = ROOT / "models" / "servo_physical.toml"

# D. C. Montgomery, Introduction to Statistical Quality Control, 6th ed., Wiley 2009, Table 9.3: ARL of the
# tabular (two-sided) CUSUM with k = 1/2, for shifts of the mean in standard deviations
MONTGOMERY = {
    4.0: [168, 74.2, 26.6, 13.3, 8.38, 4.75, 3.34, 2.62, 2.19, 1.71],
    5.0: [465, 139, 38.0, 17.0, 10.4, 5.75, 4.01, 3.11, 2.57, 2.01],
}
SHIFTS = [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0]


@pytest.mark.parametrize("h", sorted(MONTGOMERY))
@pytest.mark.parametrize("j", range(len(SHIFTS)))
def test_arl_matches_montgomerys_table(h, j):
    assert cusum_arl(0.5, h, mu=SHIFTS[j]) == pytest.approx(MONTGOMERY[h][j], rel=5e-3)


def test_threshold_inverts_the_arl():
    for arl0, k in ((465.0, 0.5), (1e5, 0.25), (3.6e7, 0.5)):
        h = cusum_threshold(arl0, k)
        assert cusum_arl(k, h) == pytest.approx(arl0, rel=1e-6)


def test_arl_by_simulation():
    """The Markov chain against a Monte-Carlo estimate of the same two-sided test on white Gaussian noise (600
    runs of the zero-state test: the mean run length within 4 of its standard errors)."""
    k, h = 0.5, 3.0
    rng = np.random.default_rng(7)
    lengths = []
    for _ in range(600):
        p = m = 0.0
        n = 0
        while True:
            n += 1
            x = rng.normal()
            p, m = max(0.0, p + x - k), max(0.0, m - x - k)
            if p >= h or m >= h:
                break
        lengths.append(n)
    lengths = np.array(lengths)
    assert abs(lengths.mean() - cusum_arl(k, h)) <= 4 * lengths.std() / np.sqrt(len(lengths))


def _servo():
    m = TransferMatrixModel.from_file(SERVO)
    d = design_structured_residuals(m, normalize="paper")
    return m, d, realize(d, params=m.nominal, Ts=1e-3)


def _noise_record(m, f, n, seed):
    rng = np.random.default_rng(seed)
    Z = np.zeros((n, f.nz))
    for i, name in enumerate(f.inputs):
        if name in m.noise:
            Z[:, i] = rng.normal(0.0, m.noise[name], n)
    return Z


@pytest.mark.parametrize("name", ["servo_physical", "servo"])
def test_whitening_gives_unit_spectrum_on_a_low_pass_residual(name):
    """The servos' r3 (the paper's sensor comparison) filters both sensors through first-order lags: its noise is
    strongly coloured (lag-1 correlation near 1), and its Tustin filters have their zero at z = -1, where the exact
    whitening filter would have its pole.  Whitened against the noise plus WHITE_FLOOR of white noise, the spectrum
    is 1 but for a band at the Nyquist frequency, and nowhere above 1: the variance is at most 1, the long-run
    variance (what the sums a CUSUM makes see) is 1 within a few percent, the first lags are correlated by at most
    a few percent (the band), and beyond 40 samples nothing is.  Checked on simulated
    noise through the compiled filter, not through the whitening's own model."""
    m = TransferMatrixModel.from_file(ROOT / "models" / f"{name}.toml")
    d = design_structured_residuals(m, normalize="paper")
    f = realize(d, params=m.nominal, Ts=1e-3)
    noise = dict(m.noise) or {"y1": 0.5, "y2": 0.5}
    m.noise.update(noise)
    T = CusumTest(f, noise, hours=10.0)
    cf = CompiledFilter.shared(f)
    cf.reset()
    R = cf.run(_noise_record(m, f, 200_000, 3), None)
    raw = R[5000:, 2]
    assert np.corrcoef(raw[1:], raw[:-1])[0, 1] > 0.9
    W = T.whiten(R)[5000:]
    for i in range(3):
        w = W[:, i]
        assert w.var() <= 1.02
        blocks = w[: len(w) // 200 * 200].reshape(-1, 200).mean(axis=1)
        assert 0.85 <= blocks.var() * 200 <= 1.08
        for lag in (1, 2, 5):
            assert abs(np.corrcoef(w[lag:], w[:-lag])[0, 1]) < 0.07
        for lag in (40, 100):
            assert abs(np.corrcoef(w[lag:], w[:-lag])[0, 1]) < 0.02


@pytest.mark.parametrize("name", ["servo_physical", "servo"])
def test_the_stated_rate_holds_on_simulated_noise(name):
    """A test set for a mean time between false alarms of 2 s per residual (2000 samples) on the servo's filters:
    the alarms counted on 600 s of simulated sensor noise (restarting the statistic after each alarm) fall inside
    the 99.9 % Poisson interval of the stated 300 per residual."""
    from scipy.stats import poisson

    m = TransferMatrixModel.from_file(ROOT / "models" / f"{name}.toml")
    f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)
    m.noise.update(dict(m.noise) or {"y1": 0.5, "y2": 0.5})
    T = CusumTest(f, m.noise, hours=2.0 / 3600.0)
    cf = CompiledFilter.shared(f)
    cf.reset()
    W = T.whiten(cf.run(_noise_record(m, f, 600_000, 11), None))[5000:]
    lo, hi = poisson.ppf(0.0005, 295), poisson.ppf(0.9995, 295)
    for i in range(3):
        p = q = 0.0
        alarms = 0
        k, h = T.k[i], T.h[i]
        for x in W[:, i]:
            p, q = max(0.0, p + x - k), max(0.0, q - x - k)
            if p >= h or q >= h:
                alarms += 1
                p = q = 0.0
        assert lo <= alarms <= hi, (i, alarms)


def test_the_dead_zone_of_the_whitened_bound_covers_the_model_error():
    """On a plant at a vertex of the declared box (J, b, k 10 % off, tacho 1 % off) driven by steps and without
    noise, the whitened residuals stay inside the whitened dead zone at every sample after the mask: the increments
    of both statistics are then at most -k, so the plant alone can never drive them."""
    import sympy as sp
    from scipy.signal import cont2discrete, lfilter

    from fdi_symbolic.modelerror import ModelErrorBound

    m, d, f = _servo()
    b = ModelErrorBound(d, 1e-3, plant="tustin")
    T = CusumTest(f, m.noise, hours=10.0)
    zone = WhitenedBound(T, b)
    n = 20_000
    t = np.arange(n) * 1e-3
    U = (0.01 + 0.01 * (t > 5) - 0.005 * (t > 12))[:, None]
    off = {p: v * f for p, v, f in (("J", m.nominal["J"], 1.1), ("b", m.nominal["b"], 0.9),
                                   ("k", m.nominal["k"], 1.1), ("gt", m.nominal["gt"], 1.01))}
    # the plant as the bound's assumption states it: Tustin-discretized, at the vertex
    vals = {m.parameter(p): sp.Rational(repr(v)) for p, v in {**m.nominal, **off}.items()}
    Y = np.zeros((n, m.ny))
    for l in range(m.ny):
        num, den = sp.fraction(sp.cancel(m.G[l, 0].subs(vals)))
        bz, az = cont2discrete(([float(c) for c in sp.Poly(num, m.s).all_coeffs()],
                                [float(c) for c in sp.Poly(den, m.s).all_coeffs()]), 1e-3, method="bilinear")[:2]
        Y[:, l] = lfilter(np.ravel(bz), az, U[:, 0])
    Z = np.hstack([Y, U])
    cf = CompiledFilter.shared(f)
    cf.reset()
    W = T.whiten(cf.run(Z, None))
    Jw = zone.batch(Z)
    after = t >= 3.0
    assert np.all(np.abs(W[after]) <= Jw[after] * (1 + 1e-9) + 1e-12)
    # and the zone is the bound's own: far tighter than the l1 norm of the whitening filter times J
    worst = T.dead_zone(b.bound(Z), n)
    assert np.median(Jw[after, 2]) < 1e-2 * np.median(worst[after, 2])


def _online_equals_offline(mon, rec):
    """``(run's result, the steps)`` of *mon* on *rec* (two outputs first), after checking that ``step`` gives
    ``run``'s decisions and flags sample by sample."""
    res = mon.run(rec)
    mon.reset()
    online = [mon.step(z[:2], z[2:]) for z in rec.z(mon.filter.inputs)]
    assert [s.decision for s in online] == list(res.decisions)
    assert np.array_equal(np.array([s.flags for s in online]), res.flags)
    return res, online


@pytest.fixture(scope="module")
def servo_cusum():
    from fdi_symbolic.servo.experiments import setup_robust

    return setup_robust()


def test_monitor_online_equals_offline(servo_cusum):
    """``run`` and ``step`` give the same flags and decisions sample by sample (a tacho offset of 3 rpm at 5 s
    through the servo's simulator)."""
    from fdi_symbolic.servo import SensorOffset, ServoParams
    from fdi_symbolic.servo.plant import simulate_many

    rec = simulate_many(1, 8.0, 1e-3, [(SensorOffset("tacho", 3.0, 5.0),)], [5], None,
                        plants=[dataclasses.replace(ServoParams(), J=ServoParams().J * 1.1)])[0]
    mon = servo_cusum.monitor("cusum")
    res, online = _online_equals_offline(mon, rec)
    assert res.detection_time is not None and "f_y2" in res.isolated.split("|")


def test_gaps_and_time_stamps_give_the_same_answer_online_and_offline(servo_cusum):
    """A record with a 30 ms tacho gap, a single NaN sample and an encoder spike out of range, before and after a
    10 rpm tacho offset at 5 s: ``run`` and ``step`` agree sample by sample (a skipped sample changes no state), and the
    same data stamped from 1.7e9 s (Unix time) gives the same flags, decisions, detection delay and estimate."""
    from fdi_symbolic.records import Record
    from fdi_symbolic.servo import SensorOffset, ServoParams
    from fdi_symbolic.servo.plant import simulate_many

    rec = simulate_many(1, 9.0, 1e-3, [(SensorOffset("tacho", 10.0, 5.0),)], [7], None,
                        plants=[dataclasses.replace(ServoParams(), J=ServoParams().J * 1.1)])[0]
    y = rec.y.copy()
    col = list(rec.outputs).index("y2")
    y[4200:4230, col] = np.nan                   # a tacho gap, shorter than the monitor bridges
    y[6500, col] = np.inf
    y[7000, 1 - col] = 1e12                      # absurd: out of the signal's range
    rec = Record(rec.t, y, rec.u, rec.outputs, rec.inputs, rec.fault_labels)
    mon = servo_cusum.monitor("cusum")
    res, online = _online_equals_offline(mon, rec)
    late = Record(rec.t + 1.7e9, y, rec.u, rec.outputs, rec.inputs, rec.fault_labels)
    other = mon.run(late)
    assert list(other.decisions) == list(res.decisions) and np.array_equal(other.flags, res.flags)
    assert res.detection_time is not None and other.detection_time == pytest.approx(res.detection_time, abs=1e-9)
    assert other.detected_at - 1.7e9 == pytest.approx(res.detected_at, abs=1e-6)
    assert res.isolated == other.isolated
    assert res.isolated == "f_y2" and res.fault_estimate.low <= 10.0 <= res.fault_estimate.high
    # the online step states the same estimate from the samples so far (its onset in seconds from the first sample)
    last = online[-1].estimate
    assert last is not None and last.fault == "f_y2" and last.onset == pytest.approx(res.fault_estimate.onset, abs=1e-9)
    assert (last.size, last.low, last.high) == pytest.approx(
        (res.fault_estimate.size, res.fault_estimate.low, res.fault_estimate.high), rel=1e-9)
    assert all(s.estimate is None for s in online if s.decision != "f_y2")
    assert other.fault_estimate.onset - 1.7e9 == pytest.approx(res.fault_estimate.onset, abs=1e-6)
    assert f"from t = {1.7e9 + res.fault_estimate.onset:.12g} s" in other.summary()       # Unix stamps in full
    assert other.fault_estimate.size == pytest.approx(res.fault_estimate.size, rel=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"hours": 0.0}, "hours must be a finite number > 0"),
    ({"hours": float("nan")}, "hours must be a finite number > 0"),
    ({"hours": 1.0, "change": -1.0}, "change must be a finite number > 0"),
    ({"hours": 1.0, "change": [1.0]}, "change must hold 3 values"),
    ({"hours": 1.0, "change": {"r9": 1.0}}, r"change names \[.r9.\], neither residuals"),
    ({"hours": 1.0, "noise": {"q": 1.0}}, "noise names signals the filter does not take"),
    ({"hours": 1.0, "noise": {"y1": -1.0}}, "must be a finite number >= 0"),
    ({"hours": 1.0, "noise": {"y1": 0.0, "y2": 0.0}}, "at least one signal"),
    ({"hours": 1.0, "nuisance": 0}, r"nuisance must be a whole number of samples in 1 \.\.\. 10000, got 0"),
    ({"hours": 1.0, "nuisance": True}, "nuisance must be a whole number"),
    ({"hours": 1.0, "nuisance": 1.5}, "nuisance must be a whole number"),
    ({"hours": 1.0, "nuisance": 10_001}, "nuisance must be a whole number"),
])
def test_cusum_test_validates_its_input(kwargs, match):
    m, _, f = _servo()
    noise = kwargs.pop("noise", m.noise)
    with pytest.raises(SimulationError, match=match):
        CusumTest(f, noise, **kwargs)


@pytest.mark.parametrize(("args", "match"), [
    ((0.5, 0.0), "h must be a finite number > 0"),
    ((-0.5, 4.0), "k must be a finite number >= 0"),
    ((0.5, 4.0, float("inf")), "mu must be a finite number"),
])
def test_arl_validates_its_input(args, match):
    with pytest.raises(SimulationError, match=match):
        cusum_arl(*args)


def test_monitor_refuses_a_test_of_another_filter(servo_cusum):
    m = TransferMatrixModel.from_file(ROOT / "models" / "three_tank.toml")
    f = realize(design_structured_residuals(m), params=m.nominal, Ts=m.sample_time)
    other = CusumTest(f, m.noise, hours=1.0)
    with pytest.raises(SimulationError, match="the sequential test is for"):
        ResidualMonitor(servo_cusum.filter, servo_cusum.thresholds, mask=3.0, sequential=other)


def test_change_by_fault_goes_through_the_dc_gains():
    """``change={"f_y2": 0.5}`` (a 0.5 rpm tacho offset): r1 = y2 - G u reads the tacho 1:1, so its smallest change
    is 0.5; r2 (the encoder's residual) does not see the tacho and keeps the default; r3 takes 0.5 times its DC gain.
    A smaller change of interest means a smaller drift and a longer delay for a large change."""
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    f = realize(d, params=m.nominal, Ts=1e-3)
    noise = {"y1": 0.5, "y2": 0.5}
    base = CusumTest(f, noise, hours=10.0)
    T = CusumTest(f, noise, hours=10.0, change={"f_y2": 0.5})
    dc = d.fault_gains(m.nominal)[0]
    assert T.change[0] == pytest.approx(0.5)
    assert T.change[1] == pytest.approx(base.change[1])
    assert T.change[2] == pytest.approx(0.5 * dc[2, list(d.faults).index("f_y2")])
    # r1 set for a smaller change than its default: a smaller drift, a longer delay for a large change; r3 (whose
    # default is below 0.5 rpm of tacho offset) the other way round: faster for the change it is now set for
    assert T.k[0] < base.k[0] and T.k[2] > base.k[2]
    big = 2 * base.change
    assert T.delay(big)[0] > base.delay(big)[0]
    assert T.delay(T.change)[2] < base.delay(T.change)[2]


@pytest.mark.parametrize(("sensor", "size"), [("tacho", 5.0), ("tacho", 10.0), ("encoder", 10.0)])
def test_fault_estimate_onset_and_size(servo_cusum, sensor, size):
    """After isolation the sequential monitor states the fault's onset and size: on a rig 10 % off its model
    (J +10 %, b -10 %, k +8 %) through setpoint steps, the onset within 3 samples of the truth and the stated 95 %
    interval holding the true size, in three seeds; a set verdict has no estimate."""
    from fdi_symbolic.servo import SensorOffset, ServoParams, experiment1

    p = ServoParams()
    plant = dataclasses.replace(p, J=p.J * 1.1, b=p.b * 0.9, k=p.k * 1.08)

    def ref(t):
        return 20.0 + 20.0 * (np.asarray(t) > 8) - 10.0 * (np.asarray(t) > 12)

    for seed in range(3):
        res = experiment1([SensorOffset(sensor, size, 18.0)], duration=30.0, plant=plant, reference=ref,
                          evaluation="cusum", seed=seed)
        est = res.fault_estimate
        assert est is not None and est.fault == res.isolated == {"tacho": "f_y2", "encoder": "f_y1"}[sensor]
        assert abs(est.onset - 18.0) <= 3e-3
        assert est.low <= size <= est.high and est.unit == "rpm" and est.kind == "offset"
        assert est.high - est.low < 0.6 * size
        assert "estimate: " in res.summary()
    small = experiment1([SensorOffset("tacho", 3.0, 18.0)], duration=30.0, plant=plant, reference=ref,
                        evaluation="cusum")
    assert small.isolated == "f_y1|f_y2" and small.fault_estimate is None


def test_campaign_tables_state_the_estimate_error_per_scenario():
    """A model campaign on the three tanks with the cusum evaluation: a 0.03 m offset of h3 at 1200 s (the model's
    own default input profile), 4 runs: every run isolates f_h3 and states an estimate; the summary's
    ``estimate_coverage``, ``mean_abs_estimate_error`` and ``mean_abs_onset_error`` follow from the runs' own
    columns (computed here independently), and the errors are small against the size."""
    from fdi_symbolic.campaign import Scenario, default_input_profile, run_model_campaign
    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.robust import model_monitors

    m = TransferMatrixModel.from_file(ROOT / "models" / "three_tank.toml")
    duration = 2400.0
    profile = default_input_profile(m, duration=duration)
    mons = model_monitors(m, profile, duration, evaluations=("cusum",))
    sc = [Scenario("h3_offset", (SensorOffset("h3", 0.03, 1200.0),), onset_spread=20.0)]
    res = run_model_campaign(m, sc, runs=4, seed=3, duration=duration, inputs=profile, progress=False,
                             evaluations=("cusum",), thresholds=mons.fixed)
    runs = res.runs[res.runs["evaluation"] == "cusum"]
    assert (runs["error"] == "").all() and (runs["isolated"] == "f_h3").all() and runs["estimate"].notna().all()
    row = res.summary[res.summary["evaluation"] == "cusum"].iloc[0]
    assert row["estimated_run_rate"] == 1.0
    assert row["estimate_coverage"] == pytest.approx(np.mean(runs["estimate_covers"].astype(float)))
    assert row["mean_abs_estimate_error"] == pytest.approx(np.mean(np.abs(runs["estimate"] - 0.03)))
    assert row["mean_abs_onset_error"] == pytest.approx(np.mean(np.abs(runs["onset_error"])))
    assert row["mean_abs_estimate_error"] < 0.1 * 0.03
    assert row["mean_abs_onset_error"] <= 3 * m.sample_time
    assert "estimate_coverage" in res.to_markdown()


def test_robust_figure_of_a_cusum_result_shows_statistics_and_estimate(tmp_path):
    """The residual figure of a sequential result has a panel more (the statistics over their thresholds) and names
    the estimate; an adaptive result's figure does not."""
    from matplotlib.image import imread

    from fdi_symbolic.servo import SensorOffset, experiment1, save_robust_figure

    faults = [SensorOffset("tacho", 10.0, 4.0)]
    seq = experiment1(faults, duration=6.0, evaluation="cusum")
    ada = experiment1(faults, duration=6.0, evaluation="adaptive")
    assert seq.fault_estimate is not None and seq.fault_estimate.low <= 10.0 <= seq.fault_estimate.high
    a = imread(save_robust_figure(seq, tmp_path, "seq"))
    b = imread(save_robust_figure(ada, tmp_path, "ada"))
    # panels: 3 residuals + statistics + decisions against 3 residuals + decisions, 2 inches each at 110 dpi
    assert a.shape[0] - b.shape[0] == pytest.approx(2.0 * 110, abs=2)


def test_glr_threshold_is_the_bonferroni_bound():
    """One window: the two-sided normal quantile, ``|w| > 4.8916`` for 1e-6 (``h = z^2 / 2``); M windows share
    the budget."""
    from scipy.stats import norm

    from fdi_symbolic.sequential import glr_threshold

    assert glr_threshold(1e6, 1) == pytest.approx(0.5 * norm.isf(0.5e-6) ** 2, rel=1e-9)
    assert glr_threshold(1e6, 1) == pytest.approx(0.5 * 4.8916 ** 2, rel=1e-4)
    assert glr_threshold(1e4, 100) == pytest.approx(0.5 * norm.isf(0.5e-6) ** 2, rel=1e-9)
    with pytest.raises(SimulationError, match="window must be a whole number"):
        glr_threshold(1e4, 0)


def test_glr_rate_delay_and_dead_zone_on_white_noise():
    """The window-limited GLR beside the CUSUM on unit white noise (statistics on W directly, independent of the
    whitening): (a) alarm episodes over 4e5 samples at most the stated rate (1 per 2000 samples, shared with the
    CUSUM: the GLR's part at most 1 per 4000); (b) a 4-sigma step is found within 3 samples by the GLR where the
    CUSUM set for 0.5 sigma takes longer; (c) with a model-error part bounded by the dead zone, the statistic never
    exceeds the noise-only one."""
    _, _, f = _servo()
    T = CusumTest(f, {"y1": 0.5, "y2": 0.5}, hours=2000 * 1e-3 / 3600, change=None, window=50)
    T.k[:] = 0.25
    from fdi_symbolic.sequential import cusum_threshold, glr_threshold

    T.h[:] = cusum_threshold(4000.0, 0.25)
    T.h_glr = glr_threshold(4000.0, 50)
    rng = np.random.default_rng(11)
    n = 400_000
    W = rng.standard_normal((n, 3))
    Jw = np.zeros_like(W)
    G = T.glr(W, Jw) / T.h_glr
    episodes = int(np.sum((G[1:] >= 1) & (G[:-1] < 1), axis=0).max())
    assert episodes <= n / 4000 + 3 * np.sqrt(n / 4000)          # at most the GLR's half of the budget
    g, gc = T.evaluate(W, Jw)
    both = int(np.sum((g[1:] >= 1) & (g[:-1] < 1), axis=0).max())
    assert both <= n / 2000 + 3 * np.sqrt(n / 2000)
    step = np.zeros((400, 3))
    step[200:] = 4.0
    Ws = rng.standard_normal((400, 3)) * 0.0 + step
    g, gc = T.evaluate(Ws, np.zeros_like(Ws))
    first_glr = int(np.argmax(T.glr(Ws, np.zeros_like(Ws))[:, 0] >= T.h_glr))
    first_cusum = int(np.argmax(gc[:, 0] >= 1.0))
    assert 200 <= first_glr <= 203 and first_cusum > first_glr
    # (c) a model-error part |m| <= Jw cannot raise the statistic above the noise-only one
    Jz = np.abs(rng.normal(size=(20_000, 3))) * 0.5
    m = rng.uniform(-1, 1, size=Jz.shape) * Jz
    Wn = rng.standard_normal(Jz.shape)
    assert np.all(T.glr(Wn + m, Jz) <= T.glr(Wn, np.zeros_like(Wn)) + 1e-9)


def test_glr_online_equals_offline_on_the_servo():
    """With ``window=``, the monitor's ``step`` and ``run`` agree sample by sample (a 3 rpm tacho offset)."""
    from fdi_symbolic.servo import SensorOffset, ServoParams
    from fdi_symbolic.servo.experiments import setup_robust
    from fdi_symbolic.servo.plant import simulate_many

    s = setup_robust()
    base = s.monitor("cusum")
    m = TransferMatrixModel.from_file(SERVO)
    T = CusumTest(base.filter, m.noise, hours=base.sequential.hours, window=40)
    mon = ResidualMonitor(base.filter, base.thresholds, mask=base.mask, upper=base.upper, sequential=T)
    rec = simulate_many(1, 6.0, 1e-3, [(SensorOffset("tacho", 3.0, 4.0),)], [2], None,
                        plants=[dataclasses.replace(ServoParams(), J=ServoParams().J * 1.1)])[0]
    res, _ = _online_equals_offline(mon, rec)
    assert res.detection_time is not None


@pytest.mark.parametrize("factor", [0.7, 1.2])
def test_actuator_gain_fault_is_estimated_as_a_gain(servo_cusum, factor):
    """An actuator gain fault on the servo (the PWM times 0.7 or 1.2 from 18 s, rig 10 % off its model, the
    reference stepping 20 -> 40 -> 30 -> 45 rpm): isolated as f_u and stated as a gain whose interval holds the
    factor, its onset within 8 samples, the online step's estimate equal to the batch one."""
    from fdi_symbolic.injection import ActuatorGain
    from fdi_symbolic.servo import ServoParams, experiment1

    p = ServoParams()
    plant = dataclasses.replace(p, J=p.J * 1.1, b=p.b * 0.9, k=p.k * 1.08)

    def ref(t):
        t = np.asarray(t)
        return 20.0 + 20.0 * (t > 8) - 10.0 * (t > 12) + 15.0 * (t > 22)

    res = experiment1([ActuatorGain(factor, 18.0, "u")], duration=30.0, plant=plant, reference=ref,
                      evaluation="cusum", seed=1)
    est = res.fault_estimate
    assert res.isolated == "f_u" and est is not None and est.kind == "gain" and est.unit == ""
    assert est.low <= factor <= est.high and abs(est.size - factor) < 0.02
    assert "gain" in str(est)
    mon = servo_cusum.monitor("cusum")
    Z = res.record.z(mon.filter.inputs)
    online = [mon.step(z[:2], z[2:]) for z in Z][-1].estimate
    assert online.kind == "gain" and online.onset == pytest.approx(est.onset - res.record.t[0], abs=1e-9)
    # the onset from the change-time fit on the exact response, not the CUSUM's last reset (0.29 s and 0.57 s late
    # here): within 8 samples of the truth on this rig 10 % off its model (5-7 samples late for 0.7, 0-4 for 1.2 in
    # three seeds: the plant's own errors shift it)
    assert 0.0 <= est.onset - 18.0 <= 8e-3
    assert (online.size, online.low, online.high) == pytest.approx((est.size, est.low, est.high), rel=1e-9)


def test_change_time_statistic_is_the_profile_likelihood_of_least_squares():
    """``_change_time`` against numpy's least squares: for each candidate onset ``c``, regress the whitened residual
    on the fault's response from ``c`` (a first-order lag's impulse response, time constant 4.5 samples, times a
    drive) and the nuisance
    terms; the statistic is ``-n log(SSR(c) / SSR_0)``, ``SSR_0`` without the fault.  On data made from ``c = 137``
    with terms of unknown weight and noise of 0.3, its largest value is at 137."""
    from fdi_symbolic.monitor import _change_time

    rng = np.random.default_rng(0)
    n = 400
    h = 0.2 * 0.8 ** np.arange(n)
    d = 1.0 + 0.5 * np.sin(np.arange(n) / 30.0)               # a gain fault's drive: the input
    E = np.column_stack([np.sin(np.arange(n) / 50.0), np.cos(np.arange(n) / 17.0)])

    def response(c):
        x = np.where(np.arange(n) >= c, d, 0.0)
        return np.convolve(x, h)[:n]

    w = 6.0 * response(137) + E @ np.array([3.0, -2.0]) + 0.3 * rng.standard_normal(n)
    stat = _change_time(w, E, d, h, 100, 180)
    assert stat.shape == (81,) and int(np.argmax(stat)) + 100 == 137
    ssr0 = np.sum((w - E @ np.linalg.lstsq(E, w, rcond=None)[0]) ** 2)
    for c in (100, 137, 150, 180):
        X = np.column_stack([response(c), E])
        ssr = np.sum((w - X @ np.linalg.lstsq(X, w, rcond=None)[0]) ** 2)
        assert stat[c - 100] == pytest.approx(-n * np.log(ssr / ssr0), rel=1e-6)
    # without terms: the same with the constant regressor set empty
    stat0 = _change_time(w - E @ np.array([3.0, -2.0]), np.zeros((n, 0)), d, h, 100, 180)
    assert int(np.argmax(stat0)) + 100 == 137


# --------------------------------------------------------------------------------------------- the nuisance GLR
def _speed_terms(n: int, rng) -> np.ndarray:
    """Two whitened model-error terms: a piecewise-constant speed (steps at a third and two thirds) and a slow
    sine, as the servo's gain and time-constant terms look."""
    t = np.arange(n)
    speed = np.where(t < n // 3, 2.0, np.where(t < 2 * n // 3, 5.0, 3.0))
    return np.column_stack([speed, 0.5 * np.sin(2 * np.pi * t / 700.0)]) + 0.0 * rng.standard_normal((n, 2))


def test_nuisance_windows_and_threshold():
    """Log-spaced windows from 16 samples to the longest, each about sqrt(2) times the last; they join the GLR's
    Bonferroni count, and the test then shares the rate with the CUSUM (each at twice the ARL)."""
    from fdi_symbolic.sequential import NUISANCE_SHORTEST, glr_threshold

    m, _, f = _servo()
    T = CusumTest(f, m.noise, hours=10.0, nuisance=4000)
    w = T.nuisance_windows
    assert w[0] == NUISANCE_SHORTEST and w[-1] == 4000 and np.all(np.diff(w) > 0)
    assert np.all(w[1:-1] / w[:-2] == pytest.approx(np.sqrt(2.0), rel=0.05))
    assert T.h_glr == pytest.approx(glr_threshold(2 * T.arl0, len(w)))
    both = CusumTest(f, m.noise, hours=10.0, window=50, nuisance=4000)
    assert both.h_glr == pytest.approx(glr_threshold(2 * T.arl0, 50 + len(w)))
    assert np.allclose(both.h, T.h) and np.all(T.h > CusumTest(f, m.noise, hours=10.0).h)


def test_nuisance_statistic_equals_least_squares():
    """For one window, without a dead zone, the statistic is ``mu_hat^2 sum r^2 / 2`` of the least-squares fit of
    ``w`` on ``[1, E]`` (numpy's lstsq, independent of the sums the test keeps)."""
    from fdi_symbolic.sequential import _nuisance_glr, _nuisance_vectors

    rng = np.random.default_rng(3)
    E = _speed_terms(600, rng)[200:500] + rng.standard_normal((300, 2)) * 0.1
    w = 0.3 + E @ np.array([0.7, -0.4]) + rng.standard_normal(300)
    D = _nuisance_vectors(w, E, np.zeros(300)).sum(axis=0)[None, :]
    G = float(_nuisance_glr(D, 2, 300)[0])
    X = np.column_stack([np.ones(300), E])
    coef = np.linalg.lstsq(X, w, rcond=None)[0]
    r = np.ones(300) - E @ np.linalg.lstsq(E, np.ones(300), rcond=None)[0]
    assert G == pytest.approx(coef[0] ** 2 * float(r @ r) / 2.0, rel=1e-6)


def test_nuisance_statistic_is_chi_square_whatever_the_coefficients():
    """On white noise plus any multiple of the terms (coefficients up to 50 times their bound: the terms drop out
    whole), twice the statistic of disjoint 64-sample windows exceeds chi^2_1's 95 % point in 5 % of them."""
    from fdi_symbolic.sequential import _nuisance_glr, _nuisance_vectors

    rng = np.random.default_rng(5)
    n, L = 64 * 4000, 64
    t = np.arange(n)
    E = np.column_stack([2.0 + 3.0 * (t % 97) / 97.0, np.sin(2 * np.pi * t / 53.0)])     # a sawtooth speed
    w = rng.standard_normal(n) + E @ np.array([50.0, -30.0])
    V = _nuisance_vectors(w, E, np.zeros(n)).reshape(n // L, L, -1).sum(axis=1)
    G = _nuisance_glr(V, 2, L)
    frac = float(np.mean(2.0 * G > 3.841458820694124))
    assert abs(frac - 0.05) < 4 * np.sqrt(0.05 * 0.95 / (n // L))


def test_nuisance_dead_zone_covers_the_model_error():
    """With a model error ``sum_j c_j e_j + rest``, ``|c_j| <= 1`` and ``|rest| <= J``, the nuisance statistic is
    at every sample at most the noise-only one (no dead zone), over all windows."""
    m, _, f = _servo()
    T = CusumTest(f, m.noise, hours=10.0, nuisance=2000)
    rng = np.random.default_rng(7)
    n = 6000
    E = _speed_terms(n, rng)
    J = np.full(n, 0.05)
    c = rng.uniform(-1, 1, size=2)
    noise = rng.standard_normal(n)
    err = E @ c + rng.uniform(-1, 1, size=n) * J
    with_error = T._nuisance_batch(noise + err, E, J)
    alone = T._nuisance_batch(noise, E, np.zeros(n))
    assert np.all(with_error <= alone + 1e-9)
    assert np.max(with_error) < T.h_glr


def test_nuisance_glr_finds_an_offset_a_gain_error_hides():
    """A 0.6-sigma offset from sample 1000 under a gain error as large as its bound (``w = noise + offset + e``,
    ``e`` the speed term, 2 sigma before the speed step at 2000 and 5 after): the CUSUM with the term in its dead zone
    never fires, the nuisance GLR fires within 600 samples of the speed step, and nothing fires without the offset."""
    m, _, f = _servo()
    T = CusumTest(f, m.noise, hours=10.0, nuisance=2000)
    rng = np.random.default_rng(9)
    n = 6000
    E = _speed_terms(n, rng)[:, :1]
    Jw = np.abs(E[:, 0]) + 0.05
    noise = rng.standard_normal(n)
    step = np.where(np.arange(n) >= 1000, 0.6, 0.0)
    for offset, fires in ((step, True), (0.0 * step, False)):
        w = noise + offset + E[:, 0]
        W = np.repeat(w[:, None], 3, axis=1)
        Jz = np.repeat(Jw[:, None], 3, axis=1)
        terms = [(E, np.full(n, 0.05))] * 3
        g, gc = T.evaluate(W, Jz, 0, terms)
        assert not np.any(gc[:, 0] >= 1.0)                       # the dead zone hides the offset from the CUSUM
        hit = np.flatnonzero(g[:, 0] >= 1.0)
        if fires:
            assert hit.size and 2000 <= hit[0] <= 2600, hit[:3]
        else:
            assert not hit.size


def test_servo_cusum_monitor_has_nuisance_windows(servo_cusum):
    """The servo's ``"cusum"`` monitor holds the nuisance GLR over 4 s windows (the robust profile's speed changes),
    and its online step and batch run agree on a 0.5 rpm tacho offset at 50 rpm under a tacho gain 1 % low (at 50 rpm
    the two cancel): it is detected after the step to 20 rpm, which only that GLR tells from the gain error."""
    from fdi_symbolic.servo import SensorOffset, ServoParams
    from fdi_symbolic.servo.plant import simulate_many

    assert servo_cusum.sequential.nuisance == 4000
    ref = lambda t: np.where(np.asarray(t) < 6.0, 50.0, 20.0)          # noqa: E731
    rec = simulate_many(1, 8.0, 1e-3, [(SensorOffset("tacho", 0.5, 5.0),)], [4], None, reference=ref,
                        tacho_gains=[0.99], plants=[dataclasses.replace(ServoParams(), J=ServoParams().J * 1.1)])[0]
    mon = servo_cusum.monitor("cusum")
    res, _ = _online_equals_offline(mon, rec)
    assert res.detection_time is not None and 6.0 <= res.detected_at <= 8.0
    plain = CusumTest(mon.filter, TransferMatrixModel.from_file(SERVO).noise, hours=servo_cusum.sequential.hours)
    assert dataclasses.replace(servo_cusum, sequential=plain).monitor("cusum").run(rec).detection_time is None


def test_model_campaign_with_nuisance_windows_finds_what_the_bound_hides():
    """``run_model_campaign(..., nuisance=10)`` on the vehicle (a plant of our own, not the servo): a 0.1 m/s^2
    offset of the lateral accelerometer on plants in the declared box, which the plain cusum monitor never finds
    (its dead zone, the model-error bound, is larger), is found in every run once the bound's terms are fitted
    across the steering steps; the fault-free box plants raise no alarm either way."""
    from fdi_symbolic.campaign import Scenario, default_input_profile, run_model_campaign
    from fdi_symbolic.injection import SensorOffset

    m = TransferMatrixModel.from_file("models/vehicle.toml")
    prof = default_input_profile(m, duration=40.0)
    sc = [Scenario("box", declared_box=True),
          Scenario("ay_0.1", (SensorOffset("ay", 0.1, 20.0),), onset_spread=5.0, declared_box=True)]
    kw = dict(runs=4, duration=40.0, inputs=prof, progress=False, evaluations=("cusum",))
    plain = run_model_campaign(m, sc, **kw).summary.set_index("scenario")
    fitted = run_model_campaign(m, sc, nuisance=10.0, **kw).summary.set_index("scenario")
    assert plain.loc["ay_0.1", "missed_detection_rate"] == 1.0
    assert fitted.loc["ay_0.1", "missed_detection_rate"] == 0.0
    assert plain.loc["box", "false_alarm_run_rate"] == fitted.loc["box", "false_alarm_run_rate"] == 0.0
