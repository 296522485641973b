"""The generated set of files: :func:`generated_files` (``<name>.c``, ``<name>.h``, ``<name>.py`` and
``<name>.manifest.json`` as texts) and :func:`emit`, which writes them into a folder as one set, atomically; and
the path from a model file to its code (what ``fdi-symbolic codegen`` does): :func:`codegen_filter` (the design
and realization with the file's ``[codegen]`` options), :func:`model_code_files` (the files, measured for accuracy)
and :func:`write_model_code`.

Owns: which files a generation makes, the manifest, and how a model file's options become code.  May import:
:mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.files`, :mod:`fdi_symbolic.model`, :mod:`fdi_symbolic.design`,
:mod:`fdi_symbolic.realize` and the codegen modules before it (``precision``, ``names``, ``structure``, ``c``,
``python``, ``thresholds``, ``sequential``, ``compiled``, ``accuracy``; the accuracy check is imported on use).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..design import design_structured_residuals
from ..errors import CodegenError, FDIError
from ..files import writable_dir, write_files
from ..model import TransferMatrixModel
from ..realize import DiscreteResidualFilter, realize
from .c import c_header, c_source
from .names import safe_name
from .precision import check_precision
from .python import _with_exports, python_source
from .sequential import _c_cusum, _cusum_spec, _manifest_entry, _py_cusum
from .structure import _check_filter, _check_form, _check_single_runtime, _declared_bounds, pole_rule
from .thresholds import _c_thresholds, _py_thresholds, _threshold_spec

__all__ = ["LANGS", "emit", "generated_files", "read_generated", "manifest_name", "check_case_clash",
           "codegen_filter", "model_code_files", "write_model_code"]

LANGS = ("c", "python")


def _manifest(filt: DiscreteResidualFilter, name: str, files: dict[str, str], extra: dict | None = None) -> str:
    import casadi as ca

    design = filt.design
    info = {
        "name": name,
        "generator": "fdi-symbolic",
        "casadi": ca.__version__,
        "model": filt.name,
        "inputs": list(filt.inputs),
        "residuals": list(filt.residuals),
        "parameters": {k: float(v) for k, v in filt.params.items()},
        "runtime_parameters": list(filt.runtime_parameters),
        "Ts": float(filt.Ts),
        "method": filt.method,
        "nx": filt.nx, "nz": filt.nz, "nr": filt.nr,
        "A": filt.A.tolist(), "B": filt.B.tolist(), "C": filt.C.tolist(), "D": filt.D.tolist(),
        **(extra or {}),
        "sha256": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(files.items())},
    }
    if design is not None:
        info["residual_equations"] = [f"{e.lhs} = {e.rhs}" for e in design.residual_equations()]
        info["faults"] = list(design.faults)
        info["signature"] = design.signature.to_dict()
        info["signature_table"] = design.signature.table().splitlines()
        info["normalize"] = design.normalize
        info["pole_rule"] = pole_rule(filt)
    return json.dumps(info, indent=2, sort_keys=False) + "\n"


def emit(filt: DiscreteResidualFilter, outdir: str | os.PathLike, name: str | None = None,
         langs: Iterable[str] = LANGS, thresholds: Any = None, envelope: Any = None, precision: str = "double",
         form: str | None = None, accuracy: Any = None, sequential: Any = None) -> list[Path]:
    """Write the generated filter into *outdir* as one set, atomically; return the written paths.

    The files (:func:`generated_files`) are staged as hidden temporary files and swapped in together: a failure
    part-way restores the files already replaced, so *outdir* holds the previous set or the new one, never a mix.

    The code treats an invalid sample as :meth:`~fdi_symbolic.monitor.ResidualMonitor.step` does: a ``z`` holding
    NaN or inf, or a finite value outside its signal's declared range (the model's ``signal_ranges``, from the
    model file's ``[signals]`` table, baked in as ``<NAME>_ZMIN``/``<NAME>_ZMAX`` and ``ZMIN``/``ZMAX``, less the
    operating point z0), is skipped: the filter's step returns 1 in C and NaN residuals in both languages (the
    monitor's ``valid`` False), its state unchanged; the thresholds keep their state and J, the sequential test its
    state and g, and fires nothing.  A model without declared ranges gets the finite check alone.  The Python
    module's ``__all__`` lists every public name it defines (``Thresholds`` and ``Cusum`` where emitted).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    outdir : path
        Target folder (created if needed).  Only ``<name>.c``, ``<name>.h``, ``<name>.py`` and ``<name>.manifest.json``
        are replaced, each atomically; other files in the folder are left alone.
    name : str, optional
        Identifier for files and C symbols (default: the model name).
    langs : iterable of {"c", "python"}
        The languages generated (default both).
    thresholds : sequence of float, optional
        Noise thresholds (one per residual): with them the code also computes the robust thresholds
        ``J = thresholds + model-error bound`` sample by sample (C ``<name>_thresholds``, Python ``Thresholds``).
    envelope : ModelErrorBound or ModelErrorEnvelope, optional
        The model-error bound: :class:`fdi_symbolic.modelerror.ModelErrorBound` (from z, provable over the declared
        box) or :class:`fdi_symbolic.thresholds.ModelErrorEnvelope` (from the inputs, sampled); without it
        J = thresholds.
    precision : {"double", "single"}
        The arithmetic of the C code (``float`` everywhere in single precision) and of the Python module (numpy
        float32 in single precision, bit for bit the C code's).
    form : {"direct", "delta", "compensated"}, optional
        The realization the code computes (default: compensated in single, direct in double precision; see
        :mod:`fdi_symbolic.codegen.precision`).
    accuracy : PrecisionReport, optional
        The measured cost of the precision (:func:`fdi_symbolic.codegen.accuracy.measure_precision`): stated in the header
        and the manifest.
    sequential : CusumTest, optional
        A sequential test of this filter (:class:`fdi_symbolic.sequential.CusumTest`): the code then also computes
        its statistics and decisions sample by sample (C ``<name>_cusum_reset`` / ``<name>_cusum``, Python
        ``Cusum``), the residuals whitened and, with *envelope* a ``ModelErrorBound``, the bound through the
        whitening filters as the dead zone (:class:`fdi_symbolic.sequential.WhitenedBound`); the same statistics
        as ``ResidualMonitor(..., sequential=test, upper=envelope).step``.  Any other envelope is refused.  Without
        *thresholds* the envelope is the dead zone only.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> [p.name for p in emit(f, pathlib.Path(tempfile.mkdtemp()) / "s", "servo", langs=("python",))]
    ['servo.py', 'servo.manifest.json']

    With a sequential test (the cusum in C and Python beside the filter):

    >>> from fdi_symbolic.sequential import CusumTest
    >>> test = CusumTest(f, {"y1": 0.5, "y2": 0.5}, hours=10.0)
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "s"
    >>> _ = emit(f, out, "servo", sequential=test)
    >>> "void servo_cusum(double *q, const double *z, const double *r, int active, int *fired, double *g);" in (
    ...     out / "servo.h").read_text()
    True
    """
    files = generated_files(filt, name, langs, thresholds, envelope, precision, form, accuracy, sequential=sequential)
    check_case_clash(Path(outdir), safe_name(filt.name if name is None else name))
    return write_files(outdir, files, CodegenError)


def check_case_clash(folder: Path, name: str) -> None:
    """Raise :class:`CodegenError` where *folder* holds another model's generated files whose name differs from
    *name* only in case: both would have the include guard ``NAME_H`` and macros ``NAME_...``, and on a
    case-insensitive file system (macOS, Windows) the same files.

    Parameters
    ----------
    folder : pathlib.Path
        The output folder (nothing to check where it does not exist yet).
    name : str
        The name the new files are generated under.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> check_case_clash(pathlib.Path(tempfile.mkdtemp()), "servo")     # an empty folder: nothing to refuse
    """
    if not folder.is_dir():
        return
    for p in folder.iterdir():
        stem = p.name.split(".", 1)[0]
        if stem != name and stem.lower() == name.lower() and p.name.endswith((".c", ".h", ".py", ".manifest.json")):
            raise CodegenError(f"{str(folder)!r} holds {p.name} of the model {stem!r}: {name!r} differs from it only in "
                               f"case, so both would have the include guard {name.upper()}_H and, on a "
                               "case-insensitive file system, the same files; choose another name or folder")


def generated_files(filt: DiscreteResidualFilter, name: str | None = None, langs: Iterable[str] = LANGS,
                    thresholds: Any = None, envelope: Any = None, precision: str = "double", form: str | None = None,
                    accuracy: Any = None, warning: str | None = None, sequential: Any = None) -> dict[str, str]:
    """The files :func:`emit` writes, as ``{file name: text}``, without writing anything (same arguments).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    name : str, optional
        Identifier for files and C symbols (default: the model name).
    langs : iterable of {"c", "python"}
        The languages generated (default both).
    thresholds : sequence of float, optional
        Noise thresholds, one per residual: the code then also computes the robust thresholds.
    envelope : ModelErrorBound or ModelErrorEnvelope, optional
        The model-error bound added to *thresholds* (without it J = thresholds).
    precision : {"double", "single"}
        The arithmetic of the code (default double).
    form : {"direct", "delta", "compensated"}, optional
        The realization computed (default: compensated in single, direct in double precision).
    accuracy : PrecisionReport, optional
        The measured cost of the precision, stated in the header and the manifest.
    warning : str, optional
        One line written first in every file (code written although measured inaccurate).
    sequential : CusumTest, optional
        A sequential test of this filter: the code also computes its statistics and decisions (see :func:`emit`).

    Returns
    -------
    dict of str to str
        File name -> text.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> list(generated_files(f, "servo", langs=("c",)))
    ['servo.c', 'servo.h', 'servo.manifest.json']
    """
    _check_filter(filt)
    name = safe_name(filt.name if name is None else name)
    langs = tuple(langs)
    bad = [x for x in langs if x not in LANGS]
    if bad or not langs:
        raise CodegenError(f"langs must be a non-empty subset of {list(LANGS)}, got {list(langs)}")
    precision, form = _check_form(filt, precision, form)
    spec = _threshold_spec(filt, thresholds, envelope) if thresholds is not None or sequential is None else None
    seq = None if sequential is None else _cusum_spec(filt, sequential, envelope)
    bounds = _declared_bounds(filt)       # the declared signal ranges every part checks z against (or None)
    for part in (spec, seq):
        if part is not None:
            part["bounds"] = bounds
    if accuracy is not None and not (hasattr(accuracy, "lines") and getattr(accuracy, "form", None) == form
                                     and getattr(accuracy, "precision", None) == precision):
        raise CodegenError(f"accuracy must be the PrecisionReport of this precision ({precision}) and form ({form})")
    note = "\n".join(accuracy.lines()) if accuracy is not None else ""
    files: dict[str, str] = {}
    if "c" in langs:
        c_text, h_text = c_source(filt, name, precision, form), c_header(filt, name, precision, form, note)
        end = f"\n#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {name.upper()}_H */\n"
        for part in ([_c_thresholds(spec, name, precision)] if spec is not None else []) + \
                ([_c_cusum(seq, name, precision)] if seq is not None else []):
            c_text += part[0]
            h_text = h_text[: -len(end)] + part[1] + end if h_text.endswith(end) else h_text + part[1]
        c_text, h_text = _generation_marked(name, c_text, h_text)
        files[f"{name}.c"] = c_text
        files[f"{name}.h"] = h_text
    if "python" in langs:
        files[f"{name}.py"] = _with_exports(python_source(filt, name, precision, form)
                                            + (_py_thresholds(spec, precision) if spec is not None else "")
                                            + (_py_cusum(seq, precision) if seq is not None else ""))
    measured = None if accuracy is None else {
        "samples": accuracy.samples,
        "thresholds": {r: float(f"{v:.3g}") for r, v in zip(filt.residuals, accuracy.thresholds)},
        "worst_fraction_of_threshold_at_most": {r: v for r, v in zip(filt.residuals, accuracy.bounds())}}
    if warning is not None:
        if not isinstance(warning, str) or "\n" in warning or "*/" in warning:
            raise CodegenError("warning must be one line of text")
        for k in list(files):
            files[k] = (f"/* {warning} */\n" if k.endswith((".c", ".h")) else f"# {warning}\n") + files[k]
    extra = {"precision": precision, "form": form, "measured_precision": measured}
    if seq is not None:
        extra["sequential"] = _manifest_entry(seq, name)
    if warning is not None:
        extra["warning"] = warning
    files[manifest_name(name)] = _manifest(filt, name, files, extra)
    return files


def read_generated(folder: str | os.PathLike, name: str) -> dict[str, str]:
    """The generated set of model *name* in *folder* as ``{file name: text}``, checked whole: every file the manifest
    lists has the SHA-256 it states.  A reader that takes its files through this never uses a mix of two code
    generations (a ``.c`` read while :func:`emit` replaced the folder, beside the manifest of the set before):
    it gets :class:`CodegenError` and reads again.

    Parameters
    ----------
    folder : path
        The folder the set was generated into.
    name : str
        The model's generated name (``<name>.c`` ...).

    Returns
    -------
    dict of str to str
        File name -> text, the manifest included.

    Examples
    --------
    >>> sorted(read_generated("generated/servo", "servo"))
    ['servo.c', 'servo.h', 'servo.manifest.json', 'servo.py']
    """
    folder = Path(folder)
    man = folder / manifest_name(name)
    try:
        text = man.read_text(encoding="utf-8")
        hashes = json.loads(text)["sha256"]
        out = {k: (folder / k).read_text(encoding="utf-8") for k in hashes}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CodegenError(f"{str(folder)!r} holds no complete generated set of {name!r}: {exc}") from None
    bad = [k for k, h in hashes.items() if hashlib.sha256(out[k].encode()).hexdigest() != h]
    if bad:
        raise CodegenError(f"{str(folder)!r}: {', '.join(bad)} differ from the manifest of {name!r} (a code generation "
                           "in progress, or files edited by hand): read them again")
    out[man.name] = text
    return out


def manifest_name(name: str) -> str:
    """The manifest's file name of the model *name*: one per model, so models generated into one folder keep theirs.

    Parameters
    ----------
    name : str
        The model's generated name.

    Returns
    -------
    str
        ``<name>.manifest.json``.

    Examples
    --------
    >>> manifest_name("servo")
    'servo.manifest.json'
    """
    return f"{safe_name(name)}.manifest.json"


def _generation_marked(name: str, c_text: str, h_text: str) -> tuple[str, str]:
    """The header defines ``<NAME>_GENERATION`` (32 bits of the SHA-256 of both texts) and the source refuses to
    compile against a header of another generation: ``make`` during a code generation cannot build a new ``.c``
    with an old ``.h``.  The same texts give the same number (``generated/`` stays reproducible)."""
    N = name.upper()
    gen = hashlib.sha256((c_text + "\0" + h_text).encode()).hexdigest()[:8]
    guard = f"#define {N}_H\n"
    if guard not in h_text or f'#include "{name}.h"\n' not in c_text:  # pragma: no cover - the templates have both
        raise CodegenError(f"internal: the generated texts of {name!r} lack the include guard or the include")
    h_text = h_text.replace(guard, f"{guard}#define {N}_GENERATION 0x{gen}UL   /* the .c checks it */\n", 1)
    check = (f'#include "{name}.h"\n#if !defined({N}_GENERATION) || {N}_GENERATION != 0x{gen}UL\n'
             f'#error "{name}.c and {name}.h are from different code generations: generate them again together"\n'
             "#endif\n")
    return c_text.replace(f'#include "{name}.h"\n', check, 1), h_text


# --------------------------------------------------------------------------------------- a model file's code
def codegen_filter(model: TransferMatrixModel, *, Ts: float | None = None, method: str | None = None,
                   runtime: bool | None = None, params: Mapping[str, float] | None = None,
                   precision: str | None = None, design_options: Mapping[str, Any] | None = None,
                   progress: bool | None = None) -> tuple[DiscreteResidualFilter, str]:
    """The filter the code of *model* is generated from, and its precision: the design with the file's ``[design]``
    options (updated by *design_options*), realized with ``[codegen] Ts, method, runtime_parameters``; the precision
    *precision*, else ``[codegen] precision`` (default double).  The sample time is *Ts*, else ``[codegen] Ts``,
    else ``[runtime] Ts``; a model without any is refused (no default sample time fits every plant).  *params* bakes
    those values in (the others at their nominal values); the design and its default pole are those of the file's
    nominal values, so the code equals the runtime-parameter code evaluated at the same values.

    The messages name the command-line options beside the model file's keys (``--Ts`` is *Ts*, ``--param`` is
    *params*), as ``fdi-symbolic codegen`` prints them.

    Parameters
    ----------
    model : TransferMatrixModel
        The model, with its file's ``[codegen]``, ``[runtime]`` and design options.
    Ts : float, optional
        Sample time in seconds (default: ``[codegen] Ts``, else ``[runtime] Ts``).
    method : str, optional
        Discretization method (default: ``[codegen] method``, else ``"tustin"``).
    runtime : bool, optional
        Keep the parameters as run-time inputs of the code (default: ``[codegen] runtime_parameters``, unless
        *params* bakes values in).
    params : mapping of str to float, optional
        Parameter values baked into the code (checked by :meth:`TransferMatrixModel.validate_params`).
    precision : {"double", "single"}, optional
        The code's arithmetic (default: ``[codegen] precision``, else double).
    design_options : mapping, optional
        Keywords of :func:`~fdi_symbolic.design.design_structured_residuals` that replace the file's ``[design]``
        ones (``normalize``, ``poles``, ``scaling``, ``progress``).
    progress : bool, optional
        The realization's progress (:func:`~fdi_symbolic.realize.realize`).

    Returns
    -------
    (DiscreteResidualFilter, str)
        The realized filter and the precision (``"single"`` or ``"double"``).

    Examples
    --------
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> filt, precision = codegen_filter(m)
    >>> filt.Ts, precision
    (0.5, 'single')
    """
    cfg = model.options.codegen
    params = model.validate_params(dict(params)) if params else {}
    if params and runtime:
        raise FDIError("--param bakes parameter values into the code; with --runtime-parameters give them at run time "
                       "(p of <name>_step, or ResidualFilter(params=...)), or leave out --runtime-parameters")
    if Ts is None:
        Ts = cfg.Ts if cfg.Ts is not None else model.options.runtime.Ts
        if Ts is None:
            raise CodegenError(f"model {model.name!r} has no sample time: give --Ts (seconds), or Ts in the model "
                               "file's [codegen] (or [runtime]) table")
        Ts = float(Ts)
    method = (cfg.method or "tustin") if method is None else method
    runtime = bool(cfg.runtime_parameters) and not params if runtime is None else runtime
    precision, _ = check_precision(precision or cfg.precision or "double", where="[codegen] precision or --precision")
    if runtime:         # before any design: refused at once, not after the design's seconds
        _check_single_runtime(precision, [p.name for p in model.parameters])
    opts = model.design_options()
    if model.options.design.scaling is None:
        opts["scaling"] = "auto"        # the default of design_structured_residuals: dc, none with normalize = paper
    opts.update(design_options or {})
    design = design_structured_residuals(model, **opts)
    values = {**model.nominal, **params}
    return realize(design, params=None if runtime else values, Ts=Ts, method=method, progress=progress), precision


class _HeaderReport:
    """A single-precision report with the double-precision measurement added to its header lines."""

    def __init__(self, report, extra: str) -> None:
        self._report, self._extra = report, extra

    def __getattr__(self, name: str):
        return getattr(self._report, name)

    def lines(self) -> list[str]:
        lines = self._report.lines()
        return lines[:2] + [self._extra] + lines[2:]


def _accuracy_checked(model: TransferMatrixModel, filt: DiscreteResidualFilter, precision: str, allow: bool):
    """Measure the generated code's accuracy (:func:`fdi_symbolic.codegen.accuracy.check_accuracy`); refuse code off
    by more than ``ACCURACY_LIMIT`` of a threshold unless *allow*, with one line naming the residual, the error, the
    cause found and the fix."""
    from ..realize import near_cancellations
    from .accuracy import ACCURACY_LIMIT, check_accuracy

    check = check_accuracy(model, filt, precision)
    bad = check.failures()
    if not bad or allow:
        return check
    r, prec, frac = bad[0]
    close = [c for c in near_cancellations(filt.design, filt.params, rel=1e-2) if c[0] == r] \
        if filt.design is not None and not filt.runtime_parameters else []
    if close:
        _, sig, p, z, dist = close[0]
        cause = (f"its filter pole s = {p.real:.6g} is within {dist:.0e} (relative) of the zero s = {z.real:.6g} of "
                 f"its {sig} entry (a plant pole it nearly cancels)")
    else:
        cause = "its realization is ill-conditioned at this sample time"
    raise CodegenError(f"residual {r} in {prec} precision is off by {frac:.1e} of its threshold (limit "
                       f"{ACCURACY_LIMIT:g}; measured on {check.double.samples:,} samples against {check.reference}): "
                       f"{cause}; use --poles plant (or poles farther from the plant's), or --allow-inaccurate to "
                       "write it with a warning")


def model_code_files(model: str | os.PathLike | TransferMatrixModel, *, out: str | os.PathLike | None = None,
                     name: str | None = None, langs: Iterable[str] = LANGS, allow_inaccurate: bool = False,
                     **filter_options: Any) -> tuple[Path, dict[str, str]]:
    """The output folder and the files the code of *model* (a model file or a model) is, nothing written yet: the
    filter of :func:`codegen_filter`, its accuracy in its precision measured
    (:func:`~fdi_symbolic.codegen.accuracy.check_accuracy`) and stated in the header, code off by more than
    ``ACCURACY_LIMIT`` of a threshold refused unless *allow_inaccurate* (then written with a warning line).

    Parameters
    ----------
    model : str, path or TransferMatrixModel
        The model file, or the model.
    out : str or path, optional
        The output folder (created, checked writable); default ``generated/<name>``, which must not be a symbolic
        link.
    name : str, optional
        Identifier of the files and C symbols (default: the model's name).
    langs : iterable of {"c", "python"}
        The languages generated (default both).
    allow_inaccurate : bool
        Write code measured inaccurate, with a warning line first in every file.
    **filter_options : Any
        Keywords of :func:`codegen_filter` (``Ts``, ``method``, ``runtime``, ``params``, ``precision``,
        ``design_options``, ``progress``).

    Returns
    -------
    (pathlib.Path, dict of str to str)
        The folder and ``{file name: text}``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder, files = model_code_files("models/servo.toml", out=pathlib.Path(tempfile.mkdtemp()) / "s",
    ...                                  langs=("python",))
    >>> sorted(files)
    ['servo.manifest.json', 'servo.py']
    """
    model = model if isinstance(model, TransferMatrixModel) else TransferMatrixModel.from_file(model)
    name = name or model.name
    named_here = out is None
    out = Path("generated") / name if out is None else Path(out)
    writable_dir(out, "output folder", link=not named_here)
    filt, precision = codegen_filter(model, **filter_options)
    check = _accuracy_checked(model, filt, precision, bool(allow_inaccurate))
    report = check.single                    # what single precision costs, and double against long double
    report = check.double if report is None else _HeaderReport(report, check.double_line())
    warning = None
    if check.failures():
        r, prec, frac = check.failures()[0]
        warning = (f"WARNING: INACCURATE (written with --allow-inaccurate): residual {r} in {prec} precision is off by "
                   f"{frac:.1e} of its threshold (measured)")
    return out, generated_files(filt, name, langs, precision=precision, accuracy=report, warning=warning)


def write_model_code(model: str | os.PathLike | TransferMatrixModel, **options: Any) -> list[Path]:
    """Write the code of *model* (:func:`model_code_files`, same keywords) into its folder as one set; returns the
    paths written.

    Parameters
    ----------
    model : str, path or TransferMatrixModel
        The model file, or the model.
    **options : Any
        Keywords of :func:`model_code_files` and :func:`codegen_filter`.

    Returns
    -------
    list of pathlib.Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> [p.name for p in write_model_code("models/servo.toml", out=pathlib.Path(tempfile.mkdtemp()) / "s",
    ...                                   langs=("python",))]
    ['servo.py', 'servo.manifest.json']
    """
    out, files = model_code_files(model, **options)
    check_case_clash(Path(out), next(k for k in files if k.endswith(".manifest.json")).split(".", 1)[0])
    return write_files(out, files, CodegenError)
