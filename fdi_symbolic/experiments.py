"""The paper's experiments end to end on the simulated servo.

:func:`experiment1` (hardware + analytical redundancy, paper section VII): identify first-order models of the
encoder and tachogenerator channels from an identification run, design the paper's three structured residuals
(eqs. 21-23) from the identified model, compile them, calibrate thresholds on fault-free runs, then simulate the
scenario (30 rpm, fault at 15 s) and run the monitor.

Examples
--------
>>> from fdi_symbolic import experiment1
>>> from fdi_symbolic.servo import SensorOffset
>>> res = experiment1([SensorOffset("tacho", 5.0, 15.0)], duration=20.0)
>>> res.isolated
'f_y2'
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .design import ResidualDesign, design_structured_residuals
from .errors import SimulationError
from .files import save_figure, writable_dir
from .model import TransferMatrixModel
from .modelbank import ModelBank
from .monitor import MonitorResult, ResidualMonitor
from .realize import DiscreteResidualFilter, realize
from .servo import IdentifiedModel, SensorOffset, ServoParams, identification_run, identify, simulate, simulate_many
from .thresholds import calibrate_thresholds

DEFAULT_MODES = {"nominal": None, "tacho_offset_5rpm": SensorOffset("tacho", 5.0, 0.0)}

__all__ = ["experiment1", "experiment2", "Experiment1Setup", "setup_experiment1", "setup_experiment2", "servo_model",
           "save_figures", "save_bank_figures", "save_robust_figure", "DEFAULT_MODES", "RobustSetup", "setup_robust",
           "EVALUATIONS"]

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
                                            meta={"signal_units": {"y1": "rpm", "y2": "rpm", "u": "PWM"}})


@dataclass(frozen=True)
class Experiment1Setup:
    """Everything experiment 1 derives before the scenario runs (cached per Ts and plant parameters).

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


PHYSICAL_MODEL = Path(__file__).resolve().parent.parent / "models" / "servo_physical.toml"
EVALUATIONS = ("fixed", "fixed-robust", "adaptive")
#: the reference profile the fixed-robust thresholds must hold over (rpm)
PROFILE_RPM = (10.0, 50.0)


@dataclass(frozen=True)
class RobustSetup:
    """Experiment 1 with the physical model and its declared uncertainty (issue 10).

    ``bound`` is the model-error bound ``J(t)`` that provably covers every plant in the declared box
    (:class:`~fdi_symbolic.modelerror.ModelErrorBound`, from the measured u and y), ``thresholds`` the noise part
    for 0.1 false alarms per hour from the declared sensor noise (including the noise that ``bound`` picks up from
    the measured outputs); ``envelope`` the input-only impulse-response envelope and ``robust`` one constant threshold
    per residual from it that covers the declared box over the whole 10-50 rpm profile (``"fixed-robust"``).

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

    def monitor(self, evaluation: str = "adaptive") -> ResidualMonitor:
        """The adaptive monitor (noise thresholds and J(t)), or the fixed-robust one (constant robust thresholds)."""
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

    Examples
    --------
    >>> s = setup_robust()
    >>> bool(s.robust[0] > s.thresholds[0])
    True
    """
    from .thresholds import noise_thresholds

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
    return RobustSetup(design, filt, th, env, robust, (0.0, 0.0, p.friction_offset()), mask, bound)


@functools.lru_cache(maxsize=4)
def _robust_parts(Ts: float, p: ServoParams) -> tuple:
    """The physical model at the rig's values, its design, filter, model-error bound and envelope (cached: the
    envelope samples the box and takes seconds)."""
    from .modelerror import ModelErrorBound, ModelErrorEnvelope

    model = TransferMatrixModel.from_file(PHYSICAL_MODEL)
    model.nominal.update({"R": p.R, "k": p.k, "J": p.J, "b": p.b, "vmax": p.v_max, "gt": p.tacho_gain, "ge": 1.0,
                          "W": p.encoder_window})
    design = design_structured_residuals(model, normalize="paper")
    filt = realize(design, params=model.nominal, Ts=Ts)
    bound = ModelErrorBound(design, Ts)
    # the physical coefficients are monotone in J, b, k, gt (the bound's enclosures equal their vertex values), so
    # the envelope's maximum is at the vertices: sampling them alone gives the same envelope ten times faster
    points = "vertices" if np.all(bound.weights <= bound.inner * (1 + 1e-9) + 1e-300) else "box"
    return model, design, filt, bound, ModelErrorEnvelope(design, Ts, points=points)


def experiment1(faults: Sequence[Any] = (), duration: float = 30.0, Ts: float = 0.001, seed: int = 0,
                params: ServoParams | None = None, debounce: tuple[int, int] | None = None,
                tacho_gain: float | None = None, evaluation: str = "fixed", plant: ServoParams | None = None,
                reference: Any = None) -> MonitorResult:
    """Paper experiment 1: encoder + tachogenerator with a model, on the simulated servo.

    Parameters
    ----------
    faults : sequence of fault objects from :mod:`fdi_symbolic.servo`
    duration, Ts : float
    seed : int
        Noise seed of the scenario run (calibration uses other seeds).
    params : ServoParams, optional
        The design rig (the identified model, or the physical model's nominal values, come from it).
    debounce : (k, n), optional
    tacho_gain : float, optional
        Tachogenerator gain of the scenario run only (model error against the identified model).
    evaluation : {"fixed", "fixed-robust", "adaptive"}
        ``"fixed"``: the paper's lumped model identified from data, thresholds 1.5 x the largest fault-free
        residual (as before).  ``"fixed-robust"``: the physical model (``models/servo_physical.toml``), one
        constant threshold per residual large enough for its whole declared uncertainty over the 10-50 rpm
        profile.  ``"adaptive"``: the physical model with noise thresholds for 0.1 false alarms per hour and the
        model-error bound J(t) from the input: residuals are 0, 1 or undecided, decisions are candidate sets.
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


def _mark_time(ax: Any, onset: float | None, mask: float, first: bool = False, start: float = 0.0) -> None:
    """Shade the start-up mask (from the record's first sample, *start*) and mark the fault onset (legend entries on
    the *first* axis only)."""
    ax.axvspan(start, start + mask, color="0.88", zorder=0, label=f"mask ({mask:g} s, no flags)" if first else None)
    if onset is not None:
        ax.axvline(onset, color="k", lw=0.9, ls="-.", label=f"fault onset ({onset:g} s)" if first else None)


def _post_mask_ylim(ax: Any, t: np.ndarray, ys: Sequence[np.ndarray], mask: float) -> None:
    """Scale the axis to the data after the mask (the start-up transient would flatten everything else)."""
    live = t - t[0] >= mask
    vals = np.concatenate([np.asarray(y, dtype=float)[live] for y in ys]) if live.any() else np.zeros(1)
    vals = vals[np.isfinite(vals)]
    if vals.size:
        lo, hi = float(vals.min()), float(vals.max())
        pad = 0.12 * (hi - lo) or max(abs(hi), 1.0) * 0.12
        ax.set_ylim(lo - pad, hi + pad)


def _decision_strip(ax: Any, t: np.ndarray, decisions: np.ndarray) -> None:
    """The decision over time as a categorical step plot: "no fault" at the bottom, sets above single faults."""
    labels = sorted(set(decisions.astype(str)), key=lambda d: (d != "no fault", "|" in d, d))
    code = {d: k for k, d in enumerate(labels)}
    ax.step(t, [code[str(d)] for d in decisions], where="post", lw=0.9, color="tab:purple")
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_ylim(-0.5, len(labels) - 0.5)
    ax.set_ylabel("decision")
    ax.grid(alpha=0.3)


def _residual_panel(ax: Any, t: np.ndarray, r: np.ndarray, th: float, label: str, ylabel: str, unit: str,
                    onset: float | None, mask: float, first: bool) -> None:
    """One residual against its named thresholds +-th, scaled to the range after the mask."""
    ax.plot(t, r, lw=0.6, label=label)
    for s in (-1, 1):
        ax.axhline(s * th, color="r", lw=0.8, ls=":", label=f"threshold +-{th:.3g}{unit}" if s == 1 else None)
    _mark_time(ax, onset, mask, first=first, start=t[0])
    _post_mask_ylim(ax, t, [r, np.full(len(t), th), np.full(len(t), -th)], mask)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", ncol=4)


def _binary_panels(ax: Any, t: np.ndarray, result: MonitorResult, names: Sequence[str], onset: float | None,
                   mask: float) -> None:
    """The binary residuals on ax[:-1] and the decision strip on ax[-1], mask and onset marked on each."""
    for i, name in enumerate(names):
        ax[i].step(t, result.flags[:, i], where="post", lw=0.8)
        ax[i].set_ylim(-0.2, 1.2)
        ax[i].set_yticks([0, 1])
        ax[i].set_ylabel(name, fontsize=8)
        _mark_time(ax[i], onset, mask, first=i == 0, start=t[0])
    ax[0].legend(fontsize=7, loc="upper left")
    _decision_strip(ax[-1], t, result.decisions)
    _mark_time(ax[-1], onset, mask, start=t[0])


def _residual_units(design: Any) -> list[tuple[float, str]]:
    """Per residual: the DC gain of Rf from the first fault it sees at steady state, and that reading's unit label
    (``"rpm of f_y2"``), so every residual is drawn in the units of a fault it reads."""
    import sympy as sp

    model = design.model
    Rf0 = sp.Matrix(design.Rf).subs({model.parameter(k): v for k, v in model.nominal.items()}).subs(model.s, 0)
    units = model.units
    out = []
    for i in range(Rf0.rows):
        j = next((k for k in range(Rf0.cols) if Rf0[i, k] != 0), None)
        if j is None:
            out.append((1.0, "as designed"))
            continue
        col = design.fault_columns[j]
        unit = units.get(col.signal, "") if col.signal else ""
        out.append((abs(float(Rf0[i, j])), f"{unit} of {design.faults[j]}" if unit else f"units of {design.faults[j]}"))
    return out


def save_bank_figures(result: MonitorResult, outdir: str | Path, prefix: str = "experiment2") -> list[Path]:
    """Figures like the paper's Figs. 10-12: system and model outputs, residuals with their thresholds, binary
    residuals with the decision over time; the mask shaded and the fault onset marked on each.

    Examples
    --------
    >>> import tempfile
    >>> len(save_bank_figures(experiment2(duration=4.0), tempfile.mkdtemp()))
    3
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec, bank = result.record, result.extra["bank"]
    out = writable_dir(outdir, "output folder", SimulationError)
    t = rec.t
    onset, mask = rec.fault_onset, bank.mask
    paths = []

    def save(fig, name):
        fig.tight_layout()
        paths.append(save_figure(fig, out / f"{prefix}_{name}.png", 110, SimulationError))
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, rec.y_tacho, lw=0.6, label="system (tacho)")
    for i, m in enumerate(bank.modes):
        ax.plot(t, rec.y_tacho - result.residuals[:, i], lw=1.0, label=f"model: {m}")
    ax.plot(t, rec.reference, "k--", lw=0.7, label="reference")
    _mark_time(ax, onset, mask, first=True, start=t[0])
    _post_mask_ylim(ax, t, [rec.y_tacho, rec.reference] + [rec.y_tacho - result.residuals[:, i]
                                                          for i in range(len(bank.modes))], mask)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("speed [rpm]")
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    ax.grid(alpha=0.3)
    ax.set_title("Fig. 10: output of the system and of the two models")
    save(fig, "fig10_models")
    n = len(bank.modes)
    fig, ax = plt.subplots(n, 1, figsize=(8, 1.9 * n + 1), sharex=True)
    for i, m in enumerate(bank.modes):
        _residual_panel(ax[i], t, result.residuals[:, i], result.thresholds[i], f"y - y_hat ({m})",
                        f"r ({m}) [rpm]", " rpm", onset, mask, i == 0)
    ax[0].set_title("Fig. 11: residuals y - y_hat_i of the model bank")
    ax[-1].set_xlabel("t [s]")
    save(fig, "fig11_residuals")
    fig, ax = plt.subplots(n + 1, 1, figsize=(8, 1.4 * n + 2.2), sharex=True)
    _binary_panels(ax, t, result, [f"flag ({m})" for m in bank.modes], onset, mask)
    ax[0].set_title(f"Fig. 12: binary residuals (|r| > threshold) and the decision; isolated: {result.isolated}")
    ax[-1].set_xlabel("t [s]")
    save(fig, "fig12_binary")
    return paths


def save_figures(result: MonitorResult, outdir: str | Path, prefix: str = "experiment1") -> list[Path]:
    """Figures like the paper's Figs. 5-8: sensor outputs, control signal, residuals with their thresholds (each in
    the units of the fault it reads first), binary residuals with the decision over time; the mask shaded and the
    fault onset marked on each.

    Examples
    --------
    >>> import tempfile
    >>> len(save_figures(experiment1(duration=4.0), tempfile.mkdtemp()))
    4
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = result.record
    if rec is None:
        raise SimulationError("save_figures needs a result computed from a Record")
    out = writable_dir(outdir, "output folder", SimulationError)
    t = rec.t
    setup = result.extra.get("setup")
    mask = float(getattr(setup, "mask", 0.0))
    onset = rec.fault_onset
    paths = []

    def save(fig, name):
        fig.tight_layout()
        p = save_figure(fig, out / f"{prefix}_{name}.png", 110, SimulationError)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(t, rec.y_encoder, lw=0.8, label="encoder y1")
    ax[0].set_ylabel("encoder [rpm]")
    ax[1].plot(t, rec.y_tacho, lw=0.8, color="tab:orange", label="tachogenerator y2")
    ax[1].set_ylabel("tachogenerator [rpm]")
    ax[1].set_xlabel("t [s]")
    for k, a in enumerate(ax):
        a.plot(t, rec.reference, "k--", lw=0.7, label="reference")
        _mark_time(a, onset, mask, first=k == 0, start=t[0])
        _post_mask_ylim(a, t, [rec.y_encoder if k == 0 else rec.y_tacho, rec.reference], mask)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="lower right", ncol=4)
    ax[0].set_title("Fig. 5: outputs of the system")
    save(fig, "fig5_outputs")
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(t, rec.u, lw=0.6, label="PWM u (commanded)")
    _mark_time(ax, onset, mask, first=True, start=t[0])
    _post_mask_ylim(ax, t, [rec.u], mask)
    ax.set_ylabel("PWM duty cycle u [-]")
    ax.set_xlabel("t [s]")
    ax.set_title("Fig. 6: control signal")
    ax.legend(fontsize=7, loc="lower right", ncol=3)
    ax.grid(alpha=0.3)
    save(fig, "fig6_control")
    nr = result.residuals.shape[1]
    scales = _residual_units(setup.design) if setup is not None else [(1.0, "as designed")] * nr
    fig, ax = plt.subplots(nr, 1, figsize=(8, 1.9 * nr + 1), sharex=True)
    for i in range(nr):
        sc, unit = scales[i]
        _residual_panel(ax[i], t, result.residuals[:, i] / sc, result.thresholds[i] / sc,
                        f"{result.residual_names[i]}*", f"{result.residual_names[i]}* [{unit}]", "", onset, mask,
                        i == 0)
    ax[0].set_title("Fig. 7: structured residuals (eqs. 21-23), each in the units of the fault it reads first")
    ax[-1].set_xlabel("t [s]")
    save(fig, "fig7_residuals")
    fig, ax = plt.subplots(nr + 1, 1, figsize=(8, 1.3 * nr + 2.2), sharex=True)
    _binary_panels(ax, t, result, [f"{name}* flag" for name in result.residual_names], onset, mask)
    ax[0].set_title(f"Fig. 8: binary residuals (eq. 10) and the decision over time; isolated: {result.isolated}")
    ax[-1].set_xlabel("t [s]")
    save(fig, "fig8_binary")
    return paths


def save_robust_figure(result: MonitorResult, outdir: str | Path, prefix: str = "experiment1_adaptive") -> Path:
    """Residuals against their noise thresholds and robust thresholds ``theta_i + J_i(t)``, with the decisions.

    Each residual is drawn in rpm of the sensor fault it sees first (divided by the steady-state gain of ``Rf``), so
    that the paper-normalized sensor comparison r3 reads in rpm too; the fault onset is marked.

    Examples
    --------
    >>> import tempfile
    >>> from fdi_symbolic.servo import SensorOffset
    >>> res = experiment1([SensorOffset("tacho", 30.0, 4.0)], duration=6.0, evaluation="adaptive")
    >>> save_robust_figure(res, tempfile.mkdtemp()).name
    'experiment1_adaptive_thresholds.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import sympy as sp

    rec = result.record
    up = result.extra.get("upper_thresholds")
    if rec is None or up is None:
        raise SimulationError("save_robust_figure needs an adaptive result computed from a Record")
    design = result.extra["setup"].design
    model = design.model
    Rf0 = sp.Matrix(design.Rf).subs({model.parameter(k): v for k, v in model.nominal.items()}).subs(model.s, 0)
    t = rec.t
    nr = result.residuals.shape[1]
    fig, ax = plt.subplots(nr + 1, 1, figsize=(9, 2.0 * nr + 2.4), sharex=True)
    onset = rec.fault_onset
    mask = result.extra["setup"].mask
    for i in range(nr):
        j = next(k for k in range(Rf0.cols) if Rf0[i, k] != 0)
        scale = abs(float(Rf0[i, j]))
        ax[i].plot(t, result.residuals[:, i] / scale, lw=0.6, label=f"{result.residual_names[i]}")
        ax[i].plot(t, up[:, i] / scale, "r--", lw=0.9, label="robust threshold (noise + model error J(t))")
        ax[i].plot(t, -up[:, i] / scale, "r--", lw=0.9)
        for sgn in (-1, 1):
            ax[i].axhline(sgn * result.thresholds[i] / scale, color="0.4", lw=0.7, ls=":",
                          label="noise threshold (0.1 false alarms/h)" if sgn == 1 else None)
        ax[i].set_ylabel(f"{result.residual_names[i]} [rpm of {design.faults[j]}]")
        live = t - t[0] >= mask
        top = 1.15 * max(np.max(up[live, i]) / scale, np.nanmax(np.abs(result.residuals[live, i])) / scale, 1e-12)
        ax[i].set_ylim(-top, top)
        ax[i].grid(alpha=0.3)
        ax[i].legend(loc="upper left", fontsize=7, ncol=3)
    labels = sorted(set(result.decisions.astype(str)), key=lambda d: (d != "no fault", "|" in d, d))
    code = {d: k for k, d in enumerate(labels)}
    ax[-1].step(t, [code[str(d)] for d in result.decisions], where="post", lw=0.9)
    ax[-1].set_yticks(range(len(labels)), labels)
    ax[-1].set_ylabel("decision")
    ax[-1].set_xlabel("t [s]")
    ax[-1].grid(alpha=0.3)
    for a in ax:
        a.axvspan(t[0], t[0] + mask, color="0.9", zorder=0)
        if onset is not None:
            a.axvline(onset, color="k", lw=0.8, ls="-.")
    ax[-1].annotate("mask (no decisions)", (t[0] + mask / 2, 0), ha="center", xytext=(0, 6), textcoords="offset points",
                    fontsize=8)
    if onset is not None:
        ax[0].annotate("fault onset", (onset, 0), xytext=(4, 4), textcoords="offset points", fontsize=8)
    ax[0].set_title("Adaptive evaluation: residuals, noise thresholds and model-error-robust thresholds")
    fig.tight_layout()
    out = writable_dir(outdir, "output folder", SimulationError)
    path = save_figure(fig, out / f"{prefix}_thresholds.png", 110, SimulationError)
    plt.close(fig)
    return path
