"""Monte-Carlo campaigns for any model: scenarios, the worker pool and Dask, summaries, tables and plots.

This module owns what every campaign shares: :class:`Scenario` (faults, their onset spread, noise and model error),
:func:`run_model_campaign` (a campaign on an engineer's own model, its structured residuals run on
:func:`~fdi_symbolic.plant.simulate_model` records), :class:`CampaignResult` (per-run rows, the per-(scheme,
scenario) summary with the quality factors, Markdown tables and plots in the campaign's own units, see
:class:`CampaignLabels`), :func:`false_alarm_rates`, :func:`late_scenarios`, the size limits (``MAX_*``), the local
worker pool (:func:`campaign_workers`, ``_pool_map``) and the Dask client.  A plant's own campaign (its schemes,
scenarios and simulator) builds on these in its own module.

It may import the generic layers below it (errors, files, injection, signature, model, design, realize, plant,
runtime); nothing of one plant, and no module above it.

See :func:`run_model_campaign` for a campaign on ``models/three_tank.toml``.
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
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .errors import SimulationError
from .files import save_figure, writable_dir, write_file
from .injection import GENERIC_FAULTS
from .monitor import _factorize
from .progress import progress_bar
from .signature import MULTIPLE_FAULTS, NO_FAULT, decision_sets

__all__ = ["Scenario", "run_model_campaign", "late_scenarios", "CampaignResult", "CampaignLabels", "false_alarm_rates",
           "rate_verdict", "campaign_workers", "run_tasks", "MODEL_SCHEME", "MAX_CAMPAIGN_RUNS", "MAX_CAMPAIGN_SAMPLES",
           "MAX_RUN_SAMPLES"]

#: most runs of one campaign: every run's result rows (about 4 kB for five scheme/evaluation rows) are held in memory
#: until the summary, about 4 GB at this bound
MAX_CAMPAIGN_RUNS = 1_000_000
#: most samples simulated in one campaign (runs x duration / Ts): about a week of one core at 2e5 samples per second
#: and core (the rate measured on the paper's rig with its three schemes)
MAX_CAMPAIGN_SAMPLES = 10**11
#: most samples of one run: a worker holds a run's record, residuals and decisions (about 400 bytes per sample for
#: three schemes), 4 GB at this bound
MAX_RUN_SAMPLES = 10**7
#: memory of one campaign worker process: a forked worker's own pages, then bytes per sample of the run it holds
WORKER_BASE_BYTES = 64 << 20
WORKER_BYTES_PER_SAMPLE = 400
#: runs per task sent to a worker, and tasks in flight per worker (the rest are built as earlier ones finish)
_CHUNK = 10
_IN_FLIGHT_PER_WORKER = 4


@dataclass(frozen=True)
class Scenario:
    """One Monte-Carlo scenario.

    Parameters
    ----------
    name : str
        The scenario's name (non-empty, unique within a campaign).
    faults : tuple of fault objects
        The faults injected (none: fault-free); their ``t0`` is the nominal onset, runs draw it within
        +-``onset_spread``.
    model_error : float
        Relative spread of the plant away from the design model (0.1 = +-10 %): in :func:`run_model_campaign` every
        parameter with a nominal value is drawn, per run, uniformly within +-``model_error`` of it.  A plant's own
        campaign says which of its parameters it spreads.
    noise : float
        Factor on the sensor noise the model declares.
    onset_spread : float
        Seconds: each run moves the onset uniformly within +-onset_spread.
    declared_box : bool, keyword only
        In :func:`run_model_campaign`: draw each run's plant inside the model's declared uncertainty box (the
        parameters with declared bounds only: ``[parameters.X] uncertainty`` or ``min``/``max``; the others stay
        nominal): the first ``DECLARED_CORNERS`` runs of the scenario at corners of the box (all of them for three
        parameters or fewer, else corners drawn at random), the others uniformly inside.  Not with ``model_error``.

    Examples
    --------
    >>> from fdi_symbolic.injection import SensorOffset
    >>> Scenario("h3", (SensorOffset("h3", 0.01, 600.0),), onset_spread=60.0).truth
    'f_h3'
    >>> Scenario("off_nominal", declared_box=True).declared_box
    True
    """

    name: str
    faults: tuple = ()
    model_error: float = 0.0
    noise: float = 1.0
    onset_spread: float = 3.0
    declared_box: bool = field(default=False, kw_only=True)
    #: the fault classes a scenario takes (a plant with faults of its own extends them in its scenario class)
    fault_types: ClassVar[tuple] = GENERIC_FAULTS

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SimulationError(f"scenario name must be a non-empty string, got {self.name!r}")
        if isinstance(self.faults, (str, bytes)) or not hasattr(self.faults, "__iter__"):
            raise SimulationError(f"scenario {self.name!r}: faults must be a sequence of fault objects, got {self.faults!r}")
        object.__setattr__(self, "faults", tuple(self.faults))
        for f in self.faults:
            if not isinstance(f, self.fault_types):
                raise SimulationError(f"scenario {self.name!r}: {f!r} is not a fault; expected one of "
                                      f"{sorted({c.__name__ for c in self.fault_types})}")
        for what, v in (("model_error", self.model_error), ("noise", self.noise), ("onset_spread", self.onset_spread)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SimulationError(f"scenario {self.name!r}: {what} = {v!r} must be a finite number >= 0")
        if self.model_error >= 0.5:
            raise SimulationError(f"scenario {self.name!r}: model_error {self.model_error} must be below 0.5")
        if not isinstance(self.declared_box, bool):
            raise SimulationError(f"scenario {self.name!r}: declared_box must be True or False, got "
                                  f"{self.declared_box!r}")
        if self.declared_box and self.model_error:
            raise SimulationError(f"scenario {self.name!r}: give model_error or declared_box, not both")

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


def _seed(base: int, scenario: str, run: int) -> int:
    h = hashlib.sha256(f"{base}/{scenario}/{run}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def _shift(fault: Any, dt: float) -> Any:
    return dataclasses.replace(fault, t0=max(0.0, fault.t0 + dt)) if hasattr(fault, "t0") else fault


def _single_fault(decision: str) -> bool:
    return decision not in (NO_FAULT, "unknown") and "|" not in decision and not decision.startswith(MULTIPLE_FAULTS)


def _correct(decision: str, truth: str) -> bool:
    """Whether *decision* isolates *truth*: the fault itself, or for several faults (``"f_a+f_b"``) a
    multiple-fault decision whose one set is exactly them."""
    if "+" not in truth:
        return decision == truth
    return decision_sets(decision) == [frozenset(truth.split("+"))] and decision.startswith(MULTIPLE_FAULTS)


def _true_size(scenario: Any) -> tuple[float, str] | None:
    """``(size, kind)`` of a scenario's one fault as a fault estimate states it: an additive step (a sensor or
    actuator offset, a process step) by its size (``"offset"``), an actuator gain fault by its factor
    (``"gain"``); None for any other scenario."""
    from .injection import ActuatorGain, ActuatorOffset, ProcessFault, SensorOffset

    faults = getattr(scenario, "faults", ())
    if len(faults) == 1 and isinstance(faults[0], (SensorOffset, ActuatorOffset, ProcessFault)):
        return float(faults[0].size), "offset"
    if len(faults) == 1 and isinstance(faults[0], ActuatorGain):
        return float(faults[0].factor), "gain"
    return None


def _result_row(res: Any, truth: str, pre: float, post: float, size: tuple[float, str] | None = None) -> dict:
    """The per-run columns of one scheme's MonitorResult.

    ``wrong_decision``: some sample after the onset named a single fault other than the true one (what a supervisor
    acting on every decision could have been misled by, even for one sample).  A sequential monitor's estimate of
    the isolated fault (``res.fault_estimate``) gives ``estimate`` (its size, or its gain), and against the true
    *size* ``(value, kind)`` (:func:`_true_size`) ``estimate_error`` and ``estimate_covers`` (whether its interval
    holds the true value; an estimate of the other kind holds nothing), and ``onset_error`` (s, against the
    record's true onset).
    """
    onset = res.record.fault_onset if res.record is not None else None
    wrong = False
    if truth != NO_FAULT and onset is not None:
        codes, labels = res.extra.get("decision_codes") or _factorize(res.decisions)
        after = {labels[c] for c in np.unique(codes[res.t >= onset])}
        wrong = any(_single_fault(d) and d != truth for d in after)       # several faults: any single name is wrong
    row = dict(isolated=res.isolated, detection_time=res.detection_time, false_alarms=res.false_alarm_count,
               pre_peak=pre, post_peak=post, first_decision=res.first_decision, isolation_time=res.isolation_time,
               n_candidates=len(res.candidates), wrong_decision=wrong)
    est = getattr(res, "fault_estimate", None)
    if est is not None and est.fault == truth:
        row["estimate"] = est.size
        if size is not None:
            value, kind = size
            same = getattr(est, "kind", "offset") == kind
            row["estimate_error"] = est.size - value if same else float("nan")
            row["estimate_covers"] = bool(same and est.low <= value <= est.high)
        if onset is not None:
            row["onset_error"] = est.onset - onset
    return row


def _peaks(res: Any, mask: float) -> tuple[float, float]:
    """Largest |r_i| / theta_i before the onset (after the mask) and after it: for the threshold sweep (theta_i(t)
    of a robust evaluation with a model-error bound)."""
    upper = res.extra.get("upper_thresholds")
    R = np.abs(np.nan_to_num(res.residuals)) / (res.thresholds if upper is None else upper)
    onset = res.record.fault_onset if res.record is not None else None
    t = res.t
    pre = (t - t[0] >= mask) & (t < (onset if onset is not None else np.inf))     # the mask from the first sample
    post = (t >= onset) if onset is not None else np.zeros(len(t), bool)
    if res.extra.get("bank") is not None:
        # a bank "fires" when the fault-free mode's residual leaves its band
        R = R[:, :1]
    return (float(R[pre].max()) if pre.any() else 0.0, float(R[post].max()) if post.any() else 0.0)


def _check_samples(res: Any) -> None:
    if res.invalid_samples >= len(res.t):
        raise SimulationError(f"every one of the {len(res.t)} samples was invalid (non-finite data or residuals)")


def _run_chunk(run_task: Callable[[Any], list[dict]], tasks: list, blas_threads: int | None = 1) -> list[dict]:
    """The rows of the runs of a chunk (``run_task(task)`` each); in a worker, with one BLAS thread (two workers each
    spinning two OpenBLAS threads on two cores made the parallel campaign slower than the serial one)."""
    from threadpoolctl import threadpool_limits

    out = []
    with threadpool_limits(blas_threads) if blas_threads else contextlib.nullcontext():
        for task in tasks:
            out.extend(run_task(task))
    return out


@dataclass(frozen=True)
class CampaignLabels:
    """How a campaign's tables and figures name its times, fault sizes and scenario classes.

    The defaults fit any model: times in seconds, fault sizes as plain numbers, every scenario its own class.  A
    campaign on a model passes the unit its faults' signals declare (``[signals] unit``); a plant's own campaign
    passes its own.

    Parameters
    ----------
    time_unit : str
        Unit of the times in :meth:`CampaignResult.winners` and the figures.
    time_scale : float
        Factor from seconds to *time_unit* (1e3 for ms).
    size_label : str
        The x-axis label of the detection time against fault size.
    sized, unsized : str, optional
        Regular expressions on the scenario names: the scenarios plotted against their size (default: every faulty
        scenario with a size), less those matching *unsized*.
    sized_title : str
        Appended to the title of that figure (what its scenarios are).
    scenario_class : callable, optional
        ``name -> class`` of a scenario for the winners and the threshold sweep ("other": a class of its own in the
        winners); default: every scenario "other".
    size_axis : callable, optional
        ``name -> x-axis label`` of a sized scenario's row of panels in the size figure (one row per label, so that
        sizes in different units never share an axis); default: *size_label* for every scenario.

    Examples
    --------
    >>> CampaignLabels().time_unit, CampaignLabels(size_label="offset [m]").size_label
    ('s', 'offset [m]')
    """

    time_unit: str = "s"
    time_scale: float = 1.0
    size_label: str = "fault size"
    sized: str | None = None
    unsized: str | None = None
    sized_title: str = ""
    scenario_class: Callable[[str], str] | None = None
    size_axis: Callable[[str], str] | None = None

    def __post_init__(self) -> None:
        for what in ("time_unit", "size_label", "sized_title"):
            if not isinstance(getattr(self, what), str):
                raise SimulationError(f"CampaignLabels {what} must be a string, got {getattr(self, what)!r}")
        ts = self.time_scale
        if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not (math.isfinite(ts) and ts > 0):
            raise SimulationError(f"CampaignLabels time_scale must be a positive number, got {ts!r}")
        for what in ("sized", "unsized"):
            v = getattr(self, what)
            if v is not None:
                try:
                    re.compile(v)
                except (TypeError, re.error):
                    raise SimulationError(f"CampaignLabels {what} must be a regular expression, got {v!r}") from None
        for what in ("scenario_class", "size_axis"):
            v = getattr(self, what)
            if v is not None and not callable(v):
                raise SimulationError(f"CampaignLabels {what} must be a function of the scenario name, got {v!r}")

    def classify(self, name: str) -> str:
        """The class of the scenario *name* ("other" without a *scenario_class*)."""
        return self.scenario_class(name) if self.scenario_class is not None else "other"


@dataclass
class CampaignResult:
    """``.runs`` (one row per run and scheme) and ``.summary`` (one row per scheme and scenario), pandas DataFrames.

    Summary columns: ``false_alarm_rate`` (alarm onsets per hour of fault-free operation after the mask, no
    debounce), ``false_alarm_run_rate`` (fraction of runs with at least one), ``missed_detection_rate``,
    ``mean_detection_time`` and ``p95_detection_time`` (s, detected runs), ``isolation_rate`` (isolated == the
    true fault; for several faults ``"f_a+f_b"``, the decision ``"more than one fault: {f_a, f_b}"``; for
    fault-free scenarios: "no fault"), ``mean_isolation_time`` (s from the onset until the decision
    first named the isolated fault), ``wrong_isolation_rate`` (runs whose isolation is a single fault other than the
    true one), ``wrong_decision_run_rate`` (runs in which any sample after the onset named a single wrong fault),
    ``mean_candidates`` (size of the verdict's candidate set, detected runs), where a sequential monitor states
    fault estimates ``estimated_run_rate`` (runs with an estimate of the true fault), ``estimate_coverage`` (of
    those, for an additive step fault, the fraction whose stated interval holds the true size),
    ``mean_abs_estimate_error`` (fault units) and ``mean_abs_onset_error`` (s), ``out_of_range`` and
    ``out_of_range_run_rate`` (samples per run, and the fraction of runs, with a reading outside its declared
    ``[signals]`` range after the mask and before the onset: where the campaign checks them), ``sensors`` and
    ``cost`` (per scheme, only where the campaign states them, per scheme), ``errors``.  :meth:`notes` says where
    false alarms coincide with readings out of range and which evaluations the figures have no usable run of.

    Parameters
    ----------
    runs, summary : pandas.DataFrame
        One row per run and scheme; one row per scheme and scenario (the columns above).
    meta : dict
        What the campaign ran (runs, seed, duration, schemes, scenarios, ...).
    labels : CampaignLabels
        The units and names of its tables and figures.

    Examples
    --------
    >>> rows = [dict(scenario="no_fault", run=0, seed=0, truth="no fault", size=None, scheme="s", error="",
    ...              fault_free_s=1800.0, false_alarms=1, isolated="no fault")] * 2     # two runs, as a campaign gives them
    >>> res = CampaignResult(*_summarize(rows, 1800.0))
    >>> res.to_markdown().splitlines()[0].startswith("| scheme")
    True
    """

    runs: Any
    summary: Any
    meta: dict = field(default_factory=dict)
    labels: CampaignLabels = field(default_factory=CampaignLabels)

    def to_markdown(self) -> str:
        cols = ["scheme", "evaluation", "scenario", "runs", "false_alarm_rate", "false_alarm_run_rate", "missed_detection_rate",
                "mean_detection_time", "p95_detection_time", "isolation_rate", "mean_isolation_time",
                "wrong_isolation_rate", "wrong_decision_run_rate", "mean_candidates", "estimated_run_rate",
                "estimate_coverage", "mean_abs_estimate_error", "mean_abs_onset_error", "out_of_range", "sensors", "cost",
                "errors"]
        cols = [c for c in cols if c in self.summary]     # out_of_range, sensors and cost only where the campaign states them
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
        >>> rows = [dict(scenario="no_fault", run=0, seed=0, truth="no fault", size=None, scheme="s", error="",
        ...              fault_free_s=1800.0, false_alarms=1, isolated="no fault")] * 2     # two runs, as a campaign gives them
        >>> res = CampaignResult(*_summarize(rows, 1800.0))
        >>> list(res.winners().columns)[:4]
        ['scenario class', 'scheme', 'isolation rate [%]', 'mean detection time [s]']
        """
        import pandas as pd

        s = self.summary.copy()
        s["label"] = _label(s)
        classify = self.labels.classify
        s["class"] = [c if c != "other" else n for n, c in zip(s["scenario"], s["scenario"].map(classify))]
        det = f"mean detection time [{self.labels.time_unit}]"
        rows = []
        for cls, g in s.groupby("class", sort=True):
            for lab, h in g.groupby("label", sort=True):
                rows.append({"scenario class": cls, "scheme": lab,
                             "isolation rate [%]": 100 * float(h["isolation_rate"].mean()),
                             det: self.labels.time_scale * float(h["mean_detection_time"].mean()),
                             "false alarms [1/h]": float(h["false_alarm_rate"].mean())})
        df = pd.DataFrame(rows)
        if df.empty:
            return df
        df["wins"] = False
        for _, g in df.groupby("scenario class"):
            fa = g["false alarms [1/h]"].fillna(np.inf)
            key = g.assign(noisy=fa > WIN_MAX_FALSE_ALARMS, fa=fa, dt=g[det].fillna(np.inf))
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
            cells = [("-" if math.isnan(r[c]) else f"{r[c]:.3g}") if isinstance(r[c], float) else str(r[c]) for c in cols]
            if r["wins"]:
                cells[1] = f"**{cells[1]}**"
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def plot(self, outdir: str | Path) -> list[Path]:
        """Detection and isolation time against fault size (log scale, per scheme; one row of panels per size unit,
        :attr:`CampaignLabels.size_axis`), and the threshold sweep per scenario class (false-alarm runs against
        detected runs as every threshold is scaled by 0.3 ... 5, the nominal thresholds marked), in the units of
        :attr:`labels`; a scheme or evaluation without a usable run is named in the figure (and in :meth:`notes`).
        The paths of the two PNG files written into *outdir*."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out = writable_dir(outdir, "output folder", SimulationError)
        runs = self.runs[self.runs["error"] == ""]
        colors = {s: f"C{k}" for k, s in enumerate(sorted(set(_label(runs))))}     # one colour per scheme
        paths = []
        for draw, name in ((self._plot_time_vs_size, "campaign_detection_time_vs_size.png"),
                           (self._plot_threshold_sweep, "campaign_threshold_sweep.png")):
            fig = draw(plt, runs, colors)
            paths.append(save_figure(fig, out / name, 110, SimulationError))
            plt.close(fig)
        return paths

    def notes(self) -> list[str]:
        """What the tables and figures do not show by themselves: the scenarios whose false alarms coincide with
        readings outside their declared ranges (the monitor reads such a reading as a fault of that signal), and
        every scheme or evaluation a figure has no usable run of, with the reason.

        Examples
        --------
        >>> rows = [dict(scenario="no_fault", run=0, seed=0, truth="no fault", size=None, scheme="s", error="",
        ...              fault_free_s=1800.0, false_alarms=1, isolated="no fault")] * 2     # two runs, as a campaign gives them
        >>> CampaignResult(*_summarize(rows, 1800.0)).notes()
        ['detection time against fault size: no scenario with a fault size', 'threshold sweep: no faulty scenario']
        """
        runs = self.runs[self.runs["error"] == ""]
        out = []
        if "alarms_out_of_range" in runs:
            for lab, g in runs.groupby(_label(runs), sort=True):
                hit = g[g["alarms_out_of_range"].fillna(False).astype(bool)]
                if len(hit):
                    names = sorted({n for s in hit["out_of_range_signals"] for n in str(s).split(", ") if n})
                    scen = sorted(set(hit["scenario"]))
                    where = ", ".join(scen[:3]) + (f" and {len(scen) - 3} more" if len(scen) > 3 else "")
                    out.append(f"{lab}: the false alarms of {len(hit)} of {len(g)} runs ({where}) coincide with "
                               f"readings outside their declared [signals] range ({', '.join(names)}; "
                               f"{hit['out_of_range'].mean():.3g} samples per run): the monitor takes such a reading "
                               "for a fault of that signal; keep the inputs inside the ranges, or declare the ranges "
                               "the plant really has")
        size = self._unusable_sized(runs)
        out += [f"detection time against fault size: {n}" for n in size]
        out += [f"threshold sweep: {n}" for n in self._unusable_sweep(runs)]
        return out

    def _sized_runs(self, runs: Any) -> Any:
        """The runs plotted against their fault size (:attr:`labels` ``sized`` / ``unsized``)."""
        lab = self.labels
        if lab.sized is None:
            sized = runs[(runs["truth"] != NO_FAULT) & runs["size"].notna()]
        else:
            sized = runs[runs["scenario"].str.contains(lab.sized)]
        if lab.unsized is not None:
            sized = sized[~sized["scenario"].str.contains(lab.unsized)]
        return sized

    def _unusable_sized(self, runs: Any) -> list[str]:
        """The schemes (and evaluations) without a point in the size figure, each with its reason."""
        sized = self._sized_runs(runs)
        if not len(sized):
            return ["no scenario with a fault size"]
        out = []
        for s in sorted(set(_label(runs))):
            g = sized[_label(sized) == s]
            clean = g[g["false_alarms"].fillna(0) == 0]
            if not len(g):
                out.append(f"no usable run of {s} (no sized run)")
            elif not len(clean):
                out.append(f"no usable run of {s} (each of its {len(g)} runs false-alarmed before the onset)")
            elif clean["detection_time"].isna().all():
                out.append(f"no usable run of {s} (none of its {len(clean)} runs without a false alarm detected "
                           "the fault)")
        return out

    def _unusable_sweep(self, runs: Any) -> list[str]:
        """The schemes (and evaluations) without a curve in a panel of the threshold sweep, each with its reason."""
        classify = self.labels.classify
        classes = sorted({classify(s) for s in runs["scenario"]} - {"fault-free"})
        faulty_runs = runs[runs["truth"] != NO_FAULT]
        if not len(faulty_runs):
            return ["no faulty scenario"]
        free_all = runs[runs["truth"] == NO_FAULT]
        out = []
        for s in sorted(set(_label(runs))):
            if not (_label(free_all) == s).any():
                out.append(f"no usable run of {s} (no fault-free run)")
                continue
            for cls in classes:
                faulty = faulty_runs[faulty_runs["scenario"].map(classify) == cls]
                if len(faulty) and not (_label(faulty) == s).any():
                    out.append(f"scenario class {cls}: no usable run of {s} (no faulty run)")
        return out

    def _plot_time_vs_size(self, plt: Any, runs: Any, colors: dict) -> Any:
        """Mean detection and isolation time after the onset against the fault size, one line per scheme (and per
        fault, when the sized scenarios have several), one row of panels per size axis (a unit never shares an axis
        with another); the schemes without a usable run named in the figure."""
        lab = self.labels
        from matplotlib.ticker import FuncFormatter, SymmetricalLogLocator

        sized_all = self._sized_runs(runs)
        axis_of = lab.size_axis or (lambda _name: lab.size_label)
        groups = sorted({axis_of(n) for n in sized_all["scenario"]}) or [lab.size_label]
        notes = self._unusable_sized(runs)
        rows = len(groups)
        fig, axes = plt.subplots(rows, 2, figsize=(10, 3.4 * rows + 0.4 + 0.22 * len(notes)), sharey=True,
                                 squeeze=False)
        for row, group in zip(axes, groups):
            in_group = sized_all[sized_all["scenario"].map(axis_of) == group]
            sized = in_group[in_group["false_alarms"].fillna(0) == 0]    # already alarming before the onset: no time
            per_fault = sized["truth"].nunique() > 1
            keys = [_label(sized), sized["truth"]] if per_fault else _label(sized)
            styles = {f: ("o-", "s--", "^:", "D-.", "v-", "P--")[k % 6] for k, f in enumerate(sorted(set(sized["truth"])))}
            for ax, col, what in ((row[0], "detection_time", "detection"), (row[1], "isolation_time", "isolation")):
                for key, g in sized.groupby(keys) if len(sized) else ():
                    s, name = (key[0], f"{key[0]}: {key[1]}") if per_fault else (key, key)
                    agg = g.groupby("size")[col].mean().dropna()
                    if len(agg):       # a colour per scheme, a line style per fault
                        ax.plot(agg.index, agg.values * lab.time_scale, styles[key[1]] if per_fault else "o-",
                                label=name, color=colors[s])
                ax.set_yscale("symlog", linthresh=1.0)        # log above 1 time unit; a detection at the onset is 0
                ax.yaxis.set_major_locator(SymmetricalLogLocator(base=10, linthresh=1.0, subs=[1.0, 2.0, 5.0]))
                ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))   # readable within one decade too
                ax.set_xlabel(group)
                ax.set_title(f"mean {what} time after the onset", fontsize=9)
                ax.grid(alpha=0.3, which="both")
                if ax.get_lines():
                    ax.legend(fontsize=7)
                else:
                    why = (f"no run {'detected' if what == 'detection' else 'isolated'} the fault\n({len(sized)} runs "
                           "without a false alarm)" if len(sized) else
                           f"no usable run\n(each of the {len(in_group)} runs false-alarmed before the onset)"
                           if len(in_group) else "no run")
                    ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center", va="center", color="0.4", fontsize=8)
            row[0].set_ylabel(f"time after the fault onset [{lab.time_unit}]\n(log above 1 {lab.time_unit})")
        fig.suptitle(f"Detection and isolation time against fault size{lab.sized_title}\n"
                     "(runs without a false alarm before the onset)", fontsize=10)
        _note_figure(fig, notes)
        return fig

    def _plot_threshold_sweep(self, plt: Any, runs: Any, colors: dict) -> Any:
        """Per scenario class: the fraction of fault-free runs with a false alarm against the fraction of faulty
        runs detected, as every threshold is scaled by 0.3 ... 5 (from the runs' peaks), the nominal thresholds
        (x 1) marked; the schemes without a usable run named in the figure."""
        classify = self.labels.classify
        lam = np.geomspace(0.3, 5.0, 40)
        classes = sorted({classify(s) for s in runs["scenario"]} - {"fault-free"})
        free_all = runs[runs["truth"] == NO_FAULT]
        notes = self._unusable_sweep(runs)
        n = max(1, len(classes))
        fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 1, 4.0 + 0.22 * len(notes)), sharey=True, squeeze=False)
        styles = {s: (".-", "x--", "+:", "s-.")[k % 4] for k, s in enumerate(sorted(set(_label(runs))))}
        for ax, cls in zip(axes[0], classes):
            faulty_all = runs[(runs["truth"] != NO_FAULT) & (runs["scenario"].map(classify) == cls)]
            for s in sorted(set(_label(runs))):
                free = free_all[_label(free_all) == s]["pre_peak"].to_numpy(dtype=float)
                faulty = faulty_all[_label(faulty_all) == s]["post_peak"].to_numpy(dtype=float)
                if not len(free) or not len(faulty):
                    continue
                ax.plot([np.mean(free > v) for v in lam], [np.mean(faulty > v) for v in lam], styles[s], ms=4,
                        label=f"{s}", color=colors[s])
                ax.plot([np.mean(free > 1.0)], [np.mean(faulty > 1.0)], "o", ms=9, mfc="none", mec=colors[s], mew=1.5)
            if ax.get_lines():
                ax.plot([], [], "o", ms=9, mfc="none", mec="k", mew=1.5, label="nominal thresholds (x 1)")
            ax.set_title(f"scenario class: {cls}", fontsize=9)
            ax.set_xlim(-0.03, 1.03)
            ax.set_ylim(-0.03, 1.03)
            ax.set_xlabel("fault-free runs with a false alarm [-]")
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=6, title=cls, title_fontsize=7)
            else:
                ax.text(0.5, 0.5, "no usable run", transform=ax.transAxes, ha="center", va="center", color="0.4")
        axes[0][0].set_ylabel("faulty runs detected [-]")
        fig.suptitle("Threshold sweep per scenario class" + ("\n" if n < 3 else " ") + "(every threshold x 0.3 ... 5)")
        _note_figure(fig, notes)
        return fig


def _note_figure(fig: Any, notes: Sequence[str]) -> None:
    """Lay *fig* out with *notes* (what it cannot show) written under its panels."""
    import textwrap

    lines = [line for note in notes for line in textwrap.wrap(note, 150)]
    height = fig.get_figheight()
    bottom = min(0.4, (0.22 * len(lines) + 0.15) / height) if lines else 0.0
    if lines:
        fig.text(0.01, 0.01, "\n".join(lines), fontsize=7, va="bottom", ha="left", color="0.25")
    fig.tight_layout(rect=(0, bottom, 1, 1))


#: false alarms per hour above which a scheme cannot win a scenario class (an operator stops trusting it)
WIN_MAX_FALSE_ALARMS = 1.0


def _label(df):
    """Scheme names for the legends, with the evaluation when it is not the scheme's own ("fixed"; a model
    campaign's one scheme always names its evaluation)."""
    ev = df["evaluation"] if "evaluation" in df else None
    if ev is None:
        return df["scheme"]
    return df["scheme"].where((ev == "fixed") & (df["scheme"] != MODEL_SCHEME), df["scheme"] + " (" + ev.astype(str) + ")")


def _estimate_columns(ok: Any) -> dict:
    """Per scenario: ``estimated_run_rate`` (runs whose monitor stated an estimate of the true fault),
    ``estimate_coverage`` (of those with a known true size, the fraction whose interval holds it),
    ``mean_abs_estimate_error`` (fault units) and ``mean_abs_onset_error`` (s)."""
    def mean(col: str, f=abs) -> float:
        v = ok[col].dropna().astype(float) if col in ok else ()
        return float(np.mean([f(x) for x in v])) if len(v) else float("nan")
    return {"estimated_run_rate": float(ok["estimate"].notna().mean()) if len(ok) else float("nan"),
            "estimate_coverage": mean("estimate_covers", float), "mean_abs_estimate_error": mean("estimate_error"),
            "mean_abs_onset_error": mean("onset_error")}


def _summarize(rows: list[dict], duration: float, sensors: Mapping[str, int] | None = None,
               cost: Mapping[str, float] | None = None):
    """(runs, summary) DataFrames of a campaign's rows; *sensors* and *cost* per scheme as the campaign states them."""
    import pandas as pd

    sensors, cost = sensors or {}, cost or {}

    df = pd.DataFrame(rows)
    ranges = "out_of_range" in df          # readings against the declared ranges, where the campaign checks them
    estimates = "estimate" in df           # fault estimates, where a sequential monitor stated one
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
        # a run that was already alarming before the onset has no detection time to speak of (its "detection" at the
        # onset is the false alarm still on): detection times come from the runs without a false alarm before it
        clean = ok[ok["false_alarms"].fillna(0) == 0] if faulty else ok
        det = clean["detection_time"].dropna().astype(float)
        missed = float(ok["detection_time"].isna().mean()) if faulty and len(ok) else float("nan")
        iso = float(np.mean([_correct(str(d), truth) for d in ok["isolated"]])) if len(ok) else float("nan")
        out.append({
            "scheme": scheme, "evaluation": evaluation, "scenario": scen, "runs": len(g),
            "errors": int((g["error"] != "").sum()),
            "false_alarm_rate": fa_rate,
            "false_alarm_run_rate": float((ok["false_alarms"] > 0).mean()) if len(ok) else float("nan"),
            "missed_detection_rate": missed,
            "mean_detection_time": float(det.mean()) if faulty and len(det) else float("nan"),
            "p95_detection_time": float(np.percentile(det, 95)) if faulty and len(det) else float("nan"),
            "isolation_rate": iso,
            **({"sensors": sensors.get(scheme, 0)} if sensors else {}), **({"cost": cost.get(scheme, 0.0)} if cost else {}),
            "wrong_isolation_rate": float(np.mean([_single_fault(str(d)) and d != truth for d in ok["isolated"]]))
            if faulty and len(ok) else float("nan"),
            "wrong_decision_run_rate": float(ok["wrong_decision"].astype(bool).mean()) if faulty and len(ok) else float("nan"),
            "mean_candidates": float(ok.loc[ok["detection_time"].notna(), "n_candidates"].mean())
            if faulty and ok["detection_time"].notna().any() else float("nan"),
            "mean_isolation_time": float(ok["isolation_time"].dropna().astype(float).mean())
            if faulty and ok["isolation_time"].notna().any() else float("nan"),
            **(_estimate_columns(ok) if estimates else {}),
            **({"out_of_range": float(ok["out_of_range"].mean()) if len(ok) else float("nan"),
                "out_of_range_run_rate": float((ok["out_of_range"] > 0).mean()) if len(ok) else float("nan")}
               if ranges else {}),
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


def false_alarm_rates(result: CampaignResult, confidence: float = 0.95, by: Sequence[str] = ("scheme", "evaluation"),
                      stated: Callable[[dict], float | None] | None = None) -> Any:
    """Per scheme and evaluation (or the columns *by* of the runs): false alarms, fault-free hours, the rate per hour
    and its exact (Garwood) Poisson confidence interval, over every run of the campaign (fault-free time: after the
    mask and before any onset); with *stated*, the stated rate of each row and its :func:`rate_verdict`.

    Parameters
    ----------
    result : CampaignResult
        The campaign; runs that ended in an error are left out.
    confidence : float, default 0.95
        The confidence level of the interval, in (0, 1).
    by : sequence of str, default ("scheme", "evaluation")
        The columns of ``result.runs`` the rows group by (e.g. ``("scheme", "evaluation", "scenario")``).
    stated : callable, optional
        The stated false-alarm rate per hour of a row, from a mapping of the *by* columns to its values (None where
        the row states none).

    Returns
    -------
    pandas.DataFrame
        Columns *by*, ``false_alarms``, ``hours``, ``rate_per_hour``, ``ci_low``, ``ci_high`` (and with *stated*:
        ``stated_per_hour``, NaN where none is stated, and ``verdict``).

    Examples
    --------
    >>> rows = [dict(scenario="no_fault", run=0, seed=0, truth="no fault", size=None, scheme="s", error="",
    ...              fault_free_s=1800.0, false_alarms=1, isolated="no fault")] * 2     # two runs, as a campaign gives them
    >>> res = CampaignResult(*_summarize(rows, 1800.0))
    >>> false_alarm_rates(res)[["scheme", "false_alarms", "hours", "rate_per_hour"]].values.tolist()
    [['s', 2, 1.0, 2.0]]
    >>> false_alarm_rates(res, stated=lambda row: 0.1)["verdict"].tolist()
    ['ABOVE the stated rate']
    """
    import pandas as pd

    if not isinstance(result, CampaignResult):
        raise SimulationError(f"result must be a CampaignResult, got {type(result).__name__}")
    if not 0 < confidence < 1:
        raise SimulationError(f"confidence must be in (0, 1), got {confidence!r}")
    by = [by] if isinstance(by, str) else list(by)
    missing = [c for c in by if c not in result.runs.columns]
    if not by or missing:
        raise SimulationError(f"by must name columns of the campaign's runs, got {by!r} (missing {missing})")
    out = []
    df = result.runs[result.runs["error"] == ""]
    for key, g in df.groupby(by, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        k = int(g["false_alarms"].sum())
        hours = float(g["fault_free_s"].sum()) / 3600.0
        lo, hi = _poisson_interval(k, hours, confidence)
        row = {**dict(zip(by, key)), "false_alarms": k, "hours": hours,
               "rate_per_hour": k / hours if hours else float("nan"), "ci_low": lo, "ci_high": hi}
        if stated is not None:
            rate = stated(dict(zip(by, key)))
            row["stated_per_hour"] = float("nan") if rate is None else float(rate)
            row["verdict"] = rate_verdict(k, hours, rate, confidence)
        out.append(row)
    return pd.DataFrame(out)


def _poisson_interval(k: int, hours: float, confidence: float = 0.95) -> tuple[float, float]:
    """The exact (Garwood) two-sided interval of a Poisson rate per hour, *k* events in *hours* (NaN for no hours)."""
    from scipy.stats import chi2

    if not hours > 0:
        return float("nan"), float("nan")
    a = 1 - confidence
    lo = 0.0 if k == 0 else float(chi2.ppf(a / 2, 2 * k)) / 2
    hi = float(chi2.ppf(1 - a / 2, 2 * k + 2)) / 2
    return lo / hours, hi / hours


#: the verdicts of :func:`rate_verdict`
VERDICT_CONFIRMED, VERDICT_BELOW, VERDICT_ABOVE = "confirmed", "below (conservative)", "ABOVE the stated rate"


def rate_verdict(false_alarms: int, hours: float, stated: float | None, confidence: float = 0.95) -> str:
    """The verdict on a stated false-alarm rate from *false_alarms* counted in *hours*: ``"confirmed"`` where the
    stated rate lies in the exact Poisson interval of the measured one, ``"below (conservative)"`` where the interval
    lies below it (a robust monitor's stated rate is an upper bound), ``"ABOVE the stated rate"`` where the interval
    lies above it; ``""`` where nothing is stated (or no hours were run).

    Parameters
    ----------
    false_alarms : int
        False alarms counted (>= 0).
    hours : float
        The fault-free hours they were counted in.
    stated : float or None
        The stated rate per hour (None: none stated).
    confidence : float, default 0.95
        The confidence level of the interval, in (0, 1).

    Returns
    -------
    str

    Examples
    --------
    >>> [rate_verdict(k, 100.0, 0.1) for k in (10, 0, 30)]
    ['confirmed', 'below (conservative)', 'ABOVE the stated rate']
    """
    if isinstance(false_alarms, bool) or int(false_alarms) != false_alarms or false_alarms < 0:
        raise SimulationError(f"false_alarms must be an integer >= 0, got {false_alarms!r}")
    if not 0 < confidence < 1:
        raise SimulationError(f"confidence must be in (0, 1), got {confidence!r}")
    if stated is None or not math.isfinite(float(stated)) or not hours > 0:
        return ""
    lo, hi = _poisson_interval(int(false_alarms), float(hours), confidence)
    if hi < stated:
        return VERDICT_BELOW
    if lo > stated:
        return VERDICT_ABOVE
    return VERDICT_CONFIRMED


def late_scenarios(scenarios: Sequence[Scenario], duration: float) -> list[tuple[str, float]]:
    """``(name, latest onset)`` of the scenarios whose fault onsets (nominal onset + ``onset_spread``) can fall at or
    after the end of a run of *duration* seconds: those faults could not be seen at all.

    Parameters
    ----------
    scenarios : sequence of Scenario
        The scenarios checked.
    duration : float
        Seconds of each run.

    Returns
    -------
    list of (str, float)
        The late scenarios' names and latest onsets (seconds), empty when none is late.

    Examples
    --------
    >>> from fdi_symbolic.injection import SensorOffset
    >>> late_scenarios([Scenario("h3", (SensorOffset("h3", 0.01, 15.0),))], duration=10.0)
    [('h3', 18.0)]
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


def _model_run(model: Any, monitors: Mapping[str, Any], scenario: Scenario, run: int, seed: int, duration: float,
               inputs: Any, disturbances: Any) -> list[dict]:
    """One run of one scenario on the model's own plant (simulate_model), seen by the monitor of every evaluation."""
    from .plant import simulate_model
    from .robust import input_profile, signals_over

    rng = np.random.default_rng(seed)
    dt = rng.uniform(-scenario.onset_spread, scenario.onset_spread) if scenario.faults else 0.0
    faults = tuple(_shift(f, dt) for f in scenario.faults)
    e = scenario.model_error
    params = {k: v * float(rng.uniform(1 - e, 1 + e)) for k, v in model.nominal.items()} if e > 0 else None
    if scenario.declared_box:
        params = declared_plant(model, run, rng)
    first = next(iter(monitors.values()))
    Ts, mask = first.Ts, first.mask
    t = np.arange(int(round(duration / Ts))) * Ts
    base = {"scenario": scenario.name, "run": run, "seed": seed, "truth": scenario.truth,
            "onset": (faults[0].t0 if faults else None), "size": scenario.size, "scheme": MODEL_SCHEME,
            "evaluation": "fixed", "error": ""}
    try:
        noise = {k: v * scenario.noise for k, v in model.noise.items()}
        rec = simulate_model(model, input_profile(model, inputs, t), Ts, faults, noise,
                             signals_over(disturbances, t, model.nd, "disturbances"), seed, params)
    except Exception as exc:  # a failing scenario is reported, not dropped
        return [{**base, "evaluation": ev, "error": f"{type(exc).__name__}: {exc}"} for ev in monitors]
    onset = rec.fault_onset if rec.fault_onset is not None else duration
    window = (rec.t - rec.t[0] >= mask) & (rec.t < onset)        # where false alarms are counted
    outside, names = _out_of_range(model, rec, window)
    out = []
    for ev, mon in monitors.items():
        row = {**base, "evaluation": ev}
        try:
            res = mon.run(rec)
            _check_samples(res)
            pre, post = _peaks(res, mask)
        except Exception as exc:  # a failing scenario is reported, not dropped
            out.append({**row, "error": f"{type(exc).__name__}: {exc}"})
            continue
        codes, labels = res.extra.get("decision_codes") or _factorize(res.decisions)
        alarmed = np.asarray([lab != NO_FAULT for lab in labels], bool)[codes]
        out.append({**row, "fault_free_s": max(0.0, onset - mask),
                    **_result_row(res, scenario.truth, pre, post, _true_size(scenario)),
                    "out_of_range": int(outside.sum()), "out_of_range_signals": ", ".join(names),
                    "alarms_out_of_range": bool((alarmed & outside).any())})
    return out


def _out_of_range(model: Any, rec: Any, window: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The samples of *window* at which some reading (output or input) of *rec* is outside its declared ``[signals]``
    range, and the names of those signals."""
    outside = np.zeros(len(rec.t), bool)
    names = []
    for data, signals in ((rec.y, model.outputs), (rec.u, model.inputs)):
        for j, k in enumerate(signals):
            declared = _declared(model, k)
            if declared is None:
                continue
            x = np.asarray(data[:, j], dtype=float)
            bad = window & np.isfinite(x) & ((x < declared[0]) | (x > declared[1]))
            if bad.any():
                outside |= bad
                names.append(k)
    return outside, names


#: runs of a ``declared_box`` scenario at corners of the declared uncertainty box (the rest inside it)
DECLARED_CORNERS = 8


def declared_plant(model: Any, run: int, rng: np.random.Generator) -> dict[str, float]:
    """The parameters of run *run* of a ``declared_box`` scenario: the declared parameters at a corner of their box
    for the first ``DECLARED_CORNERS`` runs (every corner in turn for three parameters or fewer, else corners drawn
    with *rng*), uniformly inside it after; the others nominal.

    Parameters
    ----------
    model : TransferMatrixModel
        A model with declared parameter bounds (``model.parameter_bounds``).
    run : int
        The run's index within its scenario.
    rng : numpy.random.Generator
        The run's random generator.

    Returns
    -------
    dict of str to float

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2.0, "T": 5.0}, positive=["K", "T"])
    >>> m.declare_uncertainty(parameters={"K": 0.1})
    >>> [declared_plant(m, r, np.random.default_rng(0))["K"] for r in (0, 1)], declared_plant(m, 0, None)["T"]
    ([1.8, 2.2], 5.0)
    """
    bounds = dict(model.parameter_bounds)
    if not bounds:
        raise SimulationError(f"model {model.name!r} declares no parameter uncertainty: a declared_box scenario needs "
                              "[parameters.X] uncertainty (or min/max) in the model file, or "
                              "model.declare_uncertainty(...)")
    names = sorted(bounds)
    out = {k: float(v) for k, v in model.nominal.items()}
    corners = min(DECLARED_CORNERS, 2 ** len(names))
    if run < corners:
        bits = run if len(names) <= 3 else int(rng.integers(0, 2 ** min(len(names), 62)))
        for i, k in enumerate(names):
            out[k] = float(bounds[k][(bits >> i) & 1])
    else:
        for k in names:
            out[k] = float(rng.uniform(*bounds[k]))
    return out


def _check_size(per: int, n_scenarios: int, duration: float, Ts: float) -> int:
    """Refuse a campaign beyond MAX_RUN_SAMPLES or MAX_CAMPAIGN_SAMPLES before any work; the samples of one run."""
    total = per * n_scenarios
    samples = int(round(duration / Ts))
    if samples > MAX_RUN_SAMPLES:
        raise SimulationError(f"a run of {duration:g} s at Ts = {Ts:g} s has {samples} samples, above the limit of "
                              f"{MAX_RUN_SAMPLES} (campaign.MAX_RUN_SAMPLES: about {WORKER_BYTES_PER_SAMPLE} bytes per "
                              "sample in memory); shorten the duration or lengthen Ts")
    if total * samples > MAX_CAMPAIGN_SAMPLES:
        raise SimulationError(f"{total} runs of {samples} samples ({total * samples:.3g} samples) are above the limit "
                              f"of {MAX_CAMPAIGN_SAMPLES:.0e} samples per campaign (campaign.MAX_CAMPAIGN_SAMPLES: "
                              "about a week of one core); fewer or shorter runs")
    return samples


def run_tasks(run_task: Callable[[Any], list[dict]], tasks: Iterable, total: int, samples_per_run: int,
              scheduler: Any = None, workers: int | None = None, progress: bool = True,
              warm: Callable[[], Any] | None = None) -> list[dict]:
    """The rows of every task, ``run_task(task)`` each, run in chunks of ``_CHUNK`` tasks: in this process, over a
    local pool of worker processes, or on a Dask cluster.

    Parameters
    ----------
    run_task : callable
        ``task -> list of row dicts``; a module-level function (workers receive it by reference).
    tasks : iterable
        The tasks, taken lazily as workers finish earlier ones (never all built at once).
    total : int
        How many tasks *tasks* holds (the progress bar and the number of chunks).
    samples_per_run : int
        Samples of one run (the memory each local worker needs, :func:`campaign_workers`).
    scheduler : None, "local", a ``tcp://host:port`` address or a ``distributed.Client``
        ``None``/``"local"``: a process pool over *workers* cores (default all; lowered with a
        :class:`~fdi_symbolic.errors.CampaignWarning` to what the cores and memory hold).
    workers : int, optional
        Local worker processes (default: all cores), lowered to what the cores and memory hold.
    progress : bool
        A progress bar (:func:`fdi_symbolic.progress.progress_bar`: tqdm in a terminal or notebook, plain lines
        otherwise).
    warm : callable, optional
        Called once before a local pool starts: what it builds in this process, forked workers inherit.

    Examples
    --------
    >>> run_tasks(lambda k: [{"task": k}], range(3), 3, 10, workers=1, progress=False)
    [{'task': 0}, {'task': 1}, {'task': 2}]
    """
    import warnings

    from .errors import CampaignWarning

    if not callable(run_task):
        raise SimulationError(f"run_task must be a function of a task, got {run_task!r}")
    if isinstance(total, bool) or not isinstance(total, int) or total < 0:
        raise SimulationError(f"total must be a number of tasks >= 0, got {total!r}")
    chunks = _batches(tasks, _CHUNK)
    local = scheduler is None or scheduler == "local"
    n = 1
    if local:
        n, note = campaign_workers(workers, samples_per_run)
        if note:
            warnings.warn(note, CampaignWarning, stacklevel=3)
        n = min(n, math.ceil(total / _CHUNK))
    client, own = (None, False) if local else _dask_client(scheduler)
    bar = progress_bar(total, "campaign runs", "run", show=True, leave=True) if progress else None
    try:
        if not local:
            return _dask_rows(run_task, chunks, client, own, bar)
        if n <= 1:
            return _serial_rows(run_task, chunks, bar)
        if warm is not None:
            warm()
        return _pool_rows(run_task, chunks, n, bar)
    finally:
        if bar:
            bar.close()


def _serial_rows(run_task: Callable, chunks: Iterable[list], bar: Any) -> list[dict]:
    """The rows of every chunk, in this process (with the caller's BLAS threads)."""
    rows: list[dict] = []
    for ch in chunks:
        rows.extend(_run_chunk(run_task, ch, blas_threads=None))
        if bar:
            bar.update(len(ch))
    return rows


def _pool_rows(run_task: Callable, chunks: Iterable[list], n: int, bar: Any) -> list[dict]:
    """The rows of every chunk, over *n* local worker processes, in order."""
    rows: list[dict] = []
    for ch, out in _pool_map(functools.partial(_run_chunk, run_task), chunks, n):
        rows.extend(out)
        if bar:
            bar.update(len(ch))
    return rows


def _dask_rows(run_task: Callable, chunks: Iterator[list], client: Any, own: bool, bar: Any) -> list[dict]:
    """The rows of every chunk, on a Dask cluster: a window of chunks in flight, the next one submitted as each
    finishes (rows in completion order); the client is closed if this campaign opened it."""
    try:
        from distributed import as_completed

        window = max(64, _IN_FLIGHT_PER_WORKER * len(client.scheduler_info().get("workers", {})))
        rows: list[dict] = []
        sizes = {}
        first = []
        for ch in itertools.islice(chunks, window):
            fut = client.submit(_run_chunk, run_task, ch, pure=False)
            sizes[fut.key] = len(ch)
            first.append(fut)
        pending = as_completed(first)
        for fut in pending:
            rows.extend(fut.result())
            if bar:
                bar.update(sizes.pop(fut.key))
            nxt = next(chunks, None)
            if nxt is not None:
                new = client.submit(_run_chunk, run_task, nxt, pure=False)
                sizes[new.key] = len(nxt)
                pending.add(new)
        return rows
    finally:
        if own:
            client.close()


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

    Parameters
    ----------
    workers : int or None
        The processes asked for, a positive integer (``None``: all cores).
    samples_per_run : int
        Samples of one run (the memory a worker needs).

    Returns
    -------
    tuple of (int, str)
        The number of workers and the note.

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
                              f"{MAX_CAMPAIGN_RUNS} runs per campaign (campaign.MAX_CAMPAIGN_RUNS: every run's result "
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
                       thresholds: Any = None, margin: float = 1.5, progress: bool = True,
                       mask: float | None = None, evaluations: Sequence[str] | None = None,
                       input_range: Any = None,
                       false_alarms_per_hour: float | None = None, nuisance: float | None = None) -> CampaignResult:
    """A Monte-Carlo campaign on an engineer's own model: its default design (the model file's ``[design]``, residuals
    in the units of the faults they read), realized at the model's ``[runtime] Ts``, with its ``[runtime] mask``,
    run on :func:`~fdi_symbolic.plant.simulate_model` records of every scenario, each record seen by the monitor of
    every evaluation (:mod:`fdi_symbolic.robust`: ``fixed``, ``fixed-robust``, ``adaptive``).

    Each run draws the fault onsets within ``+-onset_spread``, the plant (``model_error``: every parameter with a
    nominal value within ``+-model_error`` of it; ``declared_box``: the declared parameters inside their declared
    box), and sensor noise of ``noise`` times the model's declared ``[signals] noise``.  The ``fixed`` thresholds are
    *thresholds*, or ``margin`` times the largest fault-free residual of a nominal run (seed 0 of the campaign's seed
    stream, as in the paper's experiment 1).  The runs are simulated in this process (a linear plant simulates a
    20-minute run in milliseconds).  Signals are absolute: the model's ``[runtime] operating_point`` is added by the
    simulator and subtracted by the monitors.

    Parameters
    ----------
    model : TransferMatrixModel
        The model, with nominal parameter values and a ``[runtime]`` sample time and mask.
    scenarios : sequence of Scenario
        The scenarios, with unique names.
    runs : int, default 100
        Runs in all, split evenly over the scenarios (rounded up per scenario).
    seed : int, default 0
        Base of every run's seed (>= 0): the same seed gives the same campaign.
    duration : float, optional
        Seconds of each run, above the mask (default: the model file's ``[campaign] duration``, else 20 masks).
    inputs : array_like or callable, optional
        The model's absolute inputs, an ``(N, nu)`` array or a function of the time vector (``None``: held at the
        operating point, 0 for inputs without one).
    disturbances : array_like or callable, optional
        The model's disturbances, as *inputs* (``None``: zeros).
    thresholds : sequence of float, optional
        The ``fixed`` thresholds, one per residual (``None``: calibrated on a nominal fault-free run).
    margin : float, default 1.5
        Factor on the largest fault-free residual when the thresholds are calibrated.
    progress : bool, default True
        A progress bar over the runs.
    mask : float, optional
        Seconds from each run's first sample without flags (default: the model file's ``[runtime] mask``; a model
        without one needs it).
    evaluations : sequence of str, optional
        Subset of ``("fixed", "fixed-robust", "adaptive", "cusum")`` (default: all four where the model declares its
        uncertainty and sensor noise, else ``fixed``); one row of the summary each (column ``evaluation``).
    input_range : mapping input -> (min, max), optional
        The absolute inputs the ``fixed-robust`` thresholds hold over (default: the range of *inputs*).
    false_alarms_per_hour : float, optional
        The false-alarm onsets per hour of the whole monitor the noise part of the robust thresholds is set for
        (default: :data:`~fdi_symbolic.robust.ROBUST_FALSE_ALARMS_PER_HOUR`, as :func:`~fdi_symbolic.robust.model_monitors`).
    nuisance : float, optional
        Seconds: the cusum monitor's GLR windows with the model-error bound's terms as nuisance parameters
        (:func:`~fdi_symbolic.robust.model_monitors`'s ``nuisance``); default: none.

    Returns
    -------
    CampaignResult

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> from fdi_symbolic.injection import SensorOffset
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> res = run_model_campaign(m, [Scenario("h3_1cm", (SensorOffset("h3", 0.01, 600.0),), onset_spread=60.0)],
    ...                          runs=2, duration=1200.0, progress=False, evaluations=["fixed"])
    >>> res.summary[["scenario", "missed_detection_rate", "isolation_rate"]].values.tolist()
    [['h3_1cm', 0.0, 1.0]]
    """
    from .model import TransferMatrixModel
    from .robust import ROBUST_FALSE_ALARMS_PER_HOUR, _check_evaluations, model_monitors

    if not isinstance(model, TransferMatrixModel):
        raise SimulationError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    if false_alarms_per_hour is None:
        false_alarms_per_hour = ROBUST_FALSE_ALARMS_PER_HOUR
    fa = false_alarms_per_hour
    if isinstance(fa, bool) or not isinstance(fa, (int, float)) or not (math.isfinite(fa) and fa > 0):
        raise SimulationError(f"false_alarms_per_hour must be a positive finite number, got {fa!r}")
    scenarios = _check_campaign(scenarios, runs, seed)
    if evaluations is not None:
        evaluations = _check_evaluations(evaluations)
    if any(sc.declared_box for sc in scenarios):
        declared_plant(model, 0, np.random.default_rng(0))      # refused at once without declared uncertainty
    mask = _model_mask(model, mask)
    if duration is None:
        duration = model.options.campaign.duration or 20.0 * mask
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (mask < duration <= 1e7):
        raise SimulationError(f"duration must be a number of seconds above the {mask:g} s mask, got {duration!r}")
    _refuse_late(scenarios, duration)
    per = max(1, math.ceil(runs / len(scenarios)))
    Ts = model.sample_time
    if Ts is None:
        raise SimulationError(f"model {model.name!r} has no sample time: add [runtime] Ts to the model file")
    _check_size(per, len(scenarios), float(duration), float(Ts))
    mons = model_monitors(model, inputs, float(duration), margin, mask=mask, seed=_seed(seed, "calibration", 0),
                          evaluations=evaluations, fixed=thresholds, disturbances=disturbances,
                          input_range=input_range, false_alarms_per_hour=float(false_alarms_per_hour),
                          nuisance=nuisance)
    evs = mons.evaluations if evaluations is None else evaluations
    monitors = {ev: mons.monitor(ev) for ev in evs}
    bar = progress_bar(per * len(scenarios), "campaign runs", "run", show=True, leave=True) if progress else None
    rows = []
    for sc in scenarios:
        for r in range(per):
            rows.extend(_model_run(model, monitors, sc, r, _seed(seed, sc.name, r), float(duration), inputs,
                                   disturbances))
            if bar:
                bar.update(1)
    if bar:
        bar.close()
    df, summary = _summarize(rows, duration)
    return CampaignResult(df, summary, {"runs_per_scenario": per, "runs_requested": runs,
                                        "runs_total": per * len(scenarios), "seed": seed, "duration": duration,
                                        "schemes": [MODEL_SCHEME], "scenarios": [s.name for s in scenarios],
                                        "model": model.name, "evaluations": list(evs),
                                        "thresholds": {ev: mons.thresholds(ev).tolist() for ev in evs},
                                        "mask": mask,
                                        "scenario_faults": {sc.name: _describe(sc, model.units, _parameter_units(model))
                                                            for sc in scenarios}},
                          model_labels(model, scenarios, mask))


#: multiples of each sensor's smallest detectable offset in the default scenarios of a model campaign
DEFAULT_OFFSET_MULTIPLES = (2.0, 4.0, 8.0)
#: the actuator gain of the default scenarios (a pump or motor at 70 % of its absolute output)
DEFAULT_ACTUATOR_GAIN = 0.7
#: the default input profile steps each input by this fraction of its declared range about its mid-range (or of
#: its operating point, 0.1 = +-10 %), every DEFAULT_STEP_MASKS masks
DEFAULT_STEP_FRACTION = 0.1
DEFAULT_STEP_MASKS = 4.0
#: the default input profile keeps every input, and every output of the nominal plant, this fraction of its declared
#: range inside each edge (half the way to an edge where the operating point is nearer to it), and the outputs also
#: RANGE_NOISE_SIGMAS of their declared noise
DEFAULT_RANGE_MARGIN = 0.1
RANGE_NOISE_SIGMAS = 4.0


def _inside(lo: float, hi: float, centre: float, sigma: float = 0.0) -> tuple[float, float]:
    """The band a default profile keeps a signal in: ``DEFAULT_RANGE_MARGIN`` of its range ``(lo, hi)`` inside each
    edge, or half the way from *centre* to an edge nearer than that, and ``RANGE_NOISE_SIGMAS`` *sigma* inside
    the edges (never beyond *centre*).

    Examples
    --------
    >>> _inside(-10.0, 90.0, 40.0), _inside(-2.0, 90.0, 0.0, sigma=0.2)
    ((0.0, 80.0), (-1.0, 80.8))
    """
    m = DEFAULT_RANGE_MARGIN * (hi - lo)
    low = max(min(lo + m, 0.5 * (centre + lo)), lo + RANGE_NOISE_SIGMAS * sigma)
    high = min(max(hi - m, 0.5 * (centre + hi)), hi - RANGE_NOISE_SIGMAS * sigma)
    return min(low, centre), max(high, centre)


def _declared(model: Any, name: str) -> tuple[float, float] | None:
    """The declared ``[signals]`` range of *name*, None where the model declares none."""
    from .modelfile import DEFAULT_SIGNAL_LIMIT

    r = model.signal_ranges.get(name)
    return None if r is None or tuple(r) == (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT) else (float(r[0]), float(r[1]))


def default_input_profile(model: Any, mask: float | None = None,
                          duration: float | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """The input profile of a model campaign without one: each input a square wave of +-``DEFAULT_STEP_FRACTION``
    (``[campaign] step``) about its centre (the operating point, else the middle of its declared ``[signals]``
    range; the amplitude a fraction of that range, else of the operating point, else 1), one period every
    ``2 * DEFAULT_STEP_MASKS`` masks (``[campaign] period`` seconds), input ``j`` delayed by ``j / nu`` of a
    half-period so that steps of different inputs do not coincide.  Absolute units, a function of the time vector.

    The profile stays inside the declared ranges with margin (:data:`DEFAULT_RANGE_MARGIN`): each input's
    amplitude is cut to its band, and the profile is simulated on the nominal plant (from rest, without noise, for
    *duration*); where an output would leave its band (less ``RANGE_NOISE_SIGMAS`` of its declared noise), the
    inputs that drive it are scaled towards their operating point (0 without one) until it stays inside.  Readings
    outside their declared range are faults to the monitor, so a profile that reaches them false-alarms.

    Parameters
    ----------
    model : TransferMatrixModel
        The model (its inputs' operating point and declared ranges, its ``[campaign]`` table).
    mask : float, optional
        Seconds without flags (default: the model's ``[runtime] mask``).
    duration : float, optional
        Seconds over which the outputs are kept in range (default: the model's ``[campaign] duration``, else 20
        masks, as :func:`run_model_campaign`); no output check for a model without a sample time.

    Returns
    -------
    callable
        ``U = profile(t)``: the ``(len(t), nu)`` absolute inputs at the times *t*.

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")       # q1, q2 in [0, 0.1] m^3/s
    >>> U = default_input_profile(m)(np.array([0.0, 300.0, 500.0]))    # [campaign] period = 960 s
    >>> [[round(float(x), 3) for x in row] for row in U]
    [[0.06, 0.06], [0.06, 0.04], [0.04, 0.04]]
    """
    mask = _model_mask(model, mask)
    opts = model.options.campaign
    half = 0.5 * opts.period if opts.period is not None else DEFAULT_STEP_MASKS * max(mask, 10 * (model.sample_time or 0.0))
    frac = DEFAULT_STEP_FRACTION if opts.step is None else opts.step
    op = model.operating_point
    centre, amp = [], []
    for k in model.inputs:
        declared = _declared(model, k)
        u0 = op.get(k)
        c = u0 if u0 is not None else (0.5 * sum(declared) if declared else 0.0)
        a = frac * ((declared[1] - declared[0]) if declared else (abs(u0) if u0 else 1.0))
        if declared and declared[0] < c < declared[1]:      # inside the declared range, with margin
            low, high = _inside(*declared, c)
            a = min(a, c - low, high - c)
        centre.append(c)
        amp.append(a)
    nu = len(centre)

    def square(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        cols = [centre[j] + amp[j] * np.where(((t / half + j / max(nu, 1)) // 1) % 2 == 0, 1.0, -1.0)
                for j in range(nu)]
        return np.column_stack(cols) if cols else np.zeros((len(t), 0))

    u0 = np.array([float(op.get(k, 0.0)) for k in model.inputs])
    scale = _output_scale(model, square, u0, mask, duration)

    def profile(t: np.ndarray) -> np.ndarray:
        return u0 + (square(t) - u0) * scale
    return profile


def _output_scale(model: Any, square: Callable[[np.ndarray], np.ndarray], u0: np.ndarray, mask: float,
                  duration: float | None) -> np.ndarray:
    """Per input, the factor on the profile's deviation from the operating point *u0* that keeps the nominal
    plant's outputs inside their bands (:func:`_inside`) for *duration* (ones where they stay inside)."""
    from .plant import simulate_model

    scale = np.ones(model.nu)
    Ts = model.sample_time
    if Ts is None or not model.nu:
        return scale
    if duration is None:
        duration = model.options.campaign.duration or 20.0 * mask
    t = np.arange(max(2, int(round(float(duration) / Ts)))) * Ts
    dev = square(t) - u0
    y0 = np.array([float(model.operating_point.get(k, 0.0)) for k in model.outputs])
    # the response to each input's deviation alone (the plant is linear: the responses add, scaled)
    Y = []
    for j in range(model.nu):
        U = np.tile(u0, (len(t), 1))
        U[:, j] += dev[:, j]
        Y.append(simulate_model(model, U, Ts, noise=0).y - y0)
    Y = np.stack(Y)                                           # nu x N x ny
    noise = model.noise
    bands = []
    for i, k in enumerate(model.outputs):
        declared = _declared(model, k)
        if declared is not None and declared[0] < y0[i] < declared[1]:
            bands.append((i, *_inside(*declared, y0[i], float(noise.get(k, 0.0)))))
    for _ in range(4):                    # per-input factors interact only where outputs mix inputs of both signs
        y = np.einsum("j,jnk->nk", scale, Y)
        cut = np.ones(model.nu)
        for i, low, high in bands:
            top, bottom = float(y[:, i].max()), float(y[:, i].min())
            r = min(1.0, (high - y0[i]) / top if top > 0 else 1.0, (low - y0[i]) / bottom if bottom < 0 else 1.0)
            if r < 1.0:
                drives = np.abs(Y[:, :, i]).max(axis=1) > 0
                cut[drives] = np.minimum(cut[drives], r)
        if np.all(cut >= 1.0):
            break
        scale *= cut
    return scale


def default_model_scenarios(model: Any, monitors: Any, duration: float) -> list[Scenario]:
    """The scenarios of a model campaign without its own: fault-free on the nominal plant, fault-free inside the
    declared box (where the model declares uncertainty), each sensor offset at ``DEFAULT_OFFSET_MULTIPLES``
    (``[campaign] offsets``) of its smallest detectable size (steady state, against the most robust thresholds
    *monitors* have), each actuator at gain ``DEFAULT_ACTUATOR_GAIN`` (``[campaign] gain``); the faults from the
    middle of the run (``[campaign] onset``, +- a quarter mask), on plants inside the declared box where there is
    one; then the model file's own scenarios (:func:`declared_scenarios`).

    Parameters
    ----------
    model : TransferMatrixModel
        The model (its outputs, inputs, declared box and ``[campaign]`` table).
    monitors : ModelMonitors
        The model's monitors (:func:`~fdi_symbolic.robust.model_monitors`).
    duration : float
        Seconds of each run.

    Returns
    -------
    list of Scenario

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> from fdi_symbolic.robust import model_monitors
    >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["2/(s + 3)"]])
    >>> mons = model_monitors(m, mask=5.0, Ts=0.1, fixed=[0.1, 0.1, 0.1])
    >>> [sc.name for sc in default_model_scenarios(m, mons, 60.0)][:3]
    ['no_fault', 'offset_y1_x2', 'offset_y1_x4']
    """
    from .injection import ActuatorGain, SensorOffset
    from .thresholds import minimal_detectable_faults

    box = bool(model.parameter_bounds)
    th = monitors.thresholds("fixed-robust" if "fixed-robust" in monitors.evaluations else "fixed")
    sizes = minimal_detectable_faults(monitors.design, th, params=model.nominal)
    opts = model.options.campaign
    t0 = 0.5 * float(duration) if opts.onset is None else float(opts.onset)
    if t0 >= duration:
        raise SimulationError(f"[campaign] onset {t0:g} s is after the end of the {duration:g} s run")
    spread = min(0.25 * monitors.mask, t0)
    multiples = DEFAULT_OFFSET_MULTIPLES if opts.offsets is None else tuple(opts.offsets)
    gain = DEFAULT_ACTUATOR_GAIN if opts.gain is None else opts.gain
    out = [Scenario("no_fault")]
    if box:
        out.append(Scenario("off_nominal", declared_box=True))
    for y in model.outputs:
        smallest = sizes.get(f"f_{y}", {}).get("detect", math.inf)
        if not math.isfinite(smallest):
            continue
        for k in multiples:
            out.append(Scenario(f"offset_{y}_x{k:g}", (SensorOffset(y, float(f"{k * smallest:.3g}"), t0),),
                                onset_spread=spread, declared_box=box))
    for u in model.inputs:
        if f"f_{u}" in monitors.design.signature.faults:
            out.append(Scenario(f"gain_{u}_{gain:g}", (ActuatorGain(gain, t0, u),),
                                onset_spread=spread, declared_box=box))
    return out + declared_scenarios(model, duration)


def _parameter_units(model: Any) -> dict[str, tuple[float | None, str]]:
    """``name -> (nominal value, unit)`` of the model's parameters (unit "" where the model file gives none)."""
    info = model.options.parameter_info or {}
    return {p.name: (model.nominal.get(p.name), info.get(p.name, {}).get("unit", "")) for p in model.parameters}


def declared_scenarios(model: Any, duration: float) -> list[Scenario]:
    """The scenarios the model file declares (``[campaign.scenarios.NAME]``, see
    :class:`~fdi_symbolic.modelfile.CampaignOptions`), each fault built from its inline table (``t0`` default: the
    campaign's ``onset``, else half the run).

    Parameters
    ----------
    model : TransferMatrixModel
        The model (its ``[campaign]`` table).
    duration : float
        Seconds of each run.

    Returns
    -------
    list of Scenario

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_dict({"transfer": {"G": [["1/(T*s + 1)"]]}, "parameters": {"T": {"value": 2.0}},
    ...     "campaign": {"scenarios": {"slow": {"faults": [{"type": "ParameterChange", "parameter": "T", "value": 4.0}]}}}})
    >>> declared_scenarios(m, 100.0)[0].faults
    (ParameterChange(parameter='T', value=4.0, t0=50.0, label=None),)
    """
    from . import injection

    opts = model.options.campaign
    t0 = 0.5 * float(duration) if opts.onset is None else float(opts.onset)
    out = []
    for name, spec in (opts.scenarios or {}).items():
        faults = []
        for f in spec.get("faults", []):
            args = {k: v for k, v in f.items() if k != "type"}
            args.setdefault("t0", t0)
            try:
                faults.append(getattr(injection, f["type"])(**args))
            except TypeError as exc:
                raise SimulationError(f"[campaign.scenarios.{name}]: {f['type']} {args}: {exc}") from None
            except SimulationError as exc:
                raise SimulationError(f"[campaign.scenarios.{name}]: {exc}") from None
        extra = {k: spec[k] for k in ("onset_spread", "model_error", "noise", "declared_box") if k in spec}
        out.append(Scenario(name, tuple(faults), **extra))
    return out


def _describe(sc: Scenario, units: Mapping[str, str], parameters: Mapping[str, tuple] | None = None) -> str:
    """A scenario's faults in words, with their units and onsets (``±`` the onset spread); *parameters*:
    ``name -> (nominal, unit)`` for the parameter changes."""
    from .injection import ParameterChange, SensorStuck

    if not sc.faults:
        plant = ", plants inside the declared box" if sc.declared_box else ""
        return f"fault-free{plant}"
    out = []
    for f in sc.faults:
        signal = getattr(f, "output", None) or getattr(f, "input", None) or getattr(f, "name", "")
        unit = _size_unit(units, f) or ""
        if isinstance(f, ParameterChange):
            signal = f.parameter
            nominal, unit = (parameters or {}).get(f.parameter, (None, ""))
            what = (f"{nominal:g} -> " if nominal is not None else "-> ") + f"{f.value:g} {unit}".rstrip()
        elif isinstance(f, SensorStuck):
            what = "stuck at its reading" if f.value is None else f"stuck at {f.value:g} {unit}".rstrip()
        elif hasattr(f, "factor"):
            what = f"gain {f.factor:g}"
        elif hasattr(f, "rate"):
            what = f"drift {f.rate:.3g} {unit}".rstrip()
        elif hasattr(f, "size"):
            what = f"offset {f.size:.3g} {unit}".rstrip()
        else:
            what = type(f).__name__
        t0 = f" from {f.t0:g} s" + (f" ± {sc.onset_spread:g} s" if sc.onset_spread else "") if hasattr(f, "t0") else ""
        out.append(f"{type(f).__name__} {signal}: {what}{t0}")
    return "; ".join(out) + (" (plants inside the declared box)" if sc.declared_box else "")


def _model_mask(model: Any, mask: Any) -> float:
    """*mask* checked, else the model file's ``[runtime] mask``; refused without either."""
    if mask is None:
        mask = model.options.runtime.mask
        if mask is None:
            raise SimulationError(f"model {model.name!r} has no [runtime] mask: give mask= (seconds from the start "
                                  "without flags, about the filters' settling time)")
    if isinstance(mask, bool) or not isinstance(mask, (int, float)) or not (math.isfinite(mask) and mask >= 0):
        raise SimulationError(f"mask must be a number of seconds >= 0, got {mask!r}")
    return float(mask)


def time_unit_of(seconds: float) -> tuple[str, float]:
    """The unit a campaign states times in, from its model's time scale (*seconds*: the mask, about the filters'
    settling time): ``("ms", 1e3)`` below 1 s, else ``("s", 1.0)``.

    Parameters
    ----------
    seconds : float
        The model's time scale.

    Returns
    -------
    tuple
        ``(unit, factor from seconds)``.

    Examples
    --------
    >>> time_unit_of(120.0), time_unit_of(0.3)
    (('s', 1.0), ('ms', 1000.0))
    """
    return ("ms", 1e3) if seconds < 1.0 else ("s", 1.0)


def model_labels(model: Any, scenarios: Sequence[Scenario], mask: float) -> CampaignLabels:
    """The labels of a model campaign's tables and figures: times in the unit of the model's time scale
    (:func:`time_unit_of` its mask), fault sizes in the units its model file declares.

    Parameters
    ----------
    model : TransferMatrixModel
        The model (its signals' units).
    scenarios : sequence of Scenario
        The campaign's scenarios (their classes by fault kind; the size figure plots every sized one, a row of
        panels per kind and unit of size).
    mask : float
        The campaign's mask, seconds: its time scale.

    Returns
    -------
    CampaignLabels

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> from fdi_symbolic.injection import SensorOffset
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> lab = model_labels(m, [Scenario("h3", (SensorOffset("h3", 0.01, 600.0),))], 120.0)
    >>> lab.time_unit, lab.size_label, lab.classify("h3")
    ('s', 'sensor offset [m]', 'sensor offset')
    """
    unit, scale = time_unit_of(mask)
    classes = {sc.name: _fault_class(sc) for sc in scenarios}
    # every sized scenario, one row of panels per kind and unit of size (sizes of different units share no axis)
    sized = [sc for sc in scenarios if sc.faults and sc.size is not None]
    axes = {sc.name: _size_label(model.units, [sc]).replace("fault size", classes[sc.name], 1) for sc in sized}
    kinds = [classes[sc.name] for sc in sized]
    kind = max(sorted(set(kinds)), key=kinds.count) if kinds else None      # the most frequent: the default label
    label = _size_label(model.units, [sc for sc in sized if classes[sc.name] == kind])
    names = "|".join(re.escape(sc.name) for sc in sized)
    kinds = sorted(set(kinds))
    return CampaignLabels(time_unit=unit, time_scale=scale, size_label=label.replace("fault size", kind or "fault size", 1),
                          sized=f"^(?:{names})$" if names else None,
                          sized_title=f" ({'; '.join(_conditions(sized, kinds))})" if sized else "",
                          scenario_class=functools.partial(_class_of, classes),
                          size_axis=functools.partial(_class_of, axes))


def _conditions(scenarios: Sequence[Scenario], kinds: Sequence[str]) -> list[str]:
    """The conditions *scenarios* run under, in words: their fault kinds, the plants (nominal, inside the declared
    box, or within the model error) and the noise.

    Examples
    --------
    >>> _conditions([Scenario("a", model_error=0.1), Scenario("b", model_error=0.1, noise=2.0)], ["sensor offset"])
    ['sensor offsets', 'plants within ±10 % of nominal', 'noise x1 ... x2']
    """
    out = [", ".join(f"{k}s" for k in kinds)] if kinds else []
    spread = sorted({sc.model_error for sc in scenarios} - {0.0})
    plants = ["nominal"] if any(not sc.declared_box and not sc.model_error for sc in scenarios) else []
    if any(sc.declared_box for sc in scenarios):
        plants.append("inside the declared box")
    if spread:
        plants.append("within " + " ... ".join(f"±{100 * e:g} %" for e in sorted({spread[0], spread[-1]})) + " of nominal")
    out.append("nominal plant" if plants == ["nominal"] else "plants " + ", ".join(plants))
    noises = sorted({sc.noise for sc in scenarios})
    if noises != [1.0]:
        out.append("noise " + " ... ".join(f"x{v:g}" for v in (noises[0], noises[-1])) if len(noises) > 1
                   else f"noise x{noises[0]:g}")
    return out


def _fault_class(sc: Scenario) -> str:
    """A scenario's class in a model campaign: "fault-free", else its first fault's kind ("sensor offset", ...)."""
    if not sc.faults:
        return "fault-free"
    return re.sub(r"(?<!^)(?=[A-Z])", " ", type(sc.faults[0]).__name__).lower()


def _class_of(classes: Mapping[str, str], name: str) -> str:
    return classes.get(name, "other")


def _size_unit(units: Mapping[str, str], fault: Any) -> str | None:
    """The unit of a fault's size in the model's declared units ("-" for a factor), None where unknown."""
    signal = getattr(fault, "output", None) or getattr(fault, "input", None)
    if hasattr(fault, "factor"):
        return "-"
    unit = units.get(signal) if signal is not None else None
    if unit is None:
        return None
    return f"{unit}/s" if hasattr(fault, "rate") else unit


def _size_label(units: Mapping[str, str], scenarios: Sequence[Scenario]) -> str:
    """The x label of a model campaign's size figure: "fault size", with the unit when every sized scenario's fault
    has the same declared one.

    Examples
    --------
    >>> from fdi_symbolic.injection import SensorOffset
    >>> _size_label({"h3": "m"}, [Scenario("a", (SensorOffset("h3", 0.01, 9.0),))])
    'fault size [m]'
    """
    found = {_size_unit(units, sc.faults[0]) for sc in scenarios if sc.faults and sc.size is not None}
    return f"fault size [{found.pop()}]" if len(found) == 1 and None not in found else "fault size"


