"""The figures of the paper's experiments on the servo rig (Figs. 5-12 and the adaptive thresholds).

Owns the matplotlib panels of experiment 1 (:func:`save_figures`, :func:`save_robust_figure`) and of the model bank
of experiment 2 (:func:`save_bank_figures`).  May import the generic modules (files, the monitor's results) and
:mod:`~fdi_symbolic.servo.plant` (the readings of its records); it is imported by nothing in the servo package but
its ``__init__`` (figures are output, not computation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..files import save_figure, writable_dir
from ..monitor import MonitorResult
from .plant import encoder, pwm, reference, tacho

__all__ = ["save_figures", "save_bank_figures", "save_robust_figure"]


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

    Parameters
    ----------
    result : MonitorResult
        The result of :func:`~fdi_symbolic.servo.experiment2` (its record and its ``extra["bank"]``).
    outdir : str or Path
        The folder the PNG files are written to (created if missing).
    prefix : str, default "experiment2"
        Start of the file names (``PREFIX_fig10_models.png`` ... ``PREFIX_fig12_binary.png``).

    Returns
    -------
    list of Path
        The three files written.

    Examples
    --------
    >>> import tempfile
    >>> from fdi_symbolic.servo import experiment2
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

    y2, ref = tacho(rec), reference(rec)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, y2, lw=0.6, label="system (tacho)")
    for i, m in enumerate(bank.modes):
        ax.plot(t, y2 - result.residuals[:, i], lw=1.0, label=f"model: {m}")
    ax.plot(t, ref, "k--", lw=0.7, label="reference")
    _mark_time(ax, onset, mask, first=True, start=t[0])
    _post_mask_ylim(ax, t, [y2, ref] + [y2 - result.residuals[:, i] for i in range(len(bank.modes))], mask)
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

    Parameters
    ----------
    result : MonitorResult
        The result of :func:`~fdi_symbolic.servo.experiment1`, computed from a Record.
    outdir : str or Path
        The folder the PNG files are written to (created if missing).
    prefix : str, default "experiment1"
        Start of the file names (``PREFIX_fig5_outputs.png`` ... ``PREFIX_fig8_binary.png``).

    Returns
    -------
    list of Path
        The four files written.

    Examples
    --------
    >>> import tempfile
    >>> from fdi_symbolic.servo import experiment1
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

    y1, y2, ref = encoder(rec), tacho(rec), reference(rec)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(t, y1, lw=0.8, label="encoder y1")
    ax[0].set_ylabel("encoder [rpm]")
    ax[1].plot(t, y2, lw=0.8, color="tab:orange", label="tachogenerator y2")
    ax[1].set_ylabel("tachogenerator [rpm]")
    ax[1].set_xlabel("t [s]")
    for k, a in enumerate(ax):
        a.plot(t, ref, "k--", lw=0.7, label="reference")
        _mark_time(a, onset, mask, first=k == 0, start=t[0])
        _post_mask_ylim(a, t, [y1 if k == 0 else y2, ref], mask)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="lower right", ncol=4)
    ax[0].set_title("Fig. 5: outputs of the system")
    save(fig, "fig5_outputs")
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(t, pwm(rec), lw=0.6, label="PWM u (commanded)")
    _mark_time(ax, onset, mask, first=True, start=t[0])
    _post_mask_ylim(ax, t, [pwm(rec)], mask)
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
    that the paper-normalized sensor comparison r3 reads in rpm too; the fault onset is marked.  For a sequential
    result (``evaluation="cusum"``) a panel shows the CUSUM statistics over their thresholds (a residual is at 1 from
    1 on; they are capped at 2), and where the monitor states a fault estimate, the level it implies on every
    residual that sees the fault (the estimate times the residual's DC gain, with its 95 % interval) from the
    estimated onset, and the estimate in the title.

    Parameters
    ----------
    result : MonitorResult
        A robust result of :func:`~fdi_symbolic.servo.experiment1` (``evaluation="adaptive"`` or ``"cusum"``), from
        a Record.
    outdir : str or Path
        The folder the PNG files are written to (created if missing).
    prefix : str, default "experiment1_adaptive"
        Start of the file names (``PREFIX_thresholds.png``).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from fdi_symbolic.servo import SensorOffset, experiment1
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
        raise SimulationError("save_robust_figure needs an adaptive or cusum result computed from a Record")
    design = result.extra["setup"].design
    model = design.model
    Rf0 = sp.Matrix(design.Rf).subs({model.parameter(k): v for k, v in model.nominal.items()}).subs(model.s, 0)
    t = rec.t
    nr = result.residuals.shape[1]
    g = result.extra.get("cusum")
    est = result.fault_estimate
    fe = list(design.faults).index(est.fault) if est is not None else None
    panels = nr + (2 if g is not None else 1)
    fig, ax = plt.subplots(panels, 1, figsize=(9, 2.0 * panels + 0.4), sharex=True)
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
        if est is not None and Rf0[i, fe] != 0:
            level = float(Rf0[i, fe]) / scale
            lo, hi = sorted((est.low * level, est.high * level))
            after = t >= est.onset
            ax[i].fill_between(t[after], lo, hi, color="tab:green", alpha=0.25, lw=0,
                               label=f"estimate {est.size:.3g} {est.unit} of {est.fault} (95 %)")
            top = max(top, 1.15 * max(abs(lo), abs(hi)))
        ax[i].set_ylim(-top, top * (1.55 if g is not None else 1.0))     # room for the legend above the data
        ax[i].grid(alpha=0.3)
        ax[i].legend(loc="upper left", fontsize=7, ncol=3)
    if g is not None:
        stat = ax[nr]
        for i in range(nr):
            stat.plot(t, g[:, i], lw=1.6 - 0.4 * i, label=result.residual_names[i])
        test = result.extra["setup"].sequential
        glr = test is not None and math.isfinite(float(getattr(test, "h_glr", math.inf)))
        stat.axhline(1.0, color="k", lw=0.7, ls=":", label="threshold (at 1 from here)")
        stat.set_ylim(-0.05, 2.25)
        stat.set_ylabel("CUSUM / h, GLR / h_glr" if glr else "CUSUM / h")
        stat.grid(alpha=0.3)
        stat.legend(loc="center left", fontsize=7, ncol=2)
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
    if g is None:
        ax[0].set_title("Adaptive evaluation: residuals, noise thresholds and model-error-robust thresholds")
    else:
        ax[0].set_title(f"Sequential ({'CUSUM and GLR' if glr else 'CUSUM'}) evaluation: residuals, thresholds and "
                        "the statistics over theirs"
                        + (f"\nestimate: {est}" if est is not None else ""), fontsize=10)
    fig.tight_layout()
    out = writable_dir(outdir, "output folder", SimulationError)
    path = save_figure(fig, out / f"{prefix}_thresholds.png", 110, SimulationError)
    plt.close(fig)
    return path
