"""The paper's experiments end to end on the simulated servo.

:func:`experiment1` (hardware + analytical redundancy, paper section VII): identify first-order models of the
encoder and tachogenerator channels from an identification run, design the paper's three structured residuals
(eqs. 21-23) from the identified model, compile them, calibrate thresholds on fault-free runs, then simulate the
scenario (30 rpm, fault at 15 s) and run the monitor.  :func:`experiment2` runs the model bank (paper section
VIII) on the tachogenerator alone; :func:`setup_robust` is experiment 1 with the physical model and its declared
uncertainty.

Owns the experiments' setups and runs; the figures are in :mod:`fdi_symbolic.servo.figures`.  May import the generic
modules and the servo modules before it (:mod:`~fdi_symbolic.servo.plant`, :mod:`~fdi_symbolic.servo.identification`).

Examples
--------
>>> from fdi_symbolic.servo import experiment1
>>> from fdi_symbolic.servo import SensorOffset
>>> res = experiment1([SensorOffset("tacho", 5.0, 15.0)], duration=20.0)
>>> res.isolated
'f_y2'
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import ResidualDesign, design_structured_residuals
from ..errors import SimulationError
from ..model import TransferMatrixModel
from ..modelbank import ModelBank
from ..modelfile import bundled_model
from ..monitor import MonitorResult, ResidualMonitor
from ..realize import DiscreteResidualFilter, realize
from ..robust import EVALUATIONS
from ..thresholds import calibrate_thresholds
from .identification import IdentifiedModel, identification_run, identify
from .plant import SENSOR_ALIASES, SensorOffset, ServoParams, simulate, simulate_many

DEFAULT_MODES = {"nominal": None, "tacho_offset_5rpm": SensorOffset("tacho", 5.0, 0.0)}

__all__ = ["experiment1", "experiment2", "Experiment1Setup", "setup_experiment1", "setup_experiment2", "servo_model",
           "DEFAULT_MODES", "RobustSetup", "setup_robust"]

CALIBRATION_SEEDS = (5000, 5001, 5002, 5003)


def servo_model() -> TransferMatrixModel:
    """The paper's SITO model (eqs. 12-13) with positive symbolic K1, T1, K2, T2 (as in models/servo.toml).

    Nominal values: the linear gain and time constant of the simulated rig (``ServoParams``).

    Examples
    --------
    >>> servo_model().outputs
    ('y1', 'y2')
    """
    K, T = ServoParams().steady_gain_rpm(), ServoParams().time_constant()
    return TransferMatrixModel.from_strings([["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]], inputs=["u"],
                                            outputs=["y1", "y2"], positive=["K1", "K2", "T1", "T2"], name="servo",
                                            params={"K1": K, "T1": T, "K2": K, "T2": T},
                                            meta={"signal_units": {"y1": "rpm", "y2": "rpm", "u": "PWM"}}
                                            ).declare_sensor_aliases(SENSOR_ALIASES)


@dataclass(frozen=True)
class Experiment1Setup:
    """Everything experiment 1 derives before the scenario runs (cached per Ts and plant parameters).

    Parameters
    ----------
    identified : IdentifiedModel
        The first-order models identified from a fault-free run.
    design : ResidualDesign
        The paper's structured residuals on :func:`servo_model`.
    filter : DiscreteResidualFilter
        The design realized at the identified parameters.
    thresholds : numpy.ndarray
        One threshold per residual, calibrated on fault-free runs.
    z_offset : tuple of float
        Subtracted from ``z = [y1, y2, u]`` (the identified friction PWM on ``u``).
    mask : float
        Seconds from the start without flags.

    Examples
    --------
    >>> setup_experiment1().filter.nx
    4
    """

    identified: IdentifiedModel
    design: ResidualDesign
    filter: DiscreteResidualFilter
    thresholds: np.ndarray
    z_offset: tuple[float, float, float]
    mask: float

    def monitor(self, debounce: tuple[int, int] | None = None) -> ResidualMonitor:
        return ResidualMonitor(self.filter, self.thresholds, mask=self.mask, z_offset=self.z_offset, debounce=debounce)


@functools.lru_cache(maxsize=16)
def setup_experiment1(Ts: float = 0.001, params: ServoParams | None = None, margin: float = 1.5,
                      mask: float = 3.0) -> Experiment1Setup:
    """Identify, design, realize and calibrate (cached).

    Thresholds are ``margin`` times the largest fault-free residual over runs at the nominal 30 rpm and at the
    operating points a fault moves the speed to (+-25 %: 22.5 and 37.5 rpm), so the model error that Coulomb
    friction leaves away from the identified operating point is covered.

    Parameters
    ----------
    Ts : float, default 0.001
        Sample time, seconds.
    params : ServoParams, optional
        The simulated rig (default ``ServoParams()``).
    margin : float, default 1.5
        Factor on the largest fault-free residual.
    mask : float, default 3.0
        Seconds from the start without flags.

    Returns
    -------
    Experiment1Setup

    Examples
    --------
    >>> round(setup_experiment1().identified.T2, 2)
    0.79
    """
    ident = identify(identification_run(Ts=Ts, params=params))
    design = design_structured_residuals(servo_model(), normalize="paper")
    filt = realize(design, params=ident.params, Ts=Ts)
    off = (0.0, 0.0, ident.u0)
    cal = simulate_many(2, 30.0, Ts, seeds=list(CALIBRATION_SEEDS[:2]), params=params)
    cal += [simulate(30.0, Ts, (), CALIBRATION_SEEDS[2], params, reference=22.5),
            simulate(30.0, Ts, (), CALIBRATION_SEEDS[3], params, reference=37.5)]
    th = calibrate_thresholds(filt, cal, margin=margin, mask=mask, z_offset=off)
    return Experiment1Setup(ident, design, filt, th, off, mask)


PHYSICAL_MODEL = bundled_model("servo_physical")
#: the reference profile the fixed-robust thresholds must hold over (rpm)
PROFILE_RPM = (10.0, 50.0)
#: the longest window of the cusum monitor's nuisance GLR, seconds: long enough to span a change of the robust
#: profile's speed (a step and a ramp over 6 s), which tells the tacho's gain error from an offset
NUISANCE_SECONDS = 4.0


@dataclass(frozen=True)
class RobustSetup:
    """Experiment 1 with the physical model and its declared uncertainty.

    ``bound`` is the model-error bound ``J(t)`` that provably covers every plant in the declared box
    (:class:`~fdi_symbolic.modelerror.ModelErrorBound`, from the measured u and y), ``thresholds`` the noise part
    for 0.1 false alarms per hour from the declared sensor noise (including the noise that ``bound`` picks up from
    the measured outputs); ``envelope`` the input-only impulse-response envelope and ``robust`` one constant threshold
    per residual from it that covers the declared box over the whole 10-50 rpm profile (``"fixed-robust"``).

    Parameters
    ----------
    design : ResidualDesign
        The paper-normalized design on ``models/servo_physical.toml``.
    filter : DiscreteResidualFilter
        The design realized at the rig's nominal values.
    thresholds : numpy.ndarray
        The noise thresholds (with the noise ``bound`` picks up), one per residual.
    envelope : ModelErrorEnvelope
        The input-only impulse-response envelope of the model error.
    robust : numpy.ndarray
        One constant threshold per residual covering the declared box over the profile.
    z_offset : tuple of float
        Subtracted from ``z = [y1, y2, u]`` (the friction PWM on ``u``).
    mask : float
        Seconds from the start without flags.
    bound : ModelErrorBound or None, default None
        The model-error bound ``J(t)`` (``None``: the adaptive monitor uses *envelope*).
    sequential : CusumTest or None, default None
        The sequential test of ``"cusum"``: each residual's two-sided CUSUM, whitened by its noise, for the same
        stated false-alarm rate as the noise thresholds (shared out over the residuals), with ``J(t)`` as its dead
        zone.

    Examples
    --------
    >>> setup_robust().design.model.name
    'servo_physical'
    """

    design: ResidualDesign
    filter: DiscreteResidualFilter
    thresholds: np.ndarray
    envelope: Any
    robust: np.ndarray
    z_offset: tuple[float, float, float]
    mask: float
    bound: Any = None
    sequential: Any = None

    def monitor(self, evaluation: str = "adaptive") -> ResidualMonitor:
        """The adaptive monitor (noise thresholds and J(t)), the sequential one (``"cusum"``: CUSUM tests with J(t)
        as their dead zone), or the fixed-robust one (constant robust thresholds)."""
        if evaluation == "cusum":
            return ResidualMonitor(self.filter, self.thresholds, mask=self.mask, z_offset=self.z_offset,
                                   upper=self.bound if self.bound is not None else self.envelope,
                                   sequential=self.sequential)
        if evaluation == "adaptive":
            return ResidualMonitor(self.filter, self.thresholds, mask=self.mask, z_offset=self.z_offset,
                                   upper=self.bound if self.bound is not None else self.envelope)
        return ResidualMonitor(self.filter, self.robust, mask=self.mask, z_offset=self.z_offset)


@functools.lru_cache(maxsize=8)
def setup_robust(Ts: float = 0.001, params: ServoParams | None = None, false_alarms_per_hour: float = 0.1,
                 mask: float = 3.0, noise_sigma: tuple[float, float] | None = None) -> RobustSetup:
    """Design, realize and set thresholds from ``models/servo_physical.toml`` (cached).

    The nominal values are those of the design rig *params* (its R, k, J, b, supply voltage, tacho gain and encoder
    window); the declared uncertainty is the model file's.  *noise_sigma* ``(encoder, tacho)`` replaces the declared
    sensor noise (e.g. estimated at commissioning with :func:`~fdi_symbolic.thresholds.estimate_noise`).

    Parameters
    ----------
    Ts : float, default 0.001
        Sample time, seconds.
    params : ServoParams, optional
        The design rig (default ``ServoParams()``).
    false_alarms_per_hour : float, default 0.1
        The false-alarm rate the noise thresholds are set for.
    mask : float, default 3.0
        Seconds from the start without flags.
    noise_sigma : (float, float), optional
        ``(encoder, tacho)`` noise standard deviations, rpm, each > 0 (default: the model file's).

    Returns
    -------
    RobustSetup

    Examples
    --------
    >>> s = setup_robust()
    >>> bool(s.robust[0] > s.thresholds[0])
    True
    """
    from ..thresholds import noise_thresholds

    p = (params or ServoParams()).validate()
    model, design, filt, bound, env = _robust_parts(float(Ts), p)
    if noise_sigma is not None:
        try:
            enc, tach = (float(v) for v in noise_sigma)
        except (TypeError, ValueError):
            raise SimulationError(f"noise_sigma must be (encoder, tacho) standard deviations, got {noise_sigma!r}") from None
        if not (np.isfinite(enc) and np.isfinite(tach) and enc > 0 and tach > 0):
            raise SimulationError(f"noise_sigma must be two positive finite numbers, got {noise_sigma!r}")
    sigma = dict(model.noise) if noise_sigma is None else {"y1": enc, "y2": tach}
    th = noise_thresholds(filt, sigma, false_alarms_per_hour, allowance=bound.noise_terms(sigma))
    u_max = PROFILE_RPM[1] / p.steady_gain_rpm() + p.friction_offset()
    robust = noise_thresholds(filt, sigma, false_alarms_per_hour) + env.offset + env.gain @ np.array([u_max])
    from ..sequential import MAX_WINDOW, CusumTest

    # the stated rate per monitor shared out over its residuals: each test's mean time between false alarms
    hours = filt.nr / float(false_alarms_per_hour)
    seq = CusumTest(filt, sigma, hours=hours, nuisance=min(int(round(NUISANCE_SECONDS / Ts)), MAX_WINDOW))
    return RobustSetup(design, filt, th, env, robust, (0.0, 0.0, p.friction_offset()), mask, bound, seq)


@functools.lru_cache(maxsize=4)
def _robust_parts(Ts: float, p: ServoParams) -> tuple:
    """The physical model at the rig's values, its design, filter, model-error bound and envelope (cached: the
    envelope samples the box and takes seconds)."""
    from ..modelerror import ModelErrorBound, ModelErrorEnvelope

    model = TransferMatrixModel.from_file(PHYSICAL_MODEL)
    model.nominal.update({"R": p.R, "k": p.k, "J": p.J, "b": p.b, "vmax": p.v_max, "gt": p.tacho_gain, "ge": 1.0,
                          "W": p.encoder_window})
    design = design_structured_residuals(model, normalize="paper")
    filt = realize(design, params=model.nominal, Ts=Ts)
    # the paper's experiment: the plant taken as Tustin-discretized, as the filter (the bound's assumption says so)
    bound = ModelErrorBound(design, Ts, plant="tustin")
    # the physical coefficients are monotone in J, b, k, gt (the bound's enclosures equal their vertex values), so
    # the envelope's maximum is at the vertices: sampling them alone gives the same envelope ten times faster
    points = "vertices" if np.all(bound.weights <= bound.inner * (1 + 1e-9) + 1e-300) else "box"
    return model, design, filt, bound, ModelErrorEnvelope(design, Ts, points=points, plant="tustin")


def experiment1(faults: Sequence[Any] = (), duration: float = 30.0, Ts: float = 0.001, seed: int = 0,
                params: ServoParams | None = None, debounce: tuple[int, int] | None = None,
                tacho_gain: float | None = None, evaluation: str = "fixed", plant: ServoParams | None = None,
                reference: Any = None) -> MonitorResult:
    """Paper experiment 1: encoder + tachogenerator with a model, on the simulated servo.

    Parameters
    ----------
    faults : sequence of fault objects from :mod:`fdi_symbolic.servo`
        The faults of the scenario run (a single fault is taken as one); default none.
    duration, Ts : float
        Seconds of the run (default 30) and sample time (default 0.001).
    seed : int
        Noise seed of the scenario run (calibration uses other seeds).
    params : ServoParams, optional
        The design rig (the identified model, or the physical model's nominal values, come from it).
    debounce : (k, n), optional
        A flag needs ``|r_i| > theta_i`` in k of the last n samples (``evaluation="fixed"`` only).
    tacho_gain : float, optional
        Tachogenerator gain of the scenario run only (model error against the identified model).
    evaluation : {"fixed", "fixed-robust", "adaptive", "cusum"}
        ``"fixed"``: the paper's lumped model identified from data, thresholds 1.5 x the largest fault-free
        residual.  ``"fixed-robust"``: the physical model (``models/servo_physical.toml``), one
        constant threshold per residual large enough for its whole declared uncertainty over the 10-50 rpm
        profile.  ``"adaptive"``: the physical model with noise thresholds for 0.1 false alarms per hour and the
        model-error bound J(t) from the input: residuals are 0, 1 or undecided, decisions are candidate sets.
        ``"cusum"``: the same physical model, each residual's two-sided CUSUM on its whitened noise for the same
        0.1 false alarms per hour, with J(t) as a dead zone (:mod:`fdi_symbolic.sequential`).
    plant : ServoParams, optional
        The simulated rig when it differs from the design rig (default: *params*).
    reference : None, float or callable ``t -> rpm``
        Speed reference of the scenario run (default: 30 rpm).

    Returns
    -------
    MonitorResult
        ``.detection_time``, ``.isolated``, ``.candidates``, ``.isolation_time``, ``.first_decision``,
        ``.false_alarm_count``, ``.record``, ``.residuals``, ``.flags``; ``.extra["setup"]`` holds the setup.

    Examples
    --------
    >>> from fdi_symbolic.servo import ActuatorGain
    >>> experiment1([ActuatorGain(0.8, 5.0)], duration=8.0).isolated
    'f_u'
    """
    if isinstance(faults, (str, bytes)) or not isinstance(faults, Sequence):
        faults = [faults]
    if evaluation not in EVALUATIONS:
        raise SimulationError(f"evaluation must be one of {list(EVALUATIONS)}, got {evaluation!r}")
    if plant is not None and not isinstance(plant, ServoParams):
        raise SimulationError(f"plant must be a ServoParams, got {type(plant).__name__}")
    gains = None if tacho_gain is None else [tacho_gain]
    plants = None if plant is None else [plant.validate()]
    if evaluation == "fixed":
        setup: Any = setup_experiment1(float(Ts), params)
        mon = setup.monitor(debounce)
    else:
        if debounce is not None:
            raise SimulationError("debounce applies to evaluation='fixed' only")
        setup = setup_robust(float(Ts), params)
        mon = setup.monitor(evaluation)
    rec = simulate_many(1, duration, Ts, [tuple(faults)], [seed], params, reference=reference, tacho_gains=gains,
                        plants=plants)[0]
    res = mon.run(rec)
    res.extra["setup"] = setup
    res.extra["evaluation"] = evaluation
    return res


@functools.lru_cache(maxsize=16)
def setup_experiment2(Ts: float = 0.001, params: ServoParams | None = None, margin: float = 1.5,
                      mask: float = 3.0) -> ModelBank:
    """The model bank of experiment 2 (fault-free and +5 rpm tacho offset modes), identified and calibrated.

    Parameters
    ----------
    Ts : float, default 0.001
        Sample time, seconds.
    params : ServoParams, optional
        The simulated rig (default ``ServoParams()``).
    margin : float, default 1.5
        Factor on the largest fault-free residual of each mode.
    mask : float, default 3.0
        Seconds from the start without flags.

    Returns
    -------
    ModelBank

    Examples
    --------
    >>> setup_experiment2().modes
    ('nominal', 'tacho_offset_5rpm')
    """
    ident = setup_experiment1(Ts, params, margin, mask).identified
    bank = ModelBank(servo_model(), DEFAULT_MODES, params=ident.params, Ts=Ts, mask=mask, u_offset=ident.u0)
    cal = simulate_many(2, 30.0, Ts, seeds=list(CALIBRATION_SEEDS[:2]), params=params)
    cal += [simulate(30.0, Ts, (), CALIBRATION_SEEDS[2], params, reference=22.5),
            simulate(30.0, Ts, (), CALIBRATION_SEEDS[3], params, reference=37.5)]
    bank.calibrate(cal, margin=margin)
    return bank


def experiment2(faults: Sequence[Any] = (), duration: float = 30.0, Ts: float = 0.001, seed: int = 0,
                params: ServoParams | None = None, tacho_gain: float | None = None) -> MonitorResult:
    """Paper experiment 2: the tachogenerator only, with a bank of two models (fault-free, +5 rpm offset).

    ``.isolated`` is a fault name (``"no fault"``, ``"f_y2"``) or ``"unknown"`` (no single mode consistent);
    ``.extra["modes"]`` holds the per-sample mode decisions.

    Parameters
    ----------
    faults : sequence of fault objects from :mod:`fdi_symbolic.servo`
        The faults of the scenario run (a single fault is taken as one); default none.
    duration : float, default 30.0
        Seconds of the run.
    Ts : float, default 0.001
        Sample time, seconds.
    seed : int, default 0
        Noise seed of the scenario run (calibration uses other seeds).
    params : ServoParams, optional
        The rig the bank is identified on and the run simulated with (default ``ServoParams()``).
    tacho_gain : float, optional
        Tachogenerator gain of the scenario run only (model error against the identified model).

    Returns
    -------
    MonitorResult
        With ``.extra["bank"]`` the bank.

    Examples
    --------
    >>> from fdi_symbolic.servo import SensorOffset
    >>> experiment2([SensorOffset("tacho", 5.0, 5.0)], duration=8.0).isolated
    'f_y2'
    """
    if isinstance(faults, (str, bytes)) or not isinstance(faults, Sequence):
        faults = [faults]
    bank = setup_experiment2(float(Ts), params)
    gains = None if tacho_gain is None else [tacho_gain]
    rec = simulate_many(1, duration, Ts, [tuple(faults)], [seed], params, tacho_gains=gains)[0]
    res = bank.run(rec)
    res.extra["bank"] = bank
    return res
