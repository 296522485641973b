"""The generated set of files: :func:`generated_files` (``<name>.c``, ``<name>.h``, ``<name>.py`` and
``<name>.manifest.json`` as texts) and :func:`emit`, which writes them into a folder as one set, atomically.

Owns: which files a generation makes and the manifest.  May import: :mod:`fdi_symbolic.errors`,
:mod:`fdi_symbolic.files`, :mod:`fdi_symbolic.realize` and the codegen emitters (``names``, ``structure``, ``c``,
``python``, ``thresholds``).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import CodegenError
from ..files import write_files
from ..realize import DiscreteResidualFilter
from .c import c_header, c_source
from .names import safe_name
from .python import python_source
from .structure import _check_filter, _check_form, pole_rule
from .thresholds import _c_thresholds, _py_thresholds, _threshold_spec

__all__ = ["LANGS", "emit", "generated_files", "read_generated", "manifest_name", "check_case_clash"]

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
         form: str | None = None, accuracy: Any = None) -> list[Path]:
    """Write the generated filter into *outdir* as one set, atomically; return the written paths.

    The files (:func:`generated_files`) are staged as hidden temporary files and swapped in together: a failure
    part-way restores the files already replaced, so *outdir* holds the previous set or the new one, never a mix.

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

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> [p.name for p in emit(f, pathlib.Path(tempfile.mkdtemp()) / "s", "servo", langs=("python",))]
    ['servo.py', 'servo.manifest.json']
    """
    files = generated_files(filt, name, langs, thresholds, envelope, precision, form, accuracy)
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
                    accuracy: Any = None, warning: str | None = None) -> dict[str, str]:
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
    spec = _threshold_spec(filt, thresholds, envelope)
    if accuracy is not None and not (hasattr(accuracy, "lines") and getattr(accuracy, "form", None) == form
                                     and getattr(accuracy, "precision", None) == precision):
        raise CodegenError(f"accuracy must be the PrecisionReport of this precision ({precision}) and form ({form})")
    note = "\n".join(accuracy.lines()) if accuracy is not None else ""
    files: dict[str, str] = {}
    if "c" in langs:
        c_text, h_text = c_source(filt, name, precision, form), c_header(filt, name, precision, form, note)
        if spec is not None:
            c_th, h_th = _c_thresholds(spec, name, precision)
            c_text += c_th
            end = f"\n#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {name.upper()}_H */\n"
            h_text = h_text[: -len(end)] + h_th + end if h_text.endswith(end) else h_text + h_th
        c_text, h_text = _generation_marked(name, c_text, h_text)
        files[f"{name}.c"] = c_text
        files[f"{name}.h"] = h_text
    if "python" in langs:
        files[f"{name}.py"] = (python_source(filt, name, precision, form)
                               + (_py_thresholds(spec, precision) if spec is not None else ""))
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
