"""Monte-Carlo comparison of hardware and analytical redundancy (the paper's question, answered with numbers).

Schemes, all on the same simulated runs:

* ``"hardware+model"`` — paper experiment 1: encoder + tachogenerator with the model (3 structured residuals),
* ``"model-bank"`` — paper experiment 2: tachogenerator only, with a bank of two models,
* ``"triplex-vote"`` — pure hardware redundancy: three identical tachogenerators, 2-out-of-3 voting.

Scenarios vary the fault type and size, its onset, the noise level and the model error (the plant's mechanical
parameters and tacho gain away from the identified design model).  :func:`run_campaign` runs them locally on all
cores or on a Dask cluster and returns per-run rows and a per-(scheme, scenario) summary with the paper's quality
factors: false alarms per hour, missed detections, mean and 95th-percentile detection time, correct isolation,
and the number of sensors.

Examples
--------
>>> from fdi_symbolic.evaluate import Scenario, run_campaign
>>> res = run_campaign([Scenario("no_fault")], runs=2, duration=10.0, progress=False, workers=1)
>>> res.summary[["scheme", "false_alarm_rate"]].to_dict("records")[0]
{'scheme': 'hardware+model', 'false_alarm_rate': 0.0}
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import itertools
import math
import os
import re
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CampaignWarning, SimulationError
from .experiments import EVALUATIONS
from .files import save_figure, writable_dir, write_file
from .injection import GENERIC_FAULTS
from .monitor import _factorize, after_mask
from .servo import (
    FAULT_TYPES,
    ActuatorGain,
    ActuatorOffset,
    MagneticDisturbance,
    SensorDrift,
    SensorDropout,
    SensorGain,
    SensorOffset,
    SensorStuck,
    ServoParams,
    _c_simulator,
    magnetic_field,
    simulate_many,
)
from .signature import NO_FAULT

__all__ = ["Scenario", "default_scenarios", "run_campaign", "run_model_campaign", "late_scenarios", "CampaignResult",
           "false_alarm_rates", "scenario_class", "campaign_workers",
           "SCHEMES", "SENSORS_PER_SCHEME", "MAX_CAMPAIGN_RUNS", "MAX_CAMPAIGN_SAMPLES", "MAX_RUN_SAMPLES"]

SCHEMES = ("hardware+model", "model-bank", "triplex-vote")
#: longest run a campaign simulates, in seconds (an hour at 1 ms is 3.6 million samples per run)
MAX_DURATION = 3600.0
#: most runs of one campaign: every run's result rows (about 4 kB for the servo's five scheme/evaluation rows) are held
#: in memory until the summary, about 4 GB at this bound
MAX_CAMPAIGN_RUNS = 1_000_000
#: most samples simulated in one campaign (runs x duration / Ts): about a week of one core at the servo's measured
#: 2e5 samples per second and core
MAX_CAMPAIGN_SAMPLES = 10**11
#: most samples of one run: a worker holds a run's record, residuals and decisions (about 400 bytes per sample for the
#: servo's schemes), 4 GB at this bound
MAX_RUN_SAMPLES = 10**7
#: memory of one campaign worker process: a forked worker's own pages, then bytes per sample of the run it holds
WORKER_BASE_BYTES = 64 << 20
WORKER_BYTES_PER_SAMPLE = 400
#: runs per task sent to a worker, and tasks in flight per worker (the rest are built as earlier ones finish)
_CHUNK = 10
_IN_FLIGHT_PER_WORKER = 4
SENSORS_PER_SCHEME = {"hardware+model": 2, "model-bank": 1, "triplex-vote": 3}
# relative sensor cost (a tachogenerator = 1; an optical incremental encoder = 1.5): an assumption, stated
COST_PER_SCHEME = {"hardware+model": 2.5, "model-bank": 1.0, "triplex-vote": 3.0}


@dataclass(frozen=True)
class Scenario:
    """One Monte-Carlo scenario.

    Parameters
    ----------
    name : str
    faults : tuple of fault objects (their ``t0`` is the nominal onset; runs draw it within +-``onset_spread``)
    model_error : float
        Relative spread of the plant's J, b and k away from the design model (0.1 = +-10 %), and of the tacho gain
        unless *tacho_error* is given.
    noise : float
        Factor on the tachogenerator noise.
    onset_spread : float
        Seconds: each run moves the onset uniformly within +-onset_spread.

    Examples
    --------
    >>> from fdi_symbolic.servo import SensorOffset
    >>> Scenario("tacho", (SensorOffset("tacho", 5.0, 15.0),)).truth
    'f_y2'
    """

    name: str
    faults: tuple = ()
    model_error: float = 0.0
    noise: float = 1.0
    onset_spread: float = 3.0
    reference: Any = None
    tacho_error: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SimulationError(f"scenario name must be a non-empty string, got {self.name!r}")
        if isinstance(self.faults, (str, bytes)) or not hasattr(self.faults, "__iter__"):
            raise SimulationError(f"scenario {self.name!r}: faults must be a sequence of fault objects, got {self.faults!r}")
        object.__setattr__(self, "faults", tuple(self.faults))
        for f in self.faults:
            if not isinstance(f, FAULT_TYPES + GENERIC_FAULTS):
                raise SimulationError(f"scenario {self.name!r}: {f!r} is not a fault; expected one of "
                                      f"{sorted({c.__name__ for c in FAULT_TYPES + GENERIC_FAULTS})}")
        for what, v in (("model_error", self.model_error), ("noise", self.noise), ("onset_spread", self.onset_spread)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SimulationError(f"scenario {self.name!r}: {what} = {v!r} must be a finite number >= 0")
        if self.model_error >= 0.5:
            raise SimulationError(f"scenario {self.name!r}: model_error {self.model_error} must be below 0.5")
        te = self.tacho_error
        if te is not None and (isinstance(te, bool) or not isinstance(te, (int, float)) or not 0 <= te < 0.5):
            raise SimulationError(f"scenario {self.name!r}: tacho_error = {te!r} must be a number in [0, 0.5)")
        object.__setattr__(self, "reference", _check_reference(self.reference, self.name))

    @property
    def truth(self) -> str:
        """The fault name a correct isolation reports (``"no fault"`` for a fault-free scenario)."""
        names = sorted({f.fault for f in self.faults})
        return "+".join(names) if names else NO_FAULT

    @property
    def size(self) -> float | None:
        f = self.faults[0] if self.faults else None
        for attr in ("size", "rate", "factor"):
            if f is not None and hasattr(f, attr):
                return float(getattr(f, attr))
        return None


def _check_reference(ref: Any, name: str) -> Any:
    """None, a speed in rpm, or breakpoints ((t, rpm), ...) interpolated linearly (a repeated time is a step)."""
    if ref is None:
        return None
    if isinstance(ref, (int, float)) and not isinstance(ref, bool):
        if not math.isfinite(ref):
            raise SimulationError(f"scenario {name!r}: reference {ref!r} must be finite")
        return float(ref)
    try:
        pts = tuple((float(t), float(v)) for t, v in ref)
    except (TypeError, ValueError):
        raise SimulationError(f"scenario {name!r}: reference must be None, a speed or ((t, rpm), ...) points, "
                              f"got {ref!r}") from None
    ts = [q[0] for q in pts]
    if not pts or not all(math.isfinite(x) for q in pts for x in q) or any(b < a for a, b in zip(ts, ts[1:])):
        raise SimulationError(f"scenario {name!r}: reference points must be finite with non-decreasing times")
    return pts


def _reference_function(ref: Any) -> Any:
    if ref is None or isinstance(ref, float):
        return ref
    return _Profile(np.array([q[0] for q in ref]), np.array([q[1] for q in ref]))


class _Profile:
    """A picklable piecewise-linear reference ``t -> rpm``; at a repeated time the later value holds from then on.

    Examples
    --------
    >>> _Profile(np.array([0.0, 1.0, 1.0, 2.0]), np.array([10.0, 10.0, 30.0, 40.0]))(np.array([0.5, 1.0, 1.5]))
    array([10., 30., 35.])
    """

    def __init__(self, ts: np.ndarray, vs: np.ndarray) -> None:
        self.ts, self.vs = ts, vs

    def __call__(self, t: Any) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.ts, t, side="right"), 1, len(self.ts) - 1)
        t0, t1, v0, v1 = self.ts[k - 1], self.ts[k], self.vs[k - 1], self.vs[k]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(t1 > t0, (t - t0) / (t1 - t0), 1.0)
        out = v0 + np.clip(w, 0.0, 1.0) * (v1 - v0)
        return np.where(t >= self.ts[-1], self.vs[-1], np.where(t < self.ts[0], self.vs[0], out))


#: steps and ramps between 10 and 50 rpm (issue 10's campaign profile)
#: an onset inside the profile's 10 rpm phase (6-9 s)
LOW_SPEED_ONSET = 6.5
STEP_RAMP_PROFILE = ((0.0, 30.0), (6.0, 30.0), (6.0, 10.0), (9.0, 10.0), (12.0, 50.0), (16.0, 50.0), (16.0, 20.0),
                     (22.0, 40.0), (1e9, 40.0))


def robust_scenarios() -> list[Scenario]:
    """Issue 10's campaign: plants inside the declared set of ``models/servo_physical.toml`` (J, b, k +-10 %,
    tacho gain +-1 %), the 10-50 rpm step and ramp profile, noise x1 and x2 (sigma estimated at commissioning).

    Examples
    --------
    >>> [s.name for s in robust_scenarios()][:2]
    ['robust_no_fault', 'robust_no_fault_noise2']
    """
    kw: dict[str, Any] = dict(model_error=0.1, tacho_error=0.01, reference=STEP_RAMP_PROFILE)
    t0 = 15.0
    return [
        Scenario("robust_no_fault", **kw), Scenario("robust_no_fault_noise2", noise=2.0, **kw),
        Scenario("robust_tacho_offset_30rpm", (SensorOffset("tacho", 30.0, t0),), **kw),
        Scenario("robust_tacho_offset_10rpm", (SensorOffset("tacho", 10.0, t0),), **kw),
        Scenario("robust_tacho_offset_5rpm", (SensorOffset("tacho", 5.0, t0),), **kw),
        Scenario("robust_encoder_offset_30rpm", (SensorOffset("encoder", 30.0, t0),), **kw),
        Scenario("robust_encoder_offset_5rpm", (SensorOffset("encoder", 5.0, t0),), **kw),
        Scenario("robust_actuator_gain_0.5", (ActuatorGain(0.5, t0),), **kw),
        Scenario("robust_actuator_gain_0.6", (ActuatorGain(0.6, t0),), **kw),
        # the profile is at 10 rpm from 6 s to 9 s: a gain loss there moves u, and so the residuals, least
        Scenario("robust_actuator_gain_0.6_low_speed", (ActuatorGain(0.6, LOW_SPEED_ONSET),), **kw),
        Scenario("robust_tacho_offset_30rpm_noise2", (SensorOffset("tacho", 30.0, t0),), noise=2.0, **kw),
    ]


def default_scenarios() -> list[Scenario]:
    """The campaign of issue 5: fault types and sizes, noise levels and model errors.

    Examples
    --------
    >>> len(default_scenarios())
    16
    """
    t0 = 15.0
    sc = [Scenario("no_fault"), Scenario("no_fault_noise2", noise=2.0), Scenario("no_fault_model10", model_error=0.1),
          Scenario("no_fault_model20", model_error=0.2)]
    for size in (2.0, 5.0, 10.0):
        sc.append(Scenario(f"tacho_offset_{size:g}rpm", (SensorOffset("tacho", size, t0),)))
    sc += [
        Scenario("tacho_offset_5rpm_model10", (SensorOffset("tacho", 5.0, t0),), model_error=0.1),
        Scenario("tacho_drift_1rpm_s", (SensorDrift("tacho", 1.0, t0),)),
        Scenario("tacho_gain_1.25", (SensorGain("tacho", 1.25, t0),)),
        Scenario("tacho_stuck", (SensorStuck("tacho", t0),)),
        Scenario("tacho_dropout", (SensorDropout("tacho", t0),)),
        Scenario("encoder_offset_5rpm", (SensorOffset("encoder", 5.0, t0),)),
        Scenario("actuator_gain_0.8", (ActuatorGain(0.8, t0),)),
        Scenario("actuator_offset_5rpm", (ActuatorOffset(5.0, t0),)),
        Scenario("magnetic_5rpm", (MagneticDisturbance(5.0, t0),)),
    ]
    return sc


def _seed(base: int, scenario: str, run: int) -> int:
    h = hashlib.sha256(f"{base}/{scenario}/{run}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def _shift(fault: Any, dt: float) -> Any:
    return dataclasses.replace(fault, t0=max(0.0, fault.t0 + dt)) if hasattr(fault, "t0") else fault


def _triplex(rec: Any, seed: int, faults: Sequence[Any], mask: float, threshold: float, noise: float,
             p: ServoParams) -> tuple[Any, float, float]:
    """Three tachos (the first is the loop's, with the faults); 2-out-of-3 voting against the median.

    Faults act on tacho 1 only, except a magnetic field, which acts on all three (identical sensors, one field).
    """
    rng = np.random.default_rng(seed ^ 0x5EED)
    n = len(rec.t)
    extra = [rec.speed + rng.standard_normal(n) * p.tacho_noise * noise for _ in range(2)]
    mag = next((f for f in faults if isinstance(f, MagneticDisturbance)), None)
    if mag is not None:
        field_ = magnetic_field(rec.t, mag.size, mag.t0)
        extra = [e + field_ for e in extra]
    a, b, c = rec.y_tacho, extra[0], extra[1]
    med = np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))      # the median of three, elementwise
    dev = np.abs(np.column_stack([a, b, c]) - med[:, None])
    flags = (dev > threshold) & after_mask(n, rec.Ts, mask)[:, None]
    single = flags.sum(axis=1) == 1
    labels = [NO_FAULT, "f_y2", "unknown"]
    codes = np.where(~flags.any(axis=1), 0, np.where(single & flags[:, 0], 1, 2)).astype(np.intp)
    decisions = np.array(labels, dtype=object)[codes]
    from .monitor import summarize

    res = summarize(rec.t, dev, flags.astype(np.int8), decisions, np.ones(n, bool), rec.fault_onset,
                    np.full(3, threshold), rec, coded=(codes, labels))
    onset = rec.fault_onset
    pre = rec.t < (onset if onset is not None else np.inf)
    pre &= after_mask(n, rec.Ts, mask)
    post = (rec.t >= onset) if onset is not None else np.zeros(n, bool)
    pre_peak = float(np.max(dev[pre]) / threshold) if pre.any() else 0.0
    post_peak = float(np.max(dev[post]) / threshold) if post.any() else 0.0
    return res, pre_peak, post_peak


def _single_fault(decision: str) -> bool:
    return decision not in (NO_FAULT, "unknown") and "|" not in decision


def _result_row(res: Any, truth: str, pre: float, post: float) -> dict:
    """The per-run columns of one scheme's MonitorResult.

    ``wrong_decision``: some sample after the onset named a single fault other than the true one (what a supervisor
    acting on every decision could have been misled by, even for one sample).
    """
    onset = res.record.fault_onset if res.record is not None else None
    wrong = False
    if truth != NO_FAULT and onset is not None:
        codes, labels = res.extra.get("decision_codes") or _factorize(res.decisions)
        after = {labels[c] for c in np.unique(codes[res.t >= onset])}
        wrong = any(_single_fault(d) and d != truth for d in after)
    return dict(isolated=res.isolated, detection_time=res.detection_time, false_alarms=res.false_alarm_count,
                pre_peak=pre, post_peak=post, first_decision=res.first_decision, isolation_time=res.isolation_time,
                n_candidates=len(res.candidates), wrong_decision=wrong)


def _peaks(res: Any, mask: float) -> tuple[float, float]:
    """Largest |r_i| / theta_i before the onset (after the mask) and after it: for the threshold sweep."""
    R = np.abs(np.nan_to_num(res.residuals)) / res.thresholds
    onset = res.record.fault_onset if res.record is not None else None
    t = res.t
    pre = (t - t[0] >= mask) & (t < (onset if onset is not None else np.inf))     # the mask from the first sample
    post = (t >= onset) if onset is not None else np.zeros(len(t), bool)
    if res.extra.get("bank") is not None:
        # a bank "fires" when the fault-free mode's residual leaves its band
        R = R[:, :1]
    return (float(R[pre].max()) if pre.any() else 0.0, float(R[post].max()) if post.any() else 0.0)


def _run_task(task: tuple) -> list[dict]:
    """One run of one scenario for every scheme (executed in a worker process or on a Dask worker)."""
    scenario, run, seed, duration, Ts, schemes, evaluations = task
    from .experiments import setup_experiment1, setup_experiment2, setup_robust

    rng = np.random.default_rng(seed)
    dt = rng.uniform(-scenario.onset_spread, scenario.onset_spread) if scenario.faults else 0.0
    faults = tuple(_shift(f, dt) for f in scenario.faults)
    p = ServoParams()
    e = scenario.model_error
    plant, gain = p, 1.0
    if e > 0 or scenario.tacho_error:
        fJ, fb, fk, fg = rng.uniform(1 - e, 1 + e, size=4)
        plant = dataclasses.replace(p, J=p.J * fJ, b=p.b * fb, k=p.k * fk)
        gain = float(fg)
        if scenario.tacho_error is not None:     # the same draw, scaled to the tacho's own spread
            te = scenario.tacho_error
            gain = 1.0 + (fg - 1.0) / e * te if e > 0 else float(rng.uniform(1 - te, 1 + te))
    rows = []
    base = {"scenario": scenario.name, "run": run, "seed": seed, "truth": scenario.truth,
            "onset": (faults[0].t0 if faults else None), "size": scenario.size}
    try:
        rec = simulate_many(1, duration, Ts, [faults], [seed], p, reference=_reference_function(scenario.reference),
                            tacho_gains=[gain], plants=[plant], noise_scales=[scenario.noise])[0]
    except Exception as exc:  # a failing scenario is reported, not dropped
        return [{**base, "scheme": s, "error": f"{type(exc).__name__}: {exc}"} for s in schemes]
    fault_free_s = max(0.0, (rec.fault_onset if rec.fault_onset is not None else duration) - 3.0)
    jobs = [(s, ev) for s in schemes for ev in (evaluations if s == "hardware+model" else ("fixed",))]
    for s, ev in jobs:
        row = {**base, "scheme": s, "evaluation": ev, "error": "", "fault_free_s": fault_free_s}
        try:
            if s == "triplex-vote":
                res, pre, post = _triplex(rec, seed, faults, 3.0, _TRIPLEX_THRESHOLD, scenario.noise, p)
            else:
                if s == "hardware+model":
                    mon = setup_experiment1(Ts).monitor() if ev == "fixed" else \
                        setup_robust(Ts, noise_sigma=_commissioned_sigma(scenario.noise, Ts)).monitor(ev)
                    res = mon.run(rec)
                elif s == "model-bank":
                    bank = setup_experiment2(Ts)
                    res = bank.run(rec)
                    res.extra["bank"] = bank
                else:
                    raise SimulationError(f"unknown scheme {s!r}")
                _check_samples(res)
                pre, post = _peaks(res, 3.0)
            row.update(_result_row(res, scenario.truth, pre, post))
        except Exception as exc:
            row["error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
    return rows


def _check_samples(res: Any) -> None:
    if res.invalid_samples >= len(res.t):
        raise SimulationError(f"every one of the {len(res.t)} samples was invalid (non-finite data or residuals)")


# 2-out-of-3 voting threshold on |tacho_i - median| in rpm: 1.5 x the largest fault-free deviation seen on this
# simulation's 0.2 rpm tacho noise (about 1 rpm)
_TRIPLEX_THRESHOLD = 1.5


@functools.lru_cache(maxsize=8)
def _commissioned_sigma(noise: float, Ts: float) -> tuple[float, float]:
    """Sensor noise estimated from a fault-free commissioning run at this noise level (steps between 20 and 40 rpm)."""
    from .thresholds import estimate_noise

    rec = simulate_many(1, 20.0, Ts, [()], [777], ServoParams(), reference=_Profile(
        np.array([0.0, 10.0, 10.0, 1e9]), np.array([20.0, 20.0, 40.0, 40.0])), noise_scales=[noise])[0]
    live = after_mask(len(rec.t), rec.Ts, 3.0)
    sig = estimate_noise(np.column_stack([rec.y_encoder[live], rec.y_tacho[live]]))
    return float(sig[0]), float(sig[1])


def _run_chunk(tasks: list[tuple], blas_threads: int | None = 1) -> list[dict]:
    """The runs of a chunk; in a worker, with one BLAS thread (two workers each spinning two OpenBLAS threads on
    two cores made the parallel campaign slower than the serial one)."""
    import contextlib

    from threadpoolctl import threadpool_limits

    out = []
    with threadpool_limits(blas_threads) if blas_threads else contextlib.nullcontext():
        for task in tasks:
            out.extend(_run_task(task))
    return out


@dataclass
class CampaignResult:
    """``.runs`` (one row per run and scheme) and ``.summary`` (one row per scheme and scenario), pandas DataFrames.

    Summary columns: ``false_alarm_rate`` (alarm onsets per hour of fault-free operation after the mask, no
    debounce), ``false_alarm_run_rate`` (fraction of runs with at least one), ``missed_detection_rate``,
    ``mean_detection_time`` and ``p95_detection_time`` (s, detected runs), ``isolation_rate`` (isolated == the
    true fault; for fault-free scenarios: "no fault"), ``mean_isolation_time`` (s from the onset until the decision
    first named the isolated fault), ``wrong_isolation_rate`` (runs whose isolation is a single fault other than the
    true one), ``wrong_decision_run_rate`` (runs in which any sample after the onset named a single wrong fault),
    ``mean_candidates`` (size of the verdict's candidate set, detected runs), ``sensors``, ``cost`` (tacho = 1,
    encoder = 1.5), ``errors``.

    Examples
    --------
    >>> res = run_campaign([Scenario("no_fault")], runs=1, duration=6.0, schemes=("triplex-vote",),
    ...                    progress=False, workers=1)
    >>> res.to_markdown().splitlines()[0].startswith("| scheme")
    True
    """

    runs: Any
    summary: Any
    meta: dict = field(default_factory=dict)

    def to_markdown(self) -> str:
        cols = ["scheme", "evaluation", "scenario", "runs", "false_alarm_rate", "false_alarm_run_rate", "missed_detection_rate",
                "mean_detection_time", "p95_detection_time", "isolation_rate", "mean_isolation_time",
                "wrong_isolation_rate", "wrong_decision_run_rate", "mean_candidates", "sensors", "cost", "errors"]
        df = self.summary[cols]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for _, r in df.iterrows():
            cells = []
            for c in cols:
                v = r[c]
                if isinstance(v, float):
                    cells.append("-" if math.isnan(v) else f"{v:.3g}")
                else:
                    cells.append(str(v))
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | Path) -> Path:
        """Write :attr:`summary` as CSV, atomically (a link at *path* is replaced, never written through)."""
        return write_file(path, self.summary.to_csv(index=False), SimulationError)

    def winners(self) -> Any:
        """Which scheme wins where: per scenario class (a scenario whose name names no class is its own class),
        every scheme's isolation rate, mean detection time and false-alarm rate (units in the column names), and
        the winner: among the schemes with at most ``WIN_MAX_FALSE_ALARMS`` false alarms per hour (all, when none
        has so few), the highest isolation rate, then the fewest false alarms, then the fastest detection.

        Examples
        --------
        >>> res = run_campaign([Scenario("no_fault")], runs=1, duration=6.0, schemes=("triplex-vote",),
        ...                    progress=False, workers=1)
        >>> list(res.winners().columns)[:3]
        ['scenario class', 'scheme', 'isolation rate [%]']
        """
        import pandas as pd

        s = self.summary.copy()
        s["label"] = _label(s)
        s["class"] = [c if c != "other" else n for n, c in zip(s["scenario"], s["scenario"].map(scenario_class))]
        rows = []
        for cls, g in s.groupby("class", sort=True):
            for lab, h in g.groupby("label", sort=True):
                rows.append({"scenario class": cls, "scheme": lab,
                             "isolation rate [%]": 100 * float(h["isolation_rate"].mean()),
                             "mean detection time [ms]": 1e3 * float(h["mean_detection_time"].mean()),
                             "false alarms [1/h]": float(h["false_alarm_rate"].mean())})
        df = pd.DataFrame(rows)
        if df.empty:
            return df
        df["wins"] = False
        for _, g in df.groupby("scenario class"):
            fa = g["false alarms [1/h]"].fillna(np.inf)
            key = g.assign(noisy=fa > WIN_MAX_FALSE_ALARMS, fa=fa, dt=g["mean detection time [ms]"].fillna(np.inf))
            best = key.sort_values(["noisy", "isolation rate [%]", "fa", "dt"],
                                   ascending=[True, False, True, True]).index[0]
            df.loc[best, "wins"] = True
        return df

    def winners_markdown(self) -> str:
        """:meth:`winners` as a Markdown table (the winner of each class in bold)."""
        df = self.winners()
        cols = [c for c in df.columns if c != "wins"]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for _, r in df.iterrows():
            cells = [f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols]
            if r["wins"]:
                cells[1] = f"**{cells[1]}**"
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def plot(self, outdir: str | Path) -> list[Path]:
        """Detection and isolation time against the tacho offset (log scale, per scheme), and the threshold sweep
        per scenario class (false-alarm runs against detected runs as every threshold is scaled by 0.3 ... 5)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out = writable_dir(outdir, "output folder", SimulationError)
        paths = []
        runs = self.runs[self.runs["error"] == ""]
        sized = runs[runs["scenario"].str.contains("tacho_offset_") & ~runs["scenario"].str.contains("model|noise")]
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        colors = {s: f"C{k}" for k, s in enumerate(sorted(set(_label(runs))))}     # one colour per scheme
        for ax, col, what in ((axes[0], "detection_time", "detection"), (axes[1], "isolation_time", "isolation")):
            for s, g in sized.groupby(_label(sized)):
                agg = g.groupby("size")[col].mean().dropna()
                if len(agg):
                    ax.plot(agg.index, agg.values * 1e3, "o-", label=s, color=colors[s])
            ax.set_yscale("symlog", linthresh=1.0)        # log above 1 ms; a detection at the onset sample is 0
            ax.set_xlabel("tacho offset [rpm]")
            ax.set_title(f"mean {what} time after the onset")
            ax.grid(alpha=0.3, which="both")
            if ax.get_lines():
                ax.legend(fontsize=7)
        axes[0].set_ylabel("time after the fault onset [ms] (log above 1 ms)")
        fig.suptitle("Detection and isolation time against fault size (tacho offsets, no model error)")
        fig.tight_layout()
        paths.append(save_figure(fig, out / "campaign_detection_time_vs_size.png", 110, SimulationError))
        plt.close(fig)
        lam = np.geomspace(0.3, 5.0, 40)
        classes = sorted({scenario_class(s) for s in runs["scenario"]} - {"fault-free"})
        free_all = runs[runs["truth"] == NO_FAULT]
        n = max(1, len(classes))
        fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 1, 3.8), sharey=True, squeeze=False)
        for ax, cls in zip(axes[0], classes):
            faulty_all = runs[(runs["truth"] != NO_FAULT) & (runs["scenario"].map(scenario_class) == cls)]
            for s in sorted(set(_label(runs))):
                free = free_all[_label(free_all) == s]["pre_peak"].to_numpy(dtype=float)
                faulty = faulty_all[_label(faulty_all) == s]["post_peak"].to_numpy(dtype=float)
                if not len(free) or not len(faulty):
                    continue
                ax.plot([np.mean(free > v) for v in lam], [np.mean(faulty > v) for v in lam], ".-", ms=3,
                        label=f"{s}", color=colors[s])
            ax.set_title(f"scenario class: {cls}", fontsize=9)
            ax.set_xlabel("fault-free runs with a false alarm [-]")
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=6, title=cls, title_fontsize=7)
        axes[0][0].set_ylabel("faulty runs detected [-]")
        fig.suptitle("Threshold sweep per scenario class (every threshold x 0.3 ... 5)")
        fig.tight_layout()
        paths.append(save_figure(fig, out / "campaign_threshold_sweep.png", 110, SimulationError))
        plt.close(fig)
        return paths


#: false alarms per hour above which a scheme cannot win a scenario class (an operator stops trusting it)
WIN_MAX_FALSE_ALARMS = 1.0


def scenario_class(name: str) -> str:
    """The class of a scenario, from its name: fault-free, model error, tacho, encoder, actuator or magnetic faults.

    Examples
    --------
    >>> scenario_class("tacho_offset_5rpm_model10"), scenario_class("robust_actuator_gain_0.6")
    ('model error', 'actuator faults')
    """
    n = name.removeprefix("robust_")
    if n.startswith("no_fault") or n.startswith("fault_free"):
        return "fault-free" if "model" not in n else "model error"
    if "model" in n:
        return "model error"
    for key, cls in (("tacho", "tacho faults"), ("encoder", "encoder faults"), ("actuator", "actuator faults"),
                     ("magnetic", "magnetic field")):
        if n.startswith(key):
            return cls
    return "other"


def _label(df):
    """Scheme names for the legends, with the evaluation when it is not the scheme's own ("fixed")."""
    ev = df["evaluation"] if "evaluation" in df else None
    if ev is None:
        return df["scheme"]
    return df["scheme"].where(ev == "fixed", df["scheme"] + " (" + ev.astype(str) + ")")


def _finish(fig, ax, xlabel: str, ylabel: str, title: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if ax.get_lines():
        ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, 110, SimulationError)
    plt.close(fig)
    return path


def _summarize(rows: list[dict], duration: float):
    import pandas as pd

    df = pd.DataFrame(rows)
    for c in ("isolated", "detection_time", "false_alarms", "pre_peak", "post_peak", "fault_free_s", "first_decision",
              "isolation_time", "n_candidates", "wrong_decision"):
        if c not in df:
            df[c] = np.nan
    if "evaluation" not in df:
        df["evaluation"] = "fixed"
    df["evaluation"] = df["evaluation"].fillna("fixed")
    df = df.sort_values(["scheme", "evaluation", "scenario", "run"], kind="stable").reset_index(drop=True)
    out = []
    for (scheme, evaluation, scen), g in df.groupby(["scheme", "evaluation", "scenario"], sort=True):
        ok = g[g["error"] == ""]
        truth = g["truth"].iloc[0]
        hours = ok["fault_free_s"].sum() / 3600.0
        fa_rate = float(ok["false_alarms"].sum() / hours) if hours > 0 else float("nan")
        faulty = truth != NO_FAULT
        det = ok["detection_time"].dropna().astype(float)
        missed = float(ok["detection_time"].isna().mean()) if faulty and len(ok) else float("nan")
        iso = float((ok["isolated"] == truth).mean()) if len(ok) else float("nan")
        out.append({
            "scheme": scheme, "evaluation": evaluation, "scenario": scen, "runs": len(g),
            "errors": int((g["error"] != "").sum()),
            "false_alarm_rate": fa_rate,
            "false_alarm_run_rate": float((ok["false_alarms"] > 0).mean()) if len(ok) else float("nan"),
            "missed_detection_rate": missed,
            "mean_detection_time": float(det.mean()) if faulty and len(det) else float("nan"),
            "p95_detection_time": float(np.percentile(det, 95)) if faulty and len(det) else float("nan"),
            "isolation_rate": iso, "sensors": SENSORS_PER_SCHEME.get(scheme, 0), "cost": COST_PER_SCHEME.get(scheme, 0.0),
            "wrong_isolation_rate": float(np.mean([_single_fault(str(d)) and d != truth for d in ok["isolated"]]))
            if faulty and len(ok) else float("nan"),
            "wrong_decision_run_rate": float(ok["wrong_decision"].astype(bool).mean()) if faulty and len(ok) else float("nan"),
            "mean_candidates": float(ok.loc[ok["detection_time"].notna(), "n_candidates"].mean())
            if faulty and ok["detection_time"].notna().any() else float("nan"),
            "mean_isolation_time": float(ok["isolation_time"].dropna().astype(float).mean())
            if faulty and ok["isolation_time"].notna().any() else float("nan"),
        })
    return df, pd.DataFrame(out)


@contextlib.contextmanager
def _main_hidden():
    """Start worker processes without the user's ``__main__``.

    The spawn start method re-runs the main script in every worker unless it is guarded by
    ``if __name__ == "__main__":``, and it cannot re-run a script read from stdin at all: the workers then die
    and are started again for ever.  The campaign's workers need nothing from ``__main__`` (tasks and faults are
    fdi_symbolic objects), so the main module's file and spec are hidden while the workers start.
    """
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main is not None and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            main.__dict__["__spec__"] = None
        yield
    finally:
        if main is not None:
            main.__dict__.pop("__spec__", None)
            main.__dict__.update(saved)


def _warm(scenarios: Sequence[Scenario], schemes: Sequence[str], evaluations: Sequence[str], Ts: float) -> None:
    """Build in this process what every run needs (setups, compiled loops), so that forked workers inherit it."""
    from .experiments import setup_experiment1, setup_experiment2, setup_robust

    if "hardware+model" in schemes:
        setup_experiment1(Ts).monitor().residuals(np.zeros((2, 3)))
        if set(evaluations) - {"fixed"}:
            for noise in sorted({sc.noise for sc in scenarios}):
                for ev in set(evaluations) - {"fixed"}:
                    setup_robust(Ts, noise_sigma=_commissioned_sigma(noise, Ts)).monitor(ev).run(np.zeros((2, 3)))
    if "model-bank" in schemes:
        setup_experiment2(Ts)
    _c_simulator(ServoParams().validate(), Ts)


def _batches(items: Iterable, size: int) -> Iterator[list]:
    """Lists of *size* consecutive items (the last one shorter), built lazily.

    Examples
    --------
    >>> list(_batches(range(5), 2))
    [[0, 1], [2, 3], [4]]
    """
    it = iter(items)
    while batch := list(itertools.islice(it, size)):
        yield batch


PR_SET_PDEATHSIG = 1          # linux/prctl.h


def _worker_init(parent: int) -> None:
    """First thing in every campaign worker: end with the parent process, however it ends (SIGKILL included).

    On Linux the kernel kills the worker when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); the parent may
    have died before that call, so the parent's pid is checked right after it.  Elsewhere, or when prctl is not
    available, a daemon thread exits the worker as soon as its parent pid changes (the orphan is re-parented).
    """
    if os.getppid() != parent:
        os._exit(1)
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                if os.getppid() != parent:
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass
    threading.Thread(target=_watch_parent, args=(parent,), name="fdi-symbolic-parent-watch", daemon=True).start()


def _watch_parent(parent: int, period: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(period)
    os._exit(1)


def _pool_map(fn: Any, items: Iterable, n: int):
    """``(item, fn(item))`` in order, over *n* worker processes; a worker that dies fails the campaign at once.

    At most ``_IN_FLIGHT_PER_WORKER * n`` items are submitted ahead of the results (items are taken from *items* as
    earlier ones finish); the workers end with this process, however it ends (:func:`_worker_init`).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    # fork where the platform has it: the workers inherit the setups the parent built (_warm), instead of each
    # identifying, calibrating and compiling them again; spawn elsewhere
    method = "fork" if "fork" in mp.get_all_start_methods() and sys.platform.startswith("linux") else "spawn"
    pool = ProcessPoolExecutor(n, mp_context=mp.get_context(method), initializer=_worker_init,
                               initargs=(os.getpid(),))
    it = iter(items)
    pending: deque = deque()

    def submit(count: int) -> None:
        with _main_hidden():     # the executor starts its processes during these submits
            for item in itertools.islice(it, count):
                pending.append((item, pool.submit(fn, item)))

    try:
        submit(_IN_FLIGHT_PER_WORKER * n)
        while pending:
            item, f = pending.popleft()
            out = f.result()
            submit(1)
            yield item, out
    except BrokenProcessPool:
        raise SimulationError("a campaign worker process died (out of memory, or killed); run again with workers=1 "
                              "to see why") from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


_ADDRESS = re.compile(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})\Z")


def _dask_client(scheduler: Any, timeout: float = 5.0):
    """(client, owned): a ``distributed.Client`` as given, or connected to the ``tcp://host:port`` address after
    checking that a Dask scheduler answers there (a short raw probe first: a non-Dask service on the port would
    make the client read garbage as a message length)."""
    from distributed import Client

    if isinstance(scheduler, Client):
        return scheduler, False
    if not isinstance(scheduler, str):
        raise SimulationError(f"scheduler must be None, 'local', a 'tcp://host:port' address or a distributed.Client, "
                              f"got {type(scheduler).__name__}")
    m = _ADDRESS.match(scheduler)
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise SimulationError(f"scheduler address {scheduler!r} is not of the form tcp://host:port")
    _probe_scheduler(m.group(2).strip("[]"), int(m.group(3)), scheduler, timeout)
    try:
        return Client(scheduler, timeout=timeout), True
    except (OSError, TimeoutError) as exc:
        raise SimulationError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None


def _probe_scheduler(host: str, port: int, address: str, timeout: float) -> None:
    """A Dask scheduler greets a new connection with a handshake whose first 8 bytes are its length (small)."""
    import socket
    import struct

    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except TimeoutError:
        raise SimulationError(f"no Dask scheduler answered at {address} within {timeout:g} s") from None
    except OSError as exc:
        raise SimulationError(f"cannot connect to the Dask scheduler at {address}: {exc.strerror or exc}") from None
    if len(head) < 8 or not 0 < struct.unpack("<Q", head)[0] < (1 << 20):
        raise SimulationError(f"the service at {address} is not a Dask scheduler (unexpected greeting {head[:8]!r})")


class _LineProgress:
    """Progress for a log file or pipe: a plain line at every tenth, no carriage-return frames."""

    def __init__(self, total: int, desc: str, stream: Any) -> None:
        self.total, self.desc, self.stream, self.done, self.shown = total, desc, stream, 0, 0

    def update(self, n: int) -> None:
        self.done = min(self.total, self.done + n)
        tenth = self.done * 10 // max(self.total, 1)
        if tenth > self.shown:
            self.shown = tenth
            print(f"{self.desc}: {self.done}/{self.total}", file=self.stream, flush=True)

    def close(self) -> None:
        pass


def _progress_bar(total: int, desc: str) -> Any:
    """tqdm in a terminal or a notebook (a widget), plain lines otherwise."""
    import sys

    if "ipykernel" in sys.modules or sys.stderr.isatty():
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit="run")
    return _LineProgress(total, desc, sys.stderr)


def false_alarm_rates(result: CampaignResult, confidence: float = 0.95) -> Any:
    """Per scheme and evaluation: false alarms, fault-free hours, the rate per hour and its exact (Garwood) Poisson
    confidence interval, over every run of the campaign (fault-free time: after the mask and before any onset).

    Examples
    --------
    >>> res = run_campaign([Scenario("no_fault")], runs=2, duration=6.0, schemes=("triplex-vote",), progress=False,
    ...                    workers=1)
    >>> false_alarm_rates(res)[["scheme", "false_alarms", "hours"]].values.tolist()
    [['triplex-vote', 0, 0.00166...]]
    """
    import pandas as pd
    from scipy.stats import chi2

    if not isinstance(result, CampaignResult):
        raise SimulationError(f"result must be a CampaignResult, got {type(result).__name__}")
    if not 0 < confidence < 1:
        raise SimulationError(f"confidence must be in (0, 1), got {confidence!r}")
    a = 1 - confidence
    out = []
    df = result.runs[result.runs["error"] == ""]
    for (scheme, evaluation), g in df.groupby(["scheme", "evaluation"], sort=True):
        k = int(g["false_alarms"].sum())
        hours = float(g["fault_free_s"].sum()) / 3600.0
        lo = 0.0 if k == 0 else chi2.ppf(a / 2, 2 * k) / 2
        hi = chi2.ppf(1 - a / 2, 2 * k + 2) / 2
        out.append({"scheme": scheme, "evaluation": evaluation, "false_alarms": k, "hours": hours,
                    "rate_per_hour": k / hours if hours else float("nan"),
                    "ci_low": lo / hours if hours else float("nan"), "ci_high": hi / hours if hours else float("nan")})
    return pd.DataFrame(out)


def late_scenarios(scenarios: Sequence[Scenario], duration: float) -> list[tuple[str, float]]:
    """``(name, latest onset)`` of the scenarios whose fault onsets (nominal onset + ``onset_spread``) can fall at or
    after the end of a run of *duration* seconds: those faults could not be seen at all.

    Examples
    --------
    >>> from fdi_symbolic.servo import SensorOffset
    >>> late_scenarios([Scenario("tacho", (SensorOffset("tacho", 5.0, 15.0),))], duration=10.0)
    [('tacho', 18.0)]
    """
    out = []
    for sc in scenarios:
        if sc.faults:
            latest = max(float(f.t0) for f in sc.faults) + float(sc.onset_spread)
            if latest >= duration:
                out.append((sc.name, latest))
    return out


#: the scheme of a campaign on an engineer's own model: its structured residuals
MODEL_SCHEME = "structured-residuals"


def _signals_over(names: Sequence[str], given: Any, t: np.ndarray, what: str) -> np.ndarray:
    """An (N, len(names)) array from *given* (an array, or a function of the time vector); zeros for None."""
    if given is None:
        return np.zeros((len(t), len(names)))
    U = given(t) if callable(given) else given
    try:
        return np.asarray(U, dtype=float).reshape(len(t), len(names))
    except (TypeError, ValueError):
        raise SimulationError(f"{what} must give an ({len(t)}, {len(names)}) array of {list(names)} (an array, or a "
                              "function of the time vector)") from None


def _model_run(model: Any, mon: Any, scenario: Scenario, run: int, seed: int, duration: float, inputs: Any,
               disturbances: Any) -> dict:
    """One run of one scenario on the model's own plant (simulate_model), through its monitor."""
    from .plant import simulate_model

    rng = np.random.default_rng(seed)
    dt = rng.uniform(-scenario.onset_spread, scenario.onset_spread) if scenario.faults else 0.0
    faults = tuple(_shift(f, dt) for f in scenario.faults)
    e = scenario.model_error
    params = {k: v * float(rng.uniform(1 - e, 1 + e)) for k, v in model.nominal.items()} if e > 0 else None
    Ts = mon.Ts
    t = np.arange(int(round(duration / Ts))) * Ts
    base = {"scenario": scenario.name, "run": run, "seed": seed, "truth": scenario.truth,
            "onset": (faults[0].t0 if faults else None), "size": scenario.size, "scheme": MODEL_SCHEME,
            "evaluation": "fixed", "error": ""}
    try:
        noise = {k: v * scenario.noise for k, v in model.noise.items()}
        rec = simulate_model(model, _signals_over(model.inputs, inputs, t, "inputs"), Ts, faults, noise,
                             _signals_over(model.disturbances, disturbances, t, "disturbances"), seed, params)
        res = mon.run(rec)
        _check_samples(res)
        pre, post = _peaks(res, mon.mask)
    except Exception as exc:  # a failing scenario is reported, not dropped
        return {**base, "error": f"{type(exc).__name__}: {exc}"}
    onset = rec.fault_onset if rec.fault_onset is not None else duration
    return {**base, "fault_free_s": max(0.0, onset - mon.mask), **_result_row(res, scenario.truth, pre, post)}


def _check_size(per: int, n_scenarios: int, duration: float, Ts: float) -> int:
    """Refuse a campaign beyond MAX_RUN_SAMPLES or MAX_CAMPAIGN_SAMPLES before any work; the samples of one run."""
    total = per * n_scenarios
    samples = int(round(duration / Ts))
    if samples > MAX_RUN_SAMPLES:
        raise SimulationError(f"a run of {duration:g} s at Ts = {Ts:g} s has {samples} samples, above the limit of "
                              f"{MAX_RUN_SAMPLES} (evaluate.MAX_RUN_SAMPLES: about {WORKER_BYTES_PER_SAMPLE} bytes per "
                              "sample in memory); shorten the duration or lengthen Ts")
    if total * samples > MAX_CAMPAIGN_SAMPLES:
        raise SimulationError(f"{total} runs of {samples} samples ({total * samples:.3g} samples) are above the limit "
                              f"of {MAX_CAMPAIGN_SAMPLES:.0e} samples per campaign (evaluate.MAX_CAMPAIGN_SAMPLES: "
                              "about a week of one core); fewer or shorter runs")
    return samples


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _available_memory() -> int | None:
    """Bytes of memory available to new processes (MemAvailable on Linux), or None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def campaign_workers(workers: int | None, samples_per_run: int) -> tuple[int, str]:
    """Local worker processes for a campaign: *workers* (default: all cores), at most the cores and as many as the
    available memory holds (``WORKER_BASE_BYTES`` + ``WORKER_BYTES_PER_SAMPLE`` per sample of a run, within 80 % of
    the available memory); and a note when the request was lowered ("" otherwise).

    Examples
    --------
    >>> n, note = campaign_workers(1, 30_000)
    >>> n, note
    (1, '')
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SimulationError(f"workers must be a positive integer, got {workers!r}")
    cores = _cores()
    want = cores if workers is None else workers
    per_worker = WORKER_BASE_BYTES + WORKER_BYTES_PER_SAMPLE * max(0, int(samples_per_run))
    avail = _available_memory()
    by_memory = max(1, int(0.8 * avail) // per_worker) if avail is not None else want
    n = max(1, min(want, cores, by_memory))
    if workers is None or n >= workers:
        return n, ""
    why = []
    if n == cores and workers > cores:
        why.append(f"{cores} cores")
    if n == by_memory and avail is not None:
        why.append(f"{avail / 2**30:.1f} GiB of available memory at about {per_worker / 2**20:.0f} MiB per worker")
    return n, f"workers = {workers} lowered to {n} ({' and '.join(why)})"


def _check_campaign(scenarios: Any, runs: Any, seed: Any) -> list[Scenario]:
    """The checks every campaign makes of its scenarios, run count and seed; the scenarios as a list."""
    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
        raise SimulationError("scenarios must be a non-empty sequence of Scenario")
    if len({s.name for s in scenarios}) != len(scenarios):
        raise SimulationError("scenario names must be unique")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SimulationError(f"runs must be a positive integer, got {runs!r}")
    total = max(1, math.ceil(runs / len(scenarios))) * len(scenarios)
    if total > MAX_CAMPAIGN_RUNS:
        raise SimulationError(f"runs = {runs} ({total} over {len(scenarios)} scenario(s)) is above the limit of "
                              f"{MAX_CAMPAIGN_RUNS} runs per campaign (evaluate.MAX_CAMPAIGN_RUNS: every run's result "
                              "rows are held in memory); split the campaign over seeds")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimulationError(f"seed must be an integer >= 0, got {seed!r}")
    return scenarios


def _refuse_late(scenarios: Sequence[Scenario], duration: float) -> None:
    late = late_scenarios(scenarios, duration)
    if late:
        raise SimulationError(f"fault onsets after the end of the {float(duration):g} s run (onset + spread): "
                              + ", ".join(f"{n} (up to {t:g} s)" for n, t in late)
                              + "; lengthen the duration or move the onsets, or every such fault counts as missed")


def run_model_campaign(model: Any, scenarios: Sequence[Scenario], runs: int = 100, seed: int = 0,
                       duration: float | None = None, inputs: Any = None, disturbances: Any = None,
                       thresholds: Any = None, margin: float = 1.5, progress: bool = True) -> CampaignResult:
    """A Monte-Carlo campaign on an engineer's own model: its default design (the model file's ``[design]``, residuals
    in the units of the faults they read), realized at the model's ``[runtime] Ts``, with its ``[runtime] mask``,
    run on :func:`~fdi_symbolic.plant.simulate_model` records of every scenario.

    Each run draws the fault onsets within ``+-onset_spread``, every parameter with a nominal value within
    ``+-model_error`` of it (a plant that differs from the design model), and sensor noise of ``noise`` times the
    model's declared ``[signals] noise``.  Thresholds are *thresholds*, or ``margin`` times the largest fault-free
    residual of a nominal run (seed 0 of the campaign's seed stream, as in the paper's experiment 1).  The runs are
    simulated in this process (a linear plant simulates a 20-minute run in milliseconds).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> from fdi_symbolic.injection import SensorOffset
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> res = run_model_campaign(m, [Scenario("h3_1cm", (SensorOffset("h3", 0.01, 600.0),), onset_spread=60.0)],
    ...                          runs=2, duration=1200.0, progress=False)
    >>> res.summary[["scenario", "missed_detection_rate", "isolation_rate"]].values.tolist()
    [['h3_1cm', 0.0, 1.0]]
    """
    from .design import design_structured_residuals
    from .model import TransferMatrixModel
    from .monitor import ResidualMonitor
    from .plant import simulate_model
    from .realize import realize
    from .thresholds import calibrate_thresholds

    if not isinstance(model, TransferMatrixModel):
        raise SimulationError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    scenarios = _check_campaign(scenarios, runs, seed)
    opts = model.design_options()
    filt = realize(design_structured_residuals(model, **opts), params=model.nominal)
    mask = ResidualMonitor(filt, 1.0).mask          # the model's [runtime] mask, or the error that asks for one
    if duration is None:
        raise SimulationError("duration: give the seconds of each run")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (mask < duration <= 1e7):
        raise SimulationError(f"duration must be a number of seconds above the {mask:g} s mask, got {duration!r}")
    _refuse_late(scenarios, duration)
    per = max(1, math.ceil(runs / len(scenarios)))
    _check_size(per, len(scenarios), float(duration), float(filt.Ts))
    if thresholds is None:
        t = np.arange(int(round(duration / filt.Ts))) * filt.Ts
        cal = simulate_model(model, _signals_over(model.inputs, inputs, t, "inputs"), filt.Ts, (), dict(model.noise),
                             _signals_over(model.disturbances, disturbances, t, "disturbances"),
                             _seed(seed, "calibration", 0))
        thresholds = calibrate_thresholds(filt, [cal], margin=margin)
    mon = ResidualMonitor(filt, thresholds)
    bar = _progress_bar(per * len(scenarios), "campaign runs") if progress else None
    rows = []
    for sc in scenarios:
        for r in range(per):
            rows.append(_model_run(model, mon, sc, r, _seed(seed, sc.name, r), float(duration), inputs, disturbances))
            if bar:
                bar.update(1)
    if bar:
        bar.close()
    df, summary = _summarize(rows, duration)
    return CampaignResult(df, summary, {"runs_per_scenario": per, "runs_requested": runs,
                                        "runs_total": per * len(scenarios), "seed": seed, "duration": duration,
                                        "schemes": [MODEL_SCHEME], "scenarios": [s.name for s in scenarios],
                                        "model": model.name, "thresholds": np.asarray(thresholds).tolist()})


def run_campaign(scenarios: Sequence[Scenario] | None = None, schemes: Sequence[str] = SCHEMES, runs: int = 100,
                 seed: int = 0, duration: float = 30.0, scheduler: str | Any | None = None, progress: bool = True,
                 workers: int | None = None, Ts: float = 0.001,
                 evaluations: Sequence[str] = ("fixed", "fixed-robust", "adaptive"), model: Any = None,
                 **model_options: Any) -> CampaignResult:
    """Monte-Carlo campaign: *runs* runs in total, spread evenly over the scenarios, each run seen by every scheme.

    Parameters
    ----------
    scenarios : sequence of Scenario, optional
        Default :func:`default_scenarios`.
    schemes : subset of ``("hardware+model", "model-bank", "triplex-vote")``
    runs : int
        Total number of runs (at least one per scenario).
    seed : int
        Base seed: the same seed gives an identical table, locally or on a cluster.
    duration, Ts : float
    scheduler : None, "local", a ``tcp://host:port`` address or a ``distributed.Client``
        ``None``/``"local"``: a process pool over *workers* cores (default all).
    progress : bool
        A tqdm progress bar.
    evaluations : subset of ``("fixed", "fixed-robust", "adaptive")``
        How the hardware+model scheme evaluates its residuals (see :func:`~fdi_symbolic.experiments.experiment1`);
        each is a row of the summary (column ``evaluation``).  The other schemes have their own thresholds
        (``evaluation = "fixed"``).
    model : TransferMatrixModel, optional
        A campaign on this model's own plant instead of the servo: :func:`run_model_campaign` (with
        *model_options*: ``inputs``, ``disturbances``, ``thresholds``, ``margin``).

    Examples
    --------
    >>> res = run_campaign([Scenario("no_fault")], runs=1, duration=6.0, progress=False, workers=1)
    >>> list(zip(res.summary.scheme, res.summary.evaluation))       # doctest: +NORMALIZE_WHITESPACE
    [('hardware+model', 'adaptive'), ('hardware+model', 'fixed'), ('hardware+model', 'fixed-robust'),
     ('model-bank', 'fixed'), ('triplex-vote', 'fixed')]
    """
    if model is not None:              # an engineer's own plant: its structured residuals on simulate_model records
        if scenarios is None:
            raise SimulationError("a campaign on a model needs its scenarios (the servo's default ones name its sensors)")
        return run_model_campaign(model, scenarios, runs=runs, seed=seed, duration=duration, progress=progress,
                                  **model_options)
    if model_options:
        raise SimulationError(f"unexpected arguments {sorted(model_options)} (they belong to a campaign on a model=)")
    scenarios = _check_campaign(default_scenarios() if scenarios is None else scenarios, runs, seed)
    schemes = tuple(schemes)
    evaluations = tuple(evaluations) if not isinstance(evaluations, str) else (evaluations,)
    bad_ev = [e for e in evaluations if e not in EVALUATIONS]
    if bad_ev or not evaluations:
        raise SimulationError(f"unknown evaluations {bad_ev}; expected a subset of {list(EVALUATIONS)}")
    bad = [s for s in schemes if s not in SCHEMES]
    if bad or not schemes:
        raise SimulationError(f"unknown schemes {bad}; expected a subset of {list(SCHEMES)}")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (3.0 < duration <= MAX_DURATION):
        raise SimulationError(f"duration must be a number of seconds above the 3 s mask and at most {MAX_DURATION:g}, "
                              f"got {duration!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SimulationError(f"workers must be a positive integer, got {workers!r}")
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (1e-5 <= Ts <= 0.1):
        raise SimulationError(f"Ts must be a sample time in 1e-5 ... 0.1 s, got {Ts!r}")
    _refuse_late(scenarios, duration)
    per = max(1, math.ceil(runs / len(scenarios)))
    samples = _check_size(per, len(scenarios), float(duration), float(Ts))
    total = per * len(scenarios)
    # built as the pool takes them, never all at once
    tasks = ((sc, r, _seed(seed, sc.name, r), float(duration), float(Ts), schemes, evaluations)
             for sc in scenarios for r in range(per))
    chunks = _batches(tasks, _CHUNK)
    n_chunks = math.ceil(total / _CHUNK)
    rows: list[dict] = []
    local = scheduler is None or scheduler == "local"
    n = 1
    if local:
        n, note = campaign_workers(workers, samples)
        if note:
            warnings.warn(note, CampaignWarning, stacklevel=2)
        n = min(n, n_chunks)
    client, own = (None, False) if local else _dask_client(scheduler)
    bar = None
    if progress:
        bar = _progress_bar(total, "campaign runs")
    if local:
        if n == 1:
            for ch in chunks:
                rows.extend(_run_chunk(ch, blas_threads=None))
                if bar:
                    bar.update(len(ch))
        else:
            _warm(scenarios, schemes, evaluations, float(Ts))
            for ch, out in _pool_map(_run_chunk, chunks, n):
                rows.extend(out)
                if bar:
                    bar.update(len(ch))
    else:
        try:
            from distributed import as_completed

            window = max(64, _IN_FLIGHT_PER_WORKER * len(client.scheduler_info().get("workers", {})))
            sizes = {}
            first = []
            for ch in itertools.islice(chunks, window):
                fut = client.submit(_run_chunk, ch, pure=False)
                sizes[fut.key] = len(ch)
                first.append(fut)
            pending = as_completed(first)
            for fut in pending:
                rows.extend(fut.result())
                if bar:
                    bar.update(sizes.pop(fut.key))
                nxt = next(chunks, None)
                if nxt is not None:
                    new = client.submit(_run_chunk, nxt, pure=False)
                    sizes[new.key] = len(nxt)
                    pending.add(new)
        finally:
            if own:
                client.close()
    if bar:
        bar.close()
    df, summary = _summarize(rows, duration)
    return CampaignResult(df, summary, {"runs_per_scenario": per, "runs_requested": runs,
                                        "runs_total": per * len(scenarios), "seed": seed, "duration": duration,
                                        "schemes": list(schemes), "scenarios": [s.name for s in scenarios]})
