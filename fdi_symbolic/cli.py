"""Command-line interface: ``fdi-symbolic design|demo ...``.

Examples
--------
>>> from fdi_symbolic.cli import main
>>> main(["design", "models/servo.toml"])  # doctest: +ELLIPSIS
Structured residuals for model 'servo' (3 residuals)
...
0
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from .codegen import LANGS
from .codegen.generate import model_code_files, write_model_code
from .codegen.precision import PRECISIONS
from .design import design_structured_residuals
from .errors import CodegenError, DesignError, FDIError, InternalError
from .files import writable_dir, write_file_sets, write_files
from .model import TransferMatrixModel
from .modelfile import bundled_model
from .numerics import SAMPLE_TIME_RANGE
from .realize import realize

__all__ = ["main"]

#: the CLI's default model, the paper's servo (``demo --model``; ``compare`` runs the servo's campaign): a documented
#: default, said in --help; design, structures and codegen take the model file as a required argument
DEFAULT_MODEL = bundled_model("servo")


def _parse_poles(text: str | None):
    if text is None:
        return None
    if text == "plant":
        return "plant"
    try:
        return [complex(x) if "j" in x else float(x) for x in text.split(",")]
    except ValueError:
        raise FDIError(f"--poles must be 'plant' or comma-separated numbers, got {text!r}") from None


def _normalize(value: str | None) -> str | None:
    return None if value in (None, "none") else value


def _cli_options(model: TransferMatrixModel, args: argparse.Namespace) -> dict:
    """The design keywords of the CLI: the file's [design] (faults, process faults, structure, poles, scaling)
    overridden by --normalize, --poles and --scaling.  The CLI's default scaling is "dc" (each residual in the units of
    the first fault it sees), except with normalize = "paper", which stays exactly the paper's."""
    opts = model.design_options()
    if getattr(args, "normalize", None) is not None:
        opts["normalize"] = _normalize(args.normalize)
    if getattr(args, "poles", None) is not None:
        opts["poles"] = _parse_poles(args.poles)
    scaling = getattr(args, "scaling", None)
    if scaling is not None:
        opts["scaling"] = None if scaling == "none" else scaling
    elif model.options.design.scaling is None:
        opts["scaling"] = "auto"        # the default of design_structured_residuals: dc, none with normalize = paper
    if getattr(args, "progress", False):
        opts["progress"] = True         # --progress: the design's progress on stderr even in a log or a pipe
    return opts


def _design_from_args(args: argparse.Namespace):
    model = TransferMatrixModel.from_file(args.model)
    return design_structured_residuals(model, **_cli_options(model, args))


def _number(kind: type, lo: float | None = None, hi: float | None = None, what: str = "value"):
    """An argparse type: a finite number of *kind* within [lo, hi]."""
    def conv(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f"{lo:g} ... {hi:g}" if hi is not None else f">= {lo:g}"
            raise argparse.ArgumentTypeError(f"{what} must be a finite number in {rng}, got {text!r}")
        return v
    return conv


def _cmd_structures(args: argparse.Namespace) -> int:
    from .structures import achievable_structures, choose_structure

    model = TransferMatrixModel.from_file(args.model)
    table = achievable_structures(model)
    print(f"achievable signature rows of {model.name} (1 = the residual sees the fault; exact ranks):")
    print(table.table())
    for iso in ("strong", "weak"):
        try:
            chosen = choose_structure(model, iso, table=table)
        except DesignError:
            print(f"{iso} isolability: not achievable with these faults")
            continue
        rows = "; ".join(" ".join(str(v) for v in r) for r in chosen)
        print(f"smallest structure with {iso} isolability ({len(chosen)} residuals): {rows}")
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    model = TransferMatrixModel.from_file(args.model)
    given = _param_values(model, args)          # checked before the design
    if given and args.uncertainty:
        raise FDIError("--param with --uncertainty: the model-error bound is taken about the file's nominal values "
                       "(its declared box); change the values in the model file, or leave out --param")
    if given and (args.json or args.latex):
        raise FDIError("--param with --json or --latex: those give the design with its parameters symbolic; leave out "
                       "--param (the text form and --gains evaluate at the given values)")
    design = design_structured_residuals(model, **_cli_options(model, args))
    values = {**model.nominal, **given}
    if args.uncertainty:
        return _print_uncertainty(design, args)
    if args.gains:
        from .gains import gains_report

        Ts = args.Ts if args.Ts is not None else design.model.options.codegen.Ts
        if Ts is None:
            raise FDIError("no sample time for the noise gains: give --Ts or a [codegen] Ts in the model file")
        print(gains_report(design, float(Ts), false_alarms_per_hour=args.false_alarms, params=values).table())
        return 0
    if args.json:
        out = design.to_dict()
        out["practical"] = _practical_dict(design, args.Ts, args.false_alarms, values)
        print(json.dumps(out, indent=2))
    elif args.latex:
        print(design.latex())
        print()
        print(design.signature_latex())
    else:
        for line in _design_lines(design, given, args.show_W):
            print(line)
        _print_signature(design.signature)
        for line in design.summary_lines():
            print(line)
        gains = design.fault_gain_lines(values)
        if gains:
            print()
            print("\n".join(gains))
            print("(design --gains adds the sensor noise gains and the smallest fault each residual sees)")
        _print_practical(design, args.Ts, args.false_alarms, values)
    return 0


def _design_lines(design, given: dict[str, float], show_W: bool = False) -> list[str]:
    """The text form of a design for ``fdi-symbolic design``: the residual equations one per line (at the --param
    values where given), and W one entry per line with --show-W (never a wrapped matrix drawing); numbers of more
    than ``design._DISPLAY_DIGITS`` significant digits, or of a million or more, printed to that many (the design
    itself stays exact)."""
    import sympy as sp

    from .design import _DISPLAY_DIGITS, _MAX_EQUATION_CHARS, _bounded_digits, _factor_small

    model = design.model
    lines = [f"Structured residuals for model {model.name!r} ({len(design.residuals)} residuals)"]
    sub = {model.parameter(k): sp.Rational(repr(float(v))) for k, v in given.items()}
    if given:
        from .codegen.names import _num

        lines.append(f"at {', '.join(f'{k} = {_num(v)}' for k, v in given.items())} (--param; the design, and a pole "
                     "that follows the plant, are those of the file's nominal values)")

    def at(q):
        return _factor_small(sp.cancel(q.subs(sub))) if sub and q != 0 else q

    z = design.signals
    for i, r in enumerate(design.residuals):
        rhs = _bounded_digits(sp.Add(*(at(q) * zj for q, zj in zip(design.Q.row(i), z) if q != 0))) if sub else \
            design.residual_equations(digits=_DISPLAY_DIGITS)[i].rhs
        text = f"{r} = {rhs}"
        lines.append(text if len(text) <= _MAX_EQUATION_CHARS else
                     f"{r} = (an expression of {len(text)} characters: see design.residual_equations(), --latex or "
                     "--json)")
    if show_W:
        W = design.W
        lines.append("W (r = W (y - G u)), one entry per line:")
        for i, r in enumerate(design.residuals):
            for j, y in enumerate(model.outputs):
                if W[i, j] != 0:
                    lines.append(f"  W[{r}, {y}] = {_bounded_digits(at(W[i, j]))}")
    else:
        lines.append("(r = W (y - G u): --show-W prints W entry by entry; --latex and --json give everything)")
    return lines


def _print_practical(design, Ts: float | None, false_alarms: float, values: dict[str, float] | None = None) -> None:
    """The practical detectability of the signature entries and the isolability verdict on both (the gains report's
    section), or why it is not judged."""
    from .gains import gains_report

    Ts = Ts if Ts is not None else design.model.sample_time
    print()
    if Ts is None:
        print("practical detectability: not judged (no sample time: give --Ts or [runtime] Ts in the model file)")
        return
    try:
        report = gains_report(design, float(Ts), false_alarms_per_hour=false_alarms, params=values)
    except FDIError as exc:
        print(f"practical detectability: not judged ({_one_line(exc)})")
        return
    print(report.practical_table())


def _practical_dict(design, Ts: float | None, false_alarms: float, values: dict[str, float] | None = None) -> dict:
    """The practical detectability for ``--json``: the practical signature, its verdict and the weak entries (or
    why it is not judged)."""
    from .gains import gains_report

    Ts = Ts if Ts is not None else design.model.sample_time
    if Ts is None:
        return {"judged": False, "why": "no sample time (--Ts or [runtime] Ts)"}
    try:
        report = gains_report(design, float(Ts), false_alarms_per_hour=false_alarms, params=values)
    except FDIError as exc:
        return {"judged": False, "why": _one_line(exc)}
    prac = report.practical_signature()
    return {"judged": report.needed is not None, "matrix": prac.matrix.tolist(), "isolability": prac.isolability(),
            "min_distance": prac.min_distance(), "verdict": report.isolability_report(),
            "weak": [{"residual": r, "fault": f, "needs": v} for r, f, v in report.weak_entries()]}


def _operating_point_arg(text: str | None, inputs: Sequence[str]) -> dict[str, float]:
    if not text:
        return {}
    out = {}
    for part in text.split(","):
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or name not in inputs:
            raise FDIError(f"--operating-point must be NAME=VALUE pairs over the inputs {list(inputs)}, got {text!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise FDIError(f"--operating-point {name}: {value!r} is not a number") from None
        if not math.isfinite(out[name]):
            raise FDIError(f"--operating-point {name}: {value!r} is not finite")
    return out


#: the steady-state bound is taken at every vertex of the declared input box up to this many inputs (else at each
#: input's largest magnitude, the others at 0)
UNCERTAINTY_MAX_VERTICES = 256


def _worst_over_input_ranges(design, bound_at) -> tuple:
    """The steady-state model-error bound without --operating-point: its largest value over the inputs' declared
    ``[signals]`` ranges (every vertex of the box, as deviations from the model's operating point: the bound at the
    operating point itself is 0, which says nothing), and the text saying so; the operating point for inputs without
    a declared range."""
    from itertools import product

    import numpy as np

    from .modelfile import DEFAULT_SIGNAL_LIMIT

    model = design.model
    op = model.operating_point
    declared = {k: model.signal_ranges[k] for k in model.inputs
                if k in model.signal_ranges and model.signal_ranges[k] != (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT)}
    at = ", ".join(f"{k} = {op.get(k, 0.0):g}" for k in model.inputs)
    if not declared:
        return bound_at(design, {}), (at + " (the operating point; no [signals] range of the inputs: the model error "
                                           "there is 0; give --operating-point)")
    names = list(declared)
    if 2 ** len(names) <= UNCERTAINTY_MAX_VERTICES:
        points = [dict(zip(names, v)) for v in product(*[declared[k] for k in names])]
    else:
        points = [{k: max(declared[k], key=lambda v, k=k: abs(v - op.get(k, 0.0)))} for k in names]
    bound = np.max([bound_at(design, _deviations(pt, op)) for pt in points], axis=0)
    ranges = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in declared.items())
    about = f" about the operating point {', '.join(f'{k} = {v:g}' for k, v in op.items())}" if op else ""
    return bound, f"the worst over the declared input ranges {ranges}{about}"


def _deviations(u: dict, op: dict) -> dict:
    """Absolute inputs *u* as deviations from the model's operating point (what the linear model and its bound
    take)."""
    return {k: v - op.get(k, 0.0) for k, v in u.items()}


def _print_uncertainty(design, args: argparse.Namespace) -> int:
    """Noise thresholds for a stated false-alarm rate, model-error bounds at an operating point, smallest faults (of
    the thresholds, and of the sequential test at the same rate)."""
    from .modelerror import steady_state_error_bound
    from .thresholds import minimal_detectable_faults, noise_thresholds, residual_noise_std

    model = design.model
    missing = [y for y in model.outputs if y not in model.noise]
    if missing:
        raise FDIError(f"no sensor noise declared for {missing}: add [signals.NAME] noise = sigma to the model file")
    Ts = args.Ts if args.Ts is not None else model.options.codegen.Ts
    Ts = Ts if Ts is not None else model.options.runtime.Ts
    if Ts is None:
        raise FDIError("no sample time: give --Ts, or Ts in the model file's [codegen] (or [runtime]) table")
    u = _operating_point_arg(args.operating_point, model.inputs)
    filt = realize(design, params=model.nominal, Ts=float(Ts))
    std = residual_noise_std(filt, model.noise)
    th_noise = noise_thresholds(filt, model.noise, args.false_alarms)
    if args.operating_point:          # absolute inputs; the model is about its [runtime] operating point
        point = {**{k: v for k, v in model.operating_point.items() if k in model.inputs}, **u}
        for k, v in u.items():
            lo, hi = model.signal_ranges.get(k, (-math.inf, math.inf))
            if not lo <= v <= hi:
                print(f"fdi-symbolic: warning: --operating-point {k}={v:g} is outside its declared range "
                      f"[{lo:g}, {hi:g}]", file=sys.stderr)
        bound = steady_state_error_bound(design, _deviations(point, model.operating_point))
        op = ", ".join(f"{k} = {point.get(k, 0.0):g}" for k in model.inputs)
    else:
        bound, op = _worst_over_input_ranges(design, steady_state_error_bound)
    robust = th_noise + bound
    print(f"Thresholds of model {model.name!r}: Ts = {float(Ts):g} s, at most {args.false_alarms:g} false alarms per "
          f"hour from noise, operating point {op}")
    declared = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in sorted(model.parameter_bounds.items()))
    print(f"declared parameter box: {declared or 'none (nominal plant only)'}")
    print(f"sensor noise: {', '.join(f'{k} {v:g}' for k, v in model.noise.items())}"
          + (f"; input offsets: {', '.join(f'{k} +-{v:g}' for k, v in model.input_offsets.items())}"
             if model.input_offsets else ""))
    print()
    print(f"{'residual':<10}{'noise std':>12}{'noise thr.':>14}{'model error':>14}{'robust thr.':>14}")
    for i, r in enumerate(design.residuals):
        print(f"{r:<10}{std[i]:>12.4g}{th_noise[i]:>14.4g}{bound[i]:>14.4g}{robust[i]:>14.4g}")
    print()
    print("smallest step fault that crosses the robust thresholds for certain at steady state (in the fault's units):")
    table = minimal_detectable_faults(design, robust)
    print(f"{'fault':<12}{'detected':>12}{'isolated':>12}")
    for f, row in table.items():
        print(f"{f:<12}{row['detect']:>12.4g}{row['isolate']:>12.4g}")
    print("(model error: steady state only, an interval enclosure over the declared box)")
    _print_sequential_faults(design, filt, bound, args.false_alarms)
    return 0


def _sequential_smallest_faults(design, filt, bound, false_alarms_per_hour: float) -> dict[str, dict]:
    """Per fault, the smallest step the sequential (cusum) test detects at *false_alarms_per_hour* per monitor (each
    residual's test at ``hours = residuals / rate``, as :class:`~fdi_symbolic.robust.ModelMonitors` sets it), at
    steady state, with the steady-state model-error bound *bound* (residual units) as its dead zone.

    With ``a = |g| s`` the residual step of a fault of size ``s`` (``g`` the DC gain), ``gain`` the whitened step of
    a unit residual step, ``k`` the drift and ``D = |gain| bound`` the dead zone in whitened units (at steady state
    the model error is a constant, which the settled whitening filter passes at its DC gain, as the monitor's
    whitened bound does with ``J``'s filtered terms): the statistic's increments have the mean ``a |gain| - D - k``
    on the nominal plant, positive from ``a = (D + k) / |gain|`` (``"size"``); a plant in the box adds at steady
    state a whitened part of at most ``|gain| bound``, so the mean is positive on every plant of the box from
    ``a = bound + (D + k) / |gain|`` (``"box_size"``).  The mean delays (seconds, from the settled
    response) are those of :meth:`~fdi_symbolic.sequential.CusumTest.delay` at the step left after the dead zone:
    at the size itself (``"delay"``, the increments then at zero mean beyond the drift) and at twice it
    (``"delay_2x"``; ``"box_delay_2x"``: twice ``box_size`` on the worst plant of the box).

    Returns
    -------
    dict
        ``{fault: {"residual", "size", "delay", "delay_2x", "box_residual", "box_size", "box_delay_2x"}}`` (sizes in
        the fault's units; ``inf`` and an empty residual where no residual of the fault's signature sees it at DC).
    """
    import numpy as np

    from .sequential import CusumTest

    test = CusumTest(filt, design.model.noise, hours=filt.nr / float(false_alarms_per_hour))
    J = np.asarray(bound, dtype=float).reshape(1, -1)
    gain = np.abs(test.gain)
    D = gain * J[0]            # a constant model error m, once the whitening has settled: the constant W(1) m / sqrt(S)
    dc = design.fault_gains(design._values(filt.params))[0]
    sig = design.signature.matrix
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(gain > 0, (D + test.k) / gain, np.inf)          # residual step where the mean turns positive
    box_need = need + J[0]
    out: dict[str, dict] = {}
    for j, f in enumerate(design.faults):
        seen = [i for i in range(filt.nr) if sig[i, j] and dc[i, j] > 0 and np.isfinite(need[i])]
        row: dict = {"residual": "", "size": math.inf, "delay": math.inf, "delay_2x": math.inf, "box_residual": "",
                     "box_size": math.inf, "box_delay_2x": math.inf}
        if seen:
            i = min(seen, key=lambda i: need[i] / dc[i, j])
            b = min(seen, key=lambda i: box_need[i] / dc[i, j])
            left = np.zeros(filt.nr)                 # the residual step left after the dead zone, residual units
            left[i] = need[i] - D[i] / gain[i]
            left2 = left.copy()
            left2[i] = 2.0 * need[i] - D[i] / gain[i]
            leftb = np.zeros(filt.nr)
            leftb[b] = 2.0 * box_need[b] - J[0, b] - D[b] / gain[b]
            row.update(residual=filt.residuals[i], size=float(need[i] / dc[i, j]),
                       delay=float(test.delay(left)[i] * filt.Ts), delay_2x=float(test.delay(left2)[i] * filt.Ts),
                       box_residual=filt.residuals[b], box_size=float(box_need[b] / dc[b, j]),
                       box_delay_2x=float(test.delay(leftb)[b] * filt.Ts))
        out[f] = row
    return out


def _print_sequential_faults(design, filt, bound, false_alarms: float) -> None:
    """The table of :func:`_sequential_smallest_faults` for ``design --uncertainty``, with what it assumes."""
    print()
    try:
        table = _sequential_smallest_faults(design, filt, bound, false_alarms)
    except FDIError as exc:
        print(f"sequential test (cusum): not judged ({_one_line(exc)})")
        return
    print(f"smallest step fault the sequential test (cusum, evaluation 'cusum') detects at the same {false_alarms:g} "
          "false alarms per hour (in the fault's units; delays in s):")
    print(f"{'fault':<12}{'residual':>9}{'size':>12}{'mean delay':>12}{'at 2x size':>12}{'residual':>10}"
          f"{'box size':>12}{'at 2x (box)':>13}")

    def num(v: float) -> str:
        return f"{v:.4g}" if math.isfinite(v) else "-"

    for f, r in table.items():
        print(f"{f:<12}{r['residual'] or '-':>9}{num(r['size']):>12}{num(r['delay']):>12}{num(r['delay_2x']):>12}"
              f"{r['box_residual'] or '-':>10}{num(r['box_size']):>12}{num(r['box_delay_2x']):>13}")
    print("(assumes a step fault, the filter and the whitening settled, Gaussian white sensor noise of the declared "
          "standard deviations and the model error above as the dead zone (the monitor's J(t) from the measured "
          "signals is larger in transients, and its constant terms pass the whole whitening filter: then so is the "
          "size); size: the statistic's increments have a positive mean beyond "
          "the drift on the nominal plant, box size: on every plant in the declared box; the mean delay at the size "
          "is that of increments of zero mean, larger faults are found faster)")


def _print_signature(sig) -> None:
    """The signature table as a rich table (plain text when stdout is not a terminal)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title="fault signature", show_lines=False)
    table.add_column("")
    for name in ("no fault", *sig.faults):
        table.add_column(name, justify="center")
    for i in range(len(sig.residuals)):
        cells = (sig._cell(i, k) for k in range(len(sig.faults)))
        table.add_row(sig._row_name(i), "0", *((f"[bold red]{c}[/]" if c != "0" else c) for c in cells))
    # in a pipe or a file, as wide as the table needs (rich's default of 80 columns would cut the fault names)
    console = Console(highlight=False, soft_wrap=True, width=None if sys.stdout.isatty() else 100_000)
    console.print(table)
    console.print(f"isolability: {sig.verdict()}")
    for line in sig.legend():
        console.print(line, markup=False)


def _cmd_demo(args: argparse.Namespace) -> int:
    from .servo.demo import run_demo

    return 0 if run_demo(args.model, args.out, seed=args.seed) else 1


def _param_values(model: TransferMatrixModel, args: argparse.Namespace | None) -> dict[str, float]:
    """The ``--param NAME=VALUE`` values (repeatable, or comma-separated), checked against the model's parameters."""
    texts = getattr(args, "param", None) or []
    out: dict[str, str] = {}
    for text in texts:
        for part in text.split(","):
            name, eq, value = (x.strip() for x in part.partition("="))
            if not eq or not name or not value:
                raise FDIError(f"--param must be NAME=VALUE (repeatable, or comma-separated), got {text!r}")
            if name in out:
                raise FDIError(f"--param {name} is given twice")
            out[name] = value
    try:
        return model.validate_params(out)
    except FDIError as exc:
        raise FDIError(f"--param: {exc}") from None


def _codegen_options(args: argparse.Namespace | None, model: TransferMatrixModel) -> dict:
    """The keywords of :func:`fdi_symbolic.codegen.generate.codegen_filter` that the command line gives: --Ts,
    --method, --runtime-parameters, --param, --precision, --progress and the design options."""
    args = args or argparse.Namespace()
    return dict(Ts=getattr(args, "Ts", None), method=getattr(args, "method", None),
                runtime=True if getattr(args, "runtime_parameters", False) else None,
                params=_param_values(model, args), precision=getattr(args, "precision", None),
                design_options=_cli_options(model, args), progress=True if getattr(args, "progress", False) else None)


def _cmd_codegen(args: argparse.Namespace) -> int:
    langs = tuple(x.strip() for x in args.langs.split(",") if x.strip())
    bad = [x for x in langs if x not in LANGS]
    if bad or not langs:
        raise FDIError(f"--langs must be a comma-separated subset of {','.join(LANGS)}, got {args.langs!r}")
    if args.name is not None:
        from .codegen import safe_name

        safe_name(args.name)
    model = TransferMatrixModel.from_file(args.model)
    paths = write_model_code(model, out=args.out, name=args.name, langs=langs,
                             allow_inaccurate=bool(args.allow_inaccurate), **_codegen_options(args, model))
    for p in paths:
        print(p)
    return 0


def _cmd_codegen_all(args: argparse.Namespace) -> int:
    folder = Path(args.models)
    if not folder.is_dir():
        raise FDIError(f"models folder {args.models!r} is not a folder")
    paths = sorted(folder.glob("*.toml"))
    if not paths:
        raise FDIError(f"no model files (*.toml) in {args.models!r}")
    models, seen = [], {}
    for path in paths:      # read and check every file before writing anything
        model = TransferMatrixModel.from_file(path)
        if not model.options.codegen.declared:
            print(f"skipping {path} (no [codegen] table)")
            continue
        if model.name.lower() in seen:          # folders that differ only in case are one on macOS and Windows
            raise FDIError(f"{path} and {seen[model.name.lower()]} both have name = {model.name!r} (without regard to "
                           f"case): each model needs its own name (it names the output folder "
                           f"{Path(args.out) / model.name})")
        seen[model.name.lower()] = path
        models.append(model)
    writable_dir(args.out, "output folder")
    for model in models:        # folders the CLI names itself: a link there is refused before anything is computed
        writable_dir(Path(args.out) / model.name, "output folder", link=False)
    sets = dict(model_code_files(model, out=Path(args.out) / model.name, **_codegen_options(None, model))
                for model in models)
    for p in write_file_sets(sets, CodegenError):  # every model's folder at once: all new, or all as they were
        print(p)
    return 0


def _workers(args: argparse.Namespace) -> int | None:
    """``--workers`` within the cores and the memory (a note on stderr when lowered); None for a Dask scheduler."""
    from .campaign import campaign_workers

    if args.scheduler not in (None, "local"):
        return args.workers
    n, note = campaign_workers(args.workers, int(round(args.duration / _servo_runtime()[0])))
    if note:
        print(f"fdi-symbolic: note: {note}", file=sys.stderr)
    return n if args.workers is not None else None


def _servo_runtime() -> tuple[float, float]:
    """``(Ts, mask)`` of the servo's campaign (``compare``), seconds: the servo model file's ``[runtime]`` table (the
    paper's 1 ms and 3 s start-up mask), the one place they are declared."""
    servo = TransferMatrixModel.from_file(DEFAULT_MODEL)
    if servo.sample_time is None or servo.mask is None:     # pragma: no cover - the servo's model file declares both
        raise FDIError(f"{DEFAULT_MODEL} declares no [runtime] Ts and mask")
    return servo.sample_time, servo.mask


#: the plant kinds of ``compare --hours`` (``--plants``)
PLANTS = ("nominal", "box", "both")


def _plant_kinds(plants: str) -> tuple[str, ...]:
    return ("nominal", "box") if plants == "both" else (plants,)


def _hours_runs(args: argparse.Namespace, live: float, duration: float, kinds: Sequence[str]) -> int:
    """The runs per plant kind of ``compare --hours`` (*live* fault-free seconds per run), refused above
    MAX_CAMPAIGN_RUNS in all."""
    from .campaign import MAX_CAMPAIGN_RUNS

    runs = max(1, math.ceil(args.hours * 3600.0 / live))
    per = max(1, math.ceil(runs / len(kinds)))
    if per * len(kinds) > MAX_CAMPAIGN_RUNS:
        raise FDIError(f"--hours {args.hours:g} needs {per * len(kinds)} runs of {duration:g} s, above the limit of "
                       f"{MAX_CAMPAIGN_RUNS} runs per campaign (campaign.MAX_CAMPAIGN_RUNS): at most "
                       f"{MAX_CAMPAIGN_RUNS * live / 3600:.0f} hours with --duration {duration:g}")
    return per


def _false_alarm_hours(args: argparse.Namespace, evaluations: tuple, out: Path) -> int:
    """``compare --hours H``: H hours of fault-free operation per scheme (the servo's nominal rig; with --plants box
    or both, plants inside servo_physical.toml's declared set too), the false-alarm rate per hour with its exact
    95 % Poisson interval, the stated rate and the verdict on it."""
    import inspect

    from .campaign import false_alarm_rates
    from .servo.campaign import ServoScenario, robust_scenarios, run_campaign
    from .servo.experiments import setup_robust

    mask = _servo_runtime()[1]
    live = args.duration - mask                     # fault-free seconds per run, after the servo's start-up mask
    kinds = _plant_kinds(args.plants or "nominal")
    per = _hours_runs(args, live, args.duration, kinds)
    # the robust scenarios' fault-free one: plants inside servo_physical.toml's declared set, its 10-50 rpm profile
    scenario = {"nominal": ServoScenario("no_fault"),
                "box": next(sc for sc in robust_scenarios() if not sc.faults and sc.noise == 1.0)}
    res = run_campaign([scenario[k] for k in kinds], runs=per * len(kinds), seed=args.seed, duration=args.duration,
                       scheduler=args.scheduler, progress=not args.no_progress, workers=_workers(args),
                       evaluations=evaluations)
    # the robust evaluations of hardware+model state the rate of setup_robust; the paper's fixed thresholds, the
    # model bank and the triplex vote state none
    rate = float(inspect.signature(setup_robust).parameters["false_alarms_per_hour"].default)
    res.runs["plant"] = res.runs["scenario"].map({sc.name: k for k, sc in scenario.items()})
    rates = false_alarm_rates(res, by=("scheme", "evaluation", "plant"), stated=lambda row: rate if (
        row["scheme"] == "hardware+model" and row["evaluation"] != "fixed") else None)
    runs = per * len(kinds)
    split = f"; {per} on the nominal rig and {per} on plants inside its declared set" if len(kinds) == 2 else \
        ("; on plants inside servo_physical.toml's declared set" if kinds == ("box",) else "")
    print(f"false alarms in {runs} fault-free runs of {args.duration:g} s ({runs * live / 3600:.1f} hours after the "
          f"{mask:g} s mask{split}) per scheme:")
    return _report_rates(rates, res, out)


def _report_rates(rates, res, out: Path) -> int:
    """Print and write the false-alarm table of ``compare --hours``; the exit status (1 when runs failed or a rate
    is above the stated one)."""
    from .campaign import VERDICT_ABOVE

    write_files(out, {"false_alarms.csv": rates.to_csv(index=False),
                      "false_alarm_runs.csv": res.runs.to_csv(index=False)})
    print(f"{'scheme':<22}{'evaluation':<14}{'plant':<9}{'false alarms':>13}{'hours':>9}{'per hour':>10}  "
          f"{'95 % interval (Poisson)':<24}{'stated':>7}  verdict")
    for _, r in rates.iterrows():
        ci = f"[{r['ci_low']:.3g}, {r['ci_high']:.3g}]"
        stated = "-" if not math.isfinite(r["stated_per_hour"]) else f"{r['stated_per_hour']:g}"
        print(f"{r['scheme']:<22}{r['evaluation']:<14}{r['plant']:<9}{int(r['false_alarms']):>13}{r['hours']:>9.3g}"
              f"{r['rate_per_hour']:>10.3g}  {ci:<24}{stated:>7}  {r['verdict'] or '-'}")
    print("(stated: the false-alarm onsets per hour the evaluation is set for, an upper bound on the declared box; "
          "verdict: where it lies against the 95 % interval)")
    print(f"wrote {out / 'false_alarms.csv'} and {out / 'false_alarm_runs.csv'}")
    status = 0
    errors = int((res.runs["error"] != "").sum())
    if errors:
        print(f"fdi-symbolic: error: {errors} run(s) failed: see {out / 'false_alarm_runs.csv'}", file=sys.stderr)
        status = 1
    above = rates[rates["verdict"] == VERDICT_ABOVE]
    if len(above):
        rows = "; ".join(f"{r['scheme']} {r['evaluation']} on the {r['plant']} plant ({int(r['false_alarms'])} in "
                         f"{r['hours']:.1f} h, stated {r['stated_per_hour']:g} per hour)" for _, r in above.iterrows())
        print(f"fdi-symbolic: error: false-alarm rate above the stated rate (95 % interval): {rows}", file=sys.stderr)
        status = 1
    return status


def _model_false_alarm_hours(args: argparse.Namespace, model: TransferMatrixModel, evaluations: tuple | None,
                             out: Path, duration: float, profile) -> int:
    """``compare MODEL.toml --hours H``: H fault-free hours per evaluation of the model's monitors, half on the
    nominal plant and half on plants inside the declared box (--plants), with the stated rate and the verdict."""
    from .campaign import MODEL_SCHEME, Scenario, _check_size, false_alarm_rates, run_model_campaign
    from .robust import ROBUST_FALSE_ALARMS_PER_HOUR, model_monitors

    plants = args.plants or ("both" if model.parameter_bounds else "nominal")
    if plants != "nominal" and not model.parameter_bounds:
        raise FDIError(f"--plants {plants}: model {model.name!r} declares no parameter uncertainty (no box to draw "
                       "plants from: [parameters.X] uncertainty or min/max in the model file); give --plants nominal")
    kinds = _plant_kinds(plants)
    live = duration - model.mask
    per = _hours_runs(args, live, duration, kinds)
    _check_size(per, len(kinds), float(duration), float(model.sample_time))
    scenario = {"nominal": Scenario("no_fault"), "box": Scenario("no_fault_box", declared_box=True)}
    rate = ROBUST_FALSE_ALARMS_PER_HOUR
    if not args.no_progress:
        print(f"fdi-symbolic: model {model.name!r}: building the monitors (the model-error bound samples the "
              "declared box: seconds to a minute) ...", file=sys.stderr)
    mons = model_monitors(model, profile, duration, evaluations=evaluations, false_alarms_per_hour=rate,
                          nuisance=args.nuisance)
    res = run_model_campaign(model, [scenario[k] for k in kinds], runs=per * len(kinds), seed=args.seed,
                             duration=duration, inputs=profile, progress=not args.no_progress,
                             evaluations=mons.evaluations if evaluations is None else evaluations,
                             thresholds=mons.fixed, false_alarms_per_hour=rate, nuisance=args.nuisance)
    res.runs["plant"] = res.runs["scenario"].map({sc.name: k for k, sc in scenario.items()})
    # the robust evaluations are set for the stated rate (the noise part of their thresholds, the cusum's mean time
    # between false alarms shared out over the residuals); the calibrated fixed thresholds state none
    rates = false_alarm_rates(res, by=("scheme", "evaluation", "plant"),
                              stated=lambda row: None if row["evaluation"] == "fixed" else rate)
    runs = per * len(kinds)
    split = {"both": f"; {per} on the nominal plant and {per} on plants in the declared box",
             "box": "; on plants in the declared box", "nominal": "; on the nominal plant"}[plants]
    print(f"false alarms of model {model.name!r} ({MODEL_SCHEME}) in {runs} fault-free runs of {duration:g} s "
          f"({runs * live / 3600:.1f} hours after the {model.mask:g} s mask{split}) per evaluation:")
    return _report_rates(rates, res, out)


def _write_campaign(res, out: Path, what: str, runs: int, n_scenarios: int) -> int:
    """The campaign's tables (Markdown, CSV) and figures in *out*, printed with the winners of *what* ("scheme",
    "evaluation") and a note where *runs* were rounded up; the exit status (1 when runs failed)."""
    scen = res.meta.get("scenario_faults")
    listed = ("\n\n## The scenarios\n\n" + "\n".join(f"- `{k}`: {v}" for k, v in scen.items())) if scen else ""
    notes = res.notes()
    noted = ("\n\n## Notes\n\n" + "\n".join(f"- {n}" for n in notes)) if notes else ""
    write_files(out, {"campaign.md": f"## Which {what} wins where\n\n" + res.winners_markdown()
                      + "\n\n## Every scenario\n\n" + res.to_markdown() + listed + noted + "\n",
                      "campaign.csv": res.summary.to_csv(index=False),
                      "campaign_runs.csv": res.runs.to_csv(index=False)})
    paths = res.plot(out)
    print(res.to_markdown())
    print()
    print(f"which {what} wins where (the winner in bold):")
    print(res.winners_markdown())
    for n in notes:
        print(f"note: {n}")
    print(f"wrote {out / 'campaign.md'}, {out / 'campaign.csv'}, {out / 'campaign_runs.csv'} and {len(paths)} plots")
    if res.meta["runs_total"] != runs:
        print(f"note: --runs {runs} over {n_scenarios} scenarios was rounded up to {res.meta['runs_per_scenario']} per "
              f"scenario, {res.meta['runs_total']} runs in all")
    errors = int(res.summary["errors"].sum())
    if errors:
        print(f"fdi-symbolic: error: {errors} run(s) failed: see the error column of {out / 'campaign_runs.csv'}",
              file=sys.stderr)
        return 1
    return 0


def _compare_model(args: argparse.Namespace, model: TransferMatrixModel, evaluations: tuple | None,
                   out: Path) -> int:
    """``compare MODEL.toml``: the model's campaign (its [campaign] table, else defaults derived from the model)."""
    from .campaign import default_input_profile, default_model_scenarios, run_model_campaign
    from .robust import model_monitors

    if args.scenarios != "default":
        raise FDIError(f"--scenarios {args.scenarios} is an option of the servo's campaign; a model campaign takes its "
                       "scenarios from the model file's [campaign] table (or defaults derived from the model)")
    if model.sample_time is None or model.mask is None:
        raise FDIError(f"model {model.name!r} needs [runtime] Ts and mask in its model file for a campaign")
    opts = model.options.campaign
    duration = args.duration if args.duration is not None else (opts.duration or 20.0 * model.mask)
    source = ("--duration" if args.duration is not None else
              "[campaign] duration" if opts.duration else "the default of 20 masks")
    if not duration > model.mask:
        raise FDIError(f"the run's {duration:g} s ({source}) must be above the model's {model.mask:g} s mask")
    if args.hours is not None:
        return _model_false_alarm_hours(args, model, evaluations, out, duration,
                                        default_input_profile(model, duration=duration))
    if opts.onset is not None and opts.onset >= duration:
        raise FDIError(f"[campaign] onset {opts.onset:g} s is after the end of the {duration:g} s run ({source})")
    runs = args.runs if args.runs is not None else (opts.runs or 1000)
    profile = default_input_profile(model, duration=duration)
    if not args.no_progress:
        print(f"fdi-symbolic: model {model.name!r}: building the monitors (the model-error bound samples the "
              "declared box: seconds to a minute) ...", file=sys.stderr)
    mons = model_monitors(model, profile, duration, evaluations=evaluations, nuisance=args.nuisance)
    scenarios = default_model_scenarios(model, mons, duration)
    res = run_model_campaign(model, scenarios, runs=runs, seed=args.seed, duration=duration, inputs=profile,
                             progress=not args.no_progress, evaluations=mons.evaluations if evaluations is None
                             else evaluations, thresholds=mons.fixed, nuisance=args.nuisance)
    onsets = [(sc.faults[0].t0, sc.onset_spread) for sc in scenarios if sc.faults]
    print(f"campaign on model {model.name!r}: {len(scenarios)} scenarios, {res.meta['runs_total']} runs of "
          f"{duration:g} s (times in {res.labels.time_unit}"
          + (f"; faults from {onsets[0][0]:g} s ± {onsets[0][1]:g} s" if onsets else "") + ")")
    for name, text in res.meta["scenario_faults"].items():
        print(f"  {name}: {text}")
    return _write_campaign(res, out, "evaluation", runs, len(scenarios))


def _cmd_compare(args: argparse.Namespace) -> int:
    from .campaign import late_scenarios
    from .robust import EVALUATIONS
    from .servo.campaign import default_scenarios, robust_scenarios, run_campaign

    evaluations = None if args.evaluations is None else tuple(x.strip() for x in args.evaluations.split(",")
                                                               if x.strip())
    bad = [x for x in evaluations or () if x not in EVALUATIONS]
    if bad or evaluations == ():
        raise FDIError(f"--evaluations: {', '.join(repr(x) for x in bad) or 'nothing'} is not an evaluation; give a "
                       f"comma-separated subset of {','.join(EVALUATIONS)}")
    if args.plants is not None and args.hours is None:
        raise FDIError(f"--plants {args.plants} takes --hours (the plants of the fault-free hours)")
    own = args.model is not None and Path(args.model).resolve() != Path(DEFAULT_MODEL).resolve()
    if args.nuisance is not None and not own:
        raise FDIError("--nuisance is an option of a model file's campaign; the servo's cusum monitor holds its own "
                       "nuisance windows (fdi_symbolic.servo.experiments.NUISANCE_SECONDS)")
    model = TransferMatrixModel.from_file(args.model) if own else None     # read before --out is created
    out = writable_dir(args.out, "--out folder")
    if own:
        return _compare_model(args, model, evaluations, out)
    evaluations = EVALUATIONS if evaluations is None else evaluations
    args.runs = 1000 if args.runs is None else args.runs
    args.duration = 30.0 if args.duration is None else args.duration
    if not 3.001 <= args.duration <= 3600.0:
        raise FDIError(f"--duration {args.duration:g}: the servo's campaign takes 3.001 ... 3600 s")
    if args.hours is not None:
        return _false_alarm_hours(args, evaluations, out)
    scenarios = robust_scenarios() if args.scenarios == "robust" else default_scenarios()
    late = dict(late_scenarios(scenarios, args.duration))
    if late:
        need = math.ceil(max(late.values())) + 10
        if not any(sc.faults for sc in scenarios if sc.name not in late):
            raise FDIError(f"every fault scenario starts after the end of the {args.duration:g} s run (onsets up to "
                           f"{max(late.values()):g} s): give --duration {need} or more")
        print(f"fdi-symbolic: warning: leaving out {len(late)} scenario(s) whose fault onsets fall after the end of the "
              f"{args.duration:g} s run: {', '.join(f'{n} (up to {t:g} s)' for n, t in late.items())}; give "
              f"--duration {need} or more to run them", file=sys.stderr)
        scenarios = [sc for sc in scenarios if sc.name not in late]
    res = run_campaign(scenarios, runs=args.runs, seed=args.seed, duration=args.duration, scheduler=args.scheduler,
                       progress=not args.no_progress, workers=_workers(args), evaluations=evaluations)
    return _write_campaign(res, out, "scheme", args.runs, len(scenarios))


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's error contract: one line ``fdi-symbolic: error: ...`` and exit status 2.

    Values that look like negative numbers or lists of them (``--poles -5,-5``) are values, not options.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        # anything that starts like a negative number is a value; its own parser says what is wrong with it
        self._negative_number_matcher = re.compile(r"^-\.?\d")

    def error(self, message: str):  # type: ignore[override]
        print(f"fdi-symbolic: error: {_one_line(message)} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fdi-symbolic", description="Structured residuals for fault detection and isolation",
                epilog="design, structures, codegen and codegen-all take any model file; demo and compare run the "
                       "paper's servo rig, whose model models/servo.toml is the default model (demo --model)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser("design", help="design structured residuals for a model file and print the residual equations, "
                                      "signature, gains and practical detectability (W with --show-W)")
    d.add_argument("model", help="model file (TOML), e.g. models/servo.toml")
    fmt = d.add_mutually_exclusive_group()
    fmt.add_argument("--latex", action="store_true", help="print LaTeX")
    fmt.add_argument("--json", action="store_true", help="print JSON")
    d.add_argument("--normalize", choices=["paper", "none"], help="override the file's [design] normalize")
    d.add_argument("--poles", help="'plant' or comma-separated filter poles, e.g. -5,-5")
    d.add_argument("--scaling", choices=["dc", "none"],
                   help="dc: each residual in the units of the first fault it sees (unit DC gain; the default, except with "
                        "normalize = paper); none: as normalized")
    d.add_argument("--uncertainty", action="store_true",
                   help="thresholds from the declared noise and a false-alarm rate, model-error bounds over the declared "
                        "parameter box, and the smallest detectable faults (of the thresholds, and of the sequential cusum "
                        "test at the same rate, with its mean delay)")
    d.add_argument("--gains", action="store_true",
                   help="DC and peak fault gains, sensor noise gains and the smallest fault each residual sees")
    d.add_argument("--false-alarms", type=_number(float, 1e-9, 1e9, what="--false-alarms"), default=0.1,
                   help="with --uncertainty or --gains: false alarms per hour from noise (default 0.1)")
    d.add_argument("--operating-point", help="with --uncertainty: constant absolute inputs, e.g. u=0.0136 (default: the worst "
                   "over the inputs' declared [signals] ranges; 0 for inputs without one)")
    d.add_argument("--Ts", type=_number(float, *SAMPLE_TIME_RANGE, what="--Ts"),
                   help="with --uncertainty or --gains: sample time in s (default: the file's [codegen] Ts)")
    d.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="evaluate at these parameter values, e.g. vx=10 (repeatable, or comma-separated; the others at "
                        "the file's values; the design and its default pole stay those of the file's values)")
    d.add_argument("--show-W", dest="show_W", action="store_true",
                   help="also print W (r = W (y - G u)), one entry per line")
    d.add_argument("--progress", action="store_true",
                   help="show the design's progress on stderr (per residual, with the time left) even in a log or a "
                        "pipe; without it, only in a terminal and once the design runs longer than 2 s")
    d.set_defaults(func=_cmd_design)
    st = sub.add_parser("structures", help="every achievable signature row of a model file, and the smallest "
                                           "structures with strong and weak isolability")
    st.add_argument("model", help="model file (TOML)")
    st.set_defaults(func=_cmd_structures)
    cg = sub.add_parser("codegen", help="emit C and Python residual filters for a model file")
    cg.add_argument("model", help="model file (TOML)")
    cg.add_argument("--Ts", type=_number(float, *SAMPLE_TIME_RANGE, what="--Ts"),
                    help="sample time in s (default: the file's [codegen] Ts, else its [runtime] Ts; without any, refused)")
    cg.add_argument("--method", choices=["tustin", "zoh"], help="discretization (default: the file's, else tustin)")
    cg.add_argument("--out", help="output folder (default: generated/<name>)")
    cg.add_argument("--name", help="identifier for files and C symbols (default: the model name)")
    cg.add_argument("--langs", default="c,python", help="comma-separated subset of c,python")
    cg.add_argument("--runtime-parameters", action="store_true",
                    help="keep the model parameters as runtime inputs of the generated code (Tustin only)")
    cg.add_argument("--normalize", choices=["paper", "none"], help="override the file's [design] normalize")
    cg.add_argument("--poles", help="'plant' or comma-separated filter poles, e.g. -5,-5 (as for design)")
    cg.add_argument("--scaling", choices=["dc", "none"], help="as for design (default dc, none with normalize = paper)")
    cg.add_argument("--param", action="append", metavar="NAME=VALUE",
                    help="bake these parameter values into the code, e.g. vx=10 (repeatable, or comma-separated; the "
                         "others at the file's values): the runtime-parameter code evaluated there, same design and poles")
    cg.add_argument("--precision", choices=PRECISIONS,
                    help="arithmetic of the generated code (default: the file's [codegen] precision, else double); "
                         "single: float everywhere, for microcontrollers with a single-precision FPU")
    cg.add_argument("--progress", action="store_true", help="as for design (and the reduction's estimate)")
    cg.add_argument("--allow-inaccurate", action="store_true",
                    help="write code whose measured error exceeds 1e-2 of a threshold (refused by default), with a "
                         "warning in the first line of each file")
    cg.set_defaults(func=_cmd_codegen)
    cga = sub.add_parser("codegen-all", help="regenerate OUT/<name>/ for every models/*.toml with a [codegen] table")
    cga.add_argument("models", help="folder of model files")
    cga.add_argument("out", help="output folder (e.g. generated)")
    cga.set_defaults(func=_cmd_codegen_all)
    cmp_ = sub.add_parser("compare", help="Monte-Carlo comparison: on the servo of hardware+model, model-bank and "
                                          "triplex-vote; on any MODEL.toml of its fixed, fixed-robust, adaptive and "
                                          "cusum evaluations; --hours: false alarms per hour against the stated rate")
    cmp_.add_argument("model", nargs="?", help="a model file (default: the servo's campaign); its [campaign] table, "
                                              "else defaults derived from the model, gives the scenarios")
    cmp_.add_argument("--runs", type=_number(int, 1, 1_000_000, what="--runs"), default=None,      # MAX_CAMPAIGN_RUNS
                      help="total runs, spread over the scenarios (default: [campaign] runs, else 1000)")
    cmp_.add_argument("--seed", type=_number(int, 0, 2**32 - 1, what="--seed"), default=0)
    cmp_.add_argument("--duration", type=_number(float, 1e-3, 1e7, what="--duration"), default=None,
                      help="seconds per run (servo: 3.001 ... 3600, default 30; a model: [campaign] duration, else "
                           "20 of its masks)")
    cmp_.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (default: local cores)")
    cmp_.add_argument("--workers", type=_number(int, 1, 1024, what="--workers"),
                      help="local worker processes (default: all cores)")
    cmp_.add_argument("--out", default="out", help="folder for the table and plots (default: out)")
    cmp_.add_argument("--no-progress", action="store_true", help="no progress bar")
    cmp_.add_argument("--hours", type=_number(float, 0.001, 1e6, what="--hours"),
                      help="instead of the scenarios: this many hours of fault-free operation, for the false-alarm "
                           "rate per hour of every scheme (a model: every evaluation) and plant with its 95 %% Poisson "
                           "interval, the rate the evaluation states and the verdict on it (exit status 1 when above "
                           "it); the servo and a model file alike (100 hours: minutes)")
    cmp_.add_argument("--plants", choices=PLANTS, default=None,
                      help="with --hours: nominal, box (plants inside the declared uncertainty: corners, the others "
                           "uniform; the servo: servo_physical.toml's declared set) or both, half the hours each "
                           "(default: both for a model file with declared uncertainty, nominal for the servo and a "
                           "model without)")
    cmp_.add_argument("--nuisance", type=_number(float, 1e-9, 1e7, what="--nuisance"), default=None,
                      help="a model file: seconds of the cusum monitor's GLR windows with the model-error bound's "
                           "terms as nuisance parameters, long enough to span a change of the operating point "
                           "(default: none)")
    cmp_.add_argument("--evaluations", default=None,
                      help="fixed,fixed-robust,adaptive,cusum: how the residuals are evaluated (default: all four; a "
                           "model without declared uncertainty and noise: fixed)")
    cmp_.add_argument("--scenarios", choices=["default", "robust"], default="default",
                      help="default: the paper's fault and model-error scenarios; robust: plants inside "
                           "servo_physical.toml's declared set on a 10-50 rpm step/ramp profile")
    cmp_.set_defaults(func=_cmd_compare)
    demo = sub.add_parser("demo", help="the end-to-end demonstration on the paper's servo")
    demo.add_argument("--model", default=str(DEFAULT_MODEL),
                      help="the servo's model file (default: models/servo.toml; the demo simulates the servo rig, "
                           "other models are refused)")
    demo.add_argument("--out", default="out", help="folder for the figures (default: out)")
    demo.add_argument("--seed", type=_number(int, 0, 2**32 - 1, what="--seed"), default=0, help="noise seed of the scenario runs")
    demo.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (2 on a user error, with a one-line message).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name (default: ``sys.argv[1:]``).

    Examples
    --------
    >>> main(["design", "models/servo.toml", "--json"])  # doctest: +ELLIPSIS
    {...
    0
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:       # --help, or a usage error already reported on one line
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        return args.func(args)
    except InternalError as exc:         # a defect of ours, not a user error: status 1, the traceback when debugging
        if os.environ.get("FDI_SYMBOLIC_DEBUG"):
            raise
        return _fail(f"internal error: {exc}", 1)
    except FDIError as exc:
        return _fail(exc)
    except OSError as exc:
        return _fail(f"{exc.strerror or exc}" + (f": {exc.filename!r}" if exc.filename else ""))
    except (MemoryError, RecursionError) as exc:
        return _fail(f"input too large for this machine ({type(exc).__name__}); see the documentation's Limits page "
                     "(docs/guide/limits.md)")
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except Exception as exc:
        if os.environ.get("FDI_SYMBOLIC_DEBUG"):
            raise
        return _fail(f"internal error {type(exc).__name__}: {exc} (please report it; FDI_SYMBOLIC_DEBUG=1 shows the "
                     "traceback)", 1)


def _fail(exc: object, status: int = 2) -> int:
    print(f"fdi-symbolic: error: {_one_line(exc)}", file=sys.stderr)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
