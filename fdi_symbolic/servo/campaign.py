"""The servo rig's campaign: hardware against analytical redundancy (the paper's question, answered with numbers).

Schemes, all on the same simulated runs:

* ``"hardware+model"`` — paper experiment 1: encoder + tachogenerator with the model (3 structured residuals),
* ``"model-bank"`` — paper experiment 2: tachogenerator only, with a bank of two models,
* ``"triplex-vote"`` — pure hardware redundancy: three identical tachogenerators, 2-out-of-3 voting.

Scenarios vary the fault type and size, its onset, the noise level and the model error (the plant's mechanical
parameters and tacho gain away from the identified design model).  :func:`run_campaign` runs them locally on all
cores or on a Dask cluster and returns per-run rows and a per-(scheme, scenario) summary with the paper's quality
factors: false alarms per hour, missed detections, mean and 95th-percentile detection time, correct isolation,
and the number of sensors; its tables and figures in ms and rpm (:data:`SERVO_LABELS`).

This module owns the servo's schemes, scenarios (:class:`ServoScenario`, :func:`default_scenarios`,
:func:`robust_scenarios`), triplex voting, commissioning and one servo run (``_run_task``).  It may import the
generic campaign (:mod:`fdi_symbolic.campaign`), the servo's plant and experiments and the layers below them; the
generic campaign never imports it.

Examples
--------
>>> res = run_campaign([ServoScenario("no_fault")], runs=2, duration=10.0, progress=False, workers=1)
>>> res.summary[["scheme", "false_alarm_rate"]].to_dict("records")[0]
{'scheme': 'hardware+model', 'false_alarm_rate': 0.0}
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..campaign import (
    CampaignLabels,
    CampaignResult,
    _check_campaign,
    _check_samples,
    _check_size,
    _peaks,
    _refuse_late,
    _result_row,
    _seed,
    _shift,
    _summarize,
    _true_size,
    run_model_campaign,
    run_tasks,
)
from ..campaign import Scenario as _Scenario
from ..errors import SimulationError
from ..injection import GENERIC_FAULTS, ActuatorGain, ActuatorOffset
from ..numerics import check_sample_time
from ..robust import EVALUATIONS
from ..signature import NO_FAULT
from ..thresholds import after_mask
from .plant import (
    FAULT_TYPES,
    MagneticDisturbance,
    SensorDrift,
    SensorDropout,
    SensorGain,
    SensorOffset,
    SensorStuck,
    ServoParams,
    _c_simulator,
    encoder,
    magnetic_field,
    simulate_many,
    speed,
    tacho,
)

__all__ = ["ServoScenario", "default_scenarios", "robust_scenarios", "run_campaign", "scenario_class",
           "SCHEMES", "SENSORS_PER_SCHEME", "COST_PER_SCHEME", "SERVO_LABELS", "servo_labels", "MAX_DURATION"]


@dataclass(frozen=True)
class ServoScenario(_Scenario):
    """One Monte-Carlo scenario of the servo campaign: a :class:`~fdi_symbolic.campaign.Scenario` with the servo's
    faults (a magnetic field too), its reference profile and tacho gain error.

    Parameters
    ----------
    name : str
        The scenario's name (non-empty, unique within a campaign; :func:`scenario_class` reads its class from it).
    faults : tuple of fault objects
        The faults injected (none: fault-free); their ``t0`` is the nominal onset, runs draw it within
        +-``onset_spread``.
    model_error : float
        Relative spread of the plant's J, b and k away from the design model (0.1 = +-10 %), and of the tacho gain
        unless *tacho_error* is given.
    noise : float
        Factor on the tachogenerator noise.
    onset_spread : float
        Seconds: each run moves the onset uniformly within +-onset_spread.
    reference : None, a speed in rpm, or ((t, rpm), ...) breakpoints
        The speed reference (None: the simulator's own); breakpoints are interpolated linearly, a repeated time is
        a step.
    tacho_error : float, optional
        Relative spread of the tacho gain (default: *model_error*).
    declared_box : bool, keyword only
        Only False: the servo's campaign spreads its plant by *model_error* (a declared box is for
        :func:`fdi_symbolic.campaign.run_model_campaign`).

    Examples
    --------
    >>> from fdi_symbolic.servo import SensorOffset
    >>> ServoScenario("tacho", (SensorOffset("tacho", 5.0, 15.0),)).truth
    'f_y2'
    """

    reference: Any = None
    tacho_error: float | None = None
    fault_types: ClassVar[tuple] = FAULT_TYPES + GENERIC_FAULTS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.declared_box:
            raise SimulationError(f"scenario {self.name!r}: declared_box is for campaigns on a model file "
                                  "(run_campaign(model=...)); the servo's campaign spreads its plant by model_error")
        te = self.tacho_error
        if te is not None and (isinstance(te, bool) or not isinstance(te, (int, float)) or not 0 <= te < 0.5):
            raise SimulationError(f"scenario {self.name!r}: tacho_error = {te!r} must be a number in [0, 0.5)")
        object.__setattr__(self, "reference", _check_reference(self.reference, self.name))


SCHEMES = ("hardware+model", "model-bank", "triplex-vote")
#: longest run the servo campaign simulates, in seconds (an hour at 1 ms is 3.6 million samples per run)
MAX_DURATION = 3600.0
SENSORS_PER_SCHEME = {"hardware+model": 2, "model-bank": 1, "triplex-vote": 3}
# relative sensor cost (a tachogenerator = 1; an optical incremental encoder = 1.5): an assumption, stated
COST_PER_SCHEME = {"hardware+model": 2.5, "model-bank": 1.0, "triplex-vote": 3.0}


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


#: steps and ramps between 10 and 50 rpm (the profile of :func:`robust_scenarios`)
#: an onset inside the profile's 10 rpm phase (6-9 s)
LOW_SPEED_ONSET = 6.5


STEP_RAMP_PROFILE = ((0.0, 30.0), (6.0, 30.0), (6.0, 10.0), (9.0, 10.0), (12.0, 50.0), (16.0, 50.0), (16.0, 20.0),
                     (22.0, 40.0), (1e9, 40.0))


def robust_scenarios() -> list[ServoScenario]:
    """The robust campaign: plants inside the declared set of ``models/servo_physical.toml`` (J, b, k +-10 %,
    tacho gain +-1 %), the 10-50 rpm step and ramp profile, noise x1 and x2 (sigma estimated at commissioning).

    Examples
    --------
    >>> [s.name for s in robust_scenarios()][:2]
    ['robust_no_fault', 'robust_no_fault_noise2']
    """
    kw: dict[str, Any] = dict(model_error=0.1, tacho_error=0.01, reference=STEP_RAMP_PROFILE)
    t0 = 15.0
    return [
        ServoScenario("robust_no_fault", **kw), ServoScenario("robust_no_fault_noise2", noise=2.0, **kw),
        ServoScenario("robust_tacho_offset_30rpm", (SensorOffset("tacho", 30.0, t0),), **kw),
        ServoScenario("robust_tacho_offset_10rpm", (SensorOffset("tacho", 10.0, t0),), **kw),
        ServoScenario("robust_tacho_offset_5rpm", (SensorOffset("tacho", 5.0, t0),), **kw),
        ServoScenario("robust_encoder_offset_30rpm", (SensorOffset("encoder", 30.0, t0),), **kw),
        ServoScenario("robust_encoder_offset_5rpm", (SensorOffset("encoder", 5.0, t0),), **kw),
        ServoScenario("robust_actuator_gain_0.5", (ActuatorGain(0.5, t0),), **kw),
        ServoScenario("robust_actuator_gain_0.6", (ActuatorGain(0.6, t0),), **kw),
        # the profile is at 10 rpm from 6 s to 9 s: a gain loss there moves u, and so the residuals, least
        ServoScenario("robust_actuator_gain_0.6_low_speed", (ActuatorGain(0.6, LOW_SPEED_ONSET),), **kw),
        ServoScenario("robust_tacho_offset_30rpm_noise2", (SensorOffset("tacho", 30.0, t0),), noise=2.0, **kw),
    ]


def default_scenarios() -> list[ServoScenario]:
    """The default campaign: fault types and sizes, noise levels and model errors.

    Examples
    --------
    >>> len(default_scenarios())
    16
    """
    t0 = 15.0
    sc = [ServoScenario("no_fault"), ServoScenario("no_fault_noise2", noise=2.0),
          ServoScenario("no_fault_model10", model_error=0.1), ServoScenario("no_fault_model20", model_error=0.2)]
    for size in (2.0, 5.0, 10.0):
        sc.append(ServoScenario(f"tacho_offset_{size:g}rpm", (SensorOffset("tacho", size, t0),)))
    sc += [
        ServoScenario("tacho_offset_5rpm_model10", (SensorOffset("tacho", 5.0, t0),), model_error=0.1),
        ServoScenario("tacho_drift_1rpm_s", (SensorDrift("tacho", 1.0, t0),)),
        ServoScenario("tacho_gain_1.25", (SensorGain("tacho", 1.25, t0),)),
        ServoScenario("tacho_stuck", (SensorStuck("tacho", t0),)),
        ServoScenario("tacho_dropout", (SensorDropout("tacho", t0),)),
        ServoScenario("encoder_offset_5rpm", (SensorOffset("encoder", 5.0, t0),)),
        ServoScenario("actuator_gain_0.8", (ActuatorGain(0.8, t0),)),
        ServoScenario("actuator_offset_5rpm", (ActuatorOffset(5.0, t0),)),
        ServoScenario("magnetic_5rpm", (MagneticDisturbance(5.0, t0),)),
    ]
    return sc


def _triplex(rec: Any, seed: int, faults: Sequence[Any], mask: float, threshold: float, noise: float,
             p: ServoParams) -> tuple[Any, float, float]:
    """Three tachos (the first is the loop's, with the faults); 2-out-of-3 voting against the median.

    Faults act on tacho 1 only, except a magnetic field, which acts on all three (identical sensors, one field).
    """
    rng = np.random.default_rng(seed ^ 0x5EED)
    n = len(rec.t)
    extra = [speed(rec) + rng.standard_normal(n) * p.tacho_noise * noise for _ in range(2)]
    mag = next((f for f in faults if isinstance(f, MagneticDisturbance)), None)
    if mag is not None:
        field_ = magnetic_field(rec.t, mag.size, mag.t0)
        extra = [e + field_ for e in extra]
    a, b, c = tacho(rec), extra[0], extra[1]
    med = np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))      # the median of three, elementwise
    dev = np.abs(np.column_stack([a, b, c]) - med[:, None])
    flags = (dev > threshold) & after_mask(n, rec.Ts, mask)[:, None]
    single = flags.sum(axis=1) == 1
    labels = [NO_FAULT, "f_y2", "unknown"]
    codes = np.where(~flags.any(axis=1), 0, np.where(single & flags[:, 0], 1, 2)).astype(np.intp)
    decisions = np.array(labels, dtype=object)[codes]
    from ..monitor import summarize

    res = summarize(rec.t, dev, flags.astype(np.int8), decisions, np.ones(n, bool), rec.fault_onset,
                    np.full(3, threshold), rec, coded=(codes, labels))
    onset = rec.fault_onset
    pre = rec.t < (onset if onset is not None else np.inf)
    pre &= after_mask(n, rec.Ts, mask)
    post = (rec.t >= onset) if onset is not None else np.zeros(n, bool)
    pre_peak = float(np.max(dev[pre]) / threshold) if pre.any() else 0.0
    post_peak = float(np.max(dev[post]) / threshold) if post.any() else 0.0
    return res, pre_peak, post_peak


def _draw_plant(rng: np.random.Generator, p: ServoParams, scenario: _Scenario) -> tuple[ServoParams, float]:
    """The run's plant (J, b, k within +-model_error of *p*) and tacho gain (within +-tacho_error, default
    +-model_error); *p* and 1.0 without model error."""
    e = scenario.model_error
    plant, gain = p, 1.0
    tacho_error = getattr(scenario, "tacho_error", None)      # a generic Scenario has none
    if e > 0 or tacho_error:
        fJ, fb, fk, fg = rng.uniform(1 - e, 1 + e, size=4)
        plant = dataclasses.replace(p, J=p.J * fJ, b=p.b * fb, k=p.k * fk)
        gain = float(fg)
        if tacho_error is not None:     # the same draw, scaled to the tacho's own spread
            te = tacho_error
            gain = 1.0 + (fg - 1.0) / e * te if e > 0 else float(rng.uniform(1 - te, 1 + te))
    return plant, gain


def _run_task(task: tuple) -> list[dict]:
    """One run of one scenario for every scheme (executed in a worker process or on a Dask worker)."""
    scenario, run, seed, duration, Ts, schemes, evaluations = task
    from .experiments import setup_experiment1, setup_experiment2, setup_robust

    rng = np.random.default_rng(seed)
    dt = rng.uniform(-scenario.onset_spread, scenario.onset_spread) if scenario.faults else 0.0
    faults = tuple(_shift(f, dt) for f in scenario.faults)
    p = ServoParams()
    plant, gain = _draw_plant(rng, p, scenario)
    rows = []
    base = {"scenario": scenario.name, "run": run, "seed": seed, "truth": scenario.truth,
            "onset": (faults[0].t0 if faults else None), "size": scenario.size}
    try:
        rec = simulate_many(1, duration, Ts, [faults], [seed], p,
                            reference=_reference_function(getattr(scenario, "reference", None)),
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
            row.update(_result_row(res, scenario.truth, pre, post, _true_size(scenario)))
        except Exception as exc:
            row["error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
    return rows


# 2-out-of-3 voting threshold on |tacho_i - median| in rpm: 1.5 x the largest fault-free deviation seen on this
# simulation's 0.2 rpm tacho noise (about 1 rpm)
_TRIPLEX_THRESHOLD = 1.5


@functools.lru_cache(maxsize=8)
def _commissioned_sigma(noise: float, Ts: float) -> tuple[float, float]:
    """Sensor noise estimated from a fault-free commissioning run at this noise level (steps between 20 and 40 rpm)."""
    from ..thresholds import estimate_noise

    rec = simulate_many(1, 20.0, Ts, [()], [777], ServoParams(), reference=_Profile(
        np.array([0.0, 10.0, 10.0, 1e9]), np.array([20.0, 20.0, 40.0, 40.0])), noise_scales=[noise])[0]
    live = after_mask(len(rec.t), rec.Ts, 3.0)
    sig = estimate_noise(np.column_stack([encoder(rec)[live], tacho(rec)[live]]))
    return float(sig[0]), float(sig[1])


def scenario_class(name: str) -> str:
    """The class of a scenario, from its name: fault-free, model error, tacho, encoder, actuator or magnetic faults.

    Parameters
    ----------
    name : str
        The scenario's name (a ``robust_`` prefix is ignored).

    Returns
    -------
    str
        ``"fault-free"``, ``"model error"``, ``"tacho faults"``, ``"encoder faults"``, ``"actuator faults"``,
        ``"magnetic field"`` or ``"other"``.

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


#: the servo campaign's tables and figures: times in ms, the detection time against the tacho offset in rpm (the
#: tacho offsets without a model-error class or extra noise in their names), scenario classes from the names
#: (:func:`scenario_class`); :func:`servo_labels` titles the size figure with the plants those scenarios run on
SERVO_LABELS = CampaignLabels(time_unit="ms", time_scale=1e3, size_label="tacho offset [rpm]", sized="tacho_offset_",
                              unsized="model|noise", scenario_class=scenario_class)


def servo_labels(scenarios: Sequence[ServoScenario]) -> CampaignLabels:
    """:data:`SERVO_LABELS`, the size figure titled with the conditions its scenarios run under (the spread of J, b
    and k, of the tacho gain, the noise).

    Parameters
    ----------
    scenarios : sequence of ServoScenario
        The campaign's scenarios.

    Returns
    -------
    CampaignLabels

    Examples
    --------
    >>> servo_labels(default_scenarios()).sized_title, servo_labels(robust_scenarios()).sized_title
    (' (tacho offsets, no model error)', ' (tacho offsets; J, b, k ±10 %, tacho gain ±1 %)')
    """
    lab = SERVO_LABELS
    sized = [sc for sc in scenarios if re.search(lab.sized, sc.name) and not re.search(lab.unsized, sc.name)]
    if not sized:
        return lab

    def spread(values: set) -> str:
        return " ... ".join(f"±{100 * v:g} %" for v in sorted({min(values), max(values)}))

    plant = {sc.model_error for sc in sized}
    tacho = {sc.model_error if sc.tacho_error is None else sc.tacho_error for sc in sized}
    noise = {sc.noise for sc in sized}
    said = [] if plant == {0.0} else [f"J, b, k {spread(plant)}"]
    said += [] if tacho == {0.0} else [f"tacho gain {spread(tacho)}"]
    said += [] if noise == {1.0} else ["noise " + " ... ".join(f"x{v:g}" for v in sorted({min(noise), max(noise)}))]
    title = " (tacho offsets, no model error)" if not said else f" (tacho offsets; {', '.join(said)})"
    return dataclasses.replace(lab, sized_title=title)


def _warm(scenarios: Sequence[ServoScenario], schemes: Sequence[str], evaluations: Sequence[str], Ts: float) -> None:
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


def run_campaign(scenarios: Sequence[ServoScenario] | None = None, schemes: Sequence[str] = SCHEMES, runs: int = 100,
                 seed: int = 0, duration: float | None = None, scheduler: str | Any | None = None,
                 progress: bool = True, workers: int | None = None, Ts: float = 0.001,
                 evaluations: Sequence[str] | None = None, model: Any = None,
                 **model_options: Any) -> CampaignResult:
    """Monte-Carlo campaign: *runs* runs in total, spread evenly over the scenarios, each run seen by every scheme.

    Parameters
    ----------
    scenarios : sequence of ServoScenario, optional
        Default :func:`default_scenarios`.
    schemes : subset of ``("hardware+model", "model-bank", "triplex-vote")``
        The FDI schemes every run is seen by (default all three).
    runs : int
        Total number of runs (at least one per scenario).
    seed : int
        Base seed: the same seed gives an identical table, locally or on a cluster.
    duration, Ts : float
        Seconds of each run (above the 3 s mask, at most ``MAX_DURATION``; default 30; with *model*: its
        ``[campaign] duration``, else 20 of its masks) and the sample time
        (:func:`~fdi_symbolic.numerics.check_sample_time`; default 0.001; a *model* runs at its ``[runtime] Ts``).
    scheduler : None, "local", a ``tcp://host:port`` address or a ``distributed.Client``
        ``None``/``"local"``: a process pool over *workers* cores (default all).
    progress : bool
        A tqdm progress bar.
    workers : int, optional
        Local worker processes (default: all cores), lowered to what the cores and memory hold.
    evaluations : subset of ``("fixed", "fixed-robust", "adaptive", "cusum")``, optional
        How the hardware+model scheme evaluates its residuals (see :func:`~fdi_symbolic.servo.experiments.experiment1`);
        each is a row of the summary (column ``evaluation``).  The other schemes have their own thresholds
        (``evaluation = "fixed"``).  Default: all four (with *model*: all four where it declares its uncertainty
        and sensor noise, else ``fixed``; :mod:`fdi_symbolic.robust`).
    model : TransferMatrixModel, optional
        A campaign on this model's own plant instead of the servo: :func:`run_model_campaign` (with
        *model_options*: ``inputs``, ``disturbances``, ``thresholds``, ``margin``, ``mask``, ``input_range``).
    **model_options : Any
        Keyword arguments of :func:`run_model_campaign`, with *model* only (refused without it).

    Returns
    -------
    CampaignResult

    Examples
    --------
    >>> res = run_campaign([ServoScenario("no_fault")], runs=1, duration=6.0, progress=False, workers=1)
    >>> list(zip(res.summary.scheme, res.summary.evaluation))       # doctest: +NORMALIZE_WHITESPACE
    [('hardware+model', 'adaptive'), ('hardware+model', 'cusum'), ('hardware+model', 'fixed'),
     ('hardware+model', 'fixed-robust'), ('model-bank', 'fixed'), ('triplex-vote', 'fixed')]
    """
    if model is not None:              # an engineer's own plant: its structured residuals on simulate_model records
        if scenarios is None:
            raise SimulationError("a campaign on a model needs its scenarios (the servo's default ones name its sensors)")
        return run_model_campaign(model, scenarios, runs=runs, seed=seed, duration=duration, progress=progress,
                                  evaluations=evaluations, **model_options)
    if model_options:
        raise SimulationError(f"unexpected arguments {sorted(model_options)} (they belong to a campaign on a model=)")
    duration = 30.0 if duration is None else duration
    evaluations = EVALUATIONS if evaluations is None else evaluations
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
    check_sample_time(Ts)
    _refuse_late(scenarios, duration)
    per = max(1, math.ceil(runs / len(scenarios)))
    samples = _check_size(per, len(scenarios), float(duration), float(Ts))
    # built as the workers take them, never all at once
    tasks = ((sc, r, _seed(seed, sc.name, r), float(duration), float(Ts), schemes, evaluations)
             for sc in scenarios for r in range(per))
    rows = run_tasks(_run_task, tasks, per * len(scenarios), samples, scheduler=scheduler, workers=workers,
                     progress=progress, warm=functools.partial(_warm, scenarios, schemes, evaluations, float(Ts)))
    df, summary = _summarize(rows, duration, SENSORS_PER_SCHEME, COST_PER_SCHEME)
    return CampaignResult(df, summary, {"runs_per_scenario": per, "runs_requested": runs,
                                        "runs_total": per * len(scenarios), "seed": seed, "duration": duration,
                                        "schemes": list(schemes), "scenarios": [s.name for s in scenarios]},
                          servo_labels(scenarios))
