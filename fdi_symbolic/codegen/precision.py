"""Arithmetic precision of generated filters: single (IEEE binary32) or double, and the form of the realization.

Fast sampling puts the poles of a residual filter near z = 1 (the servo's 0.99873 at Ts = 1 ms).  In the direct
form ``x[k+1] = A x[k] + B z[k]`` single precision then stores ``A`` with an error of about 6e-8 against
``1 - a = 1.3e-3``, which shifts every DC gain by about 5e-5; the delta form ``x[k+1] = x[k] + (Ad x[k] + B z[k])``
with ``Ad = A - I`` stores the small differences themselves and keeps only the rounding of each step.

Two more things matter in single precision: an input entering with equal and opposite coefficients (a residual that
compares two sensors) is subtracted before it is multiplied (see :func:`fdi_symbolic.realize.affine_terms`), and the delta form's
addition ``x + d`` loses ``u |x|`` per sample, a bias that the filter integrates over its time constant; the
``compensated`` form (the default in single precision) carries that rounding error to the next sample (Kahan's
compensated summation).  :mod:`fdi_symbolic.codegen.accuracy` measures what each form costs on long records.

Owns: precision and form of generated code.  May import: :mod:`fdi_symbolic.errors` and :mod:`fdi_symbolic.realize`.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> float(delta_form(f).A[0, 0]) < 0
True
>>> float32_literal(0.1)
'0.1f'
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import sympy as sp

from ..errors import CodegenError
from ..realize import DiscreteResidualFilter

__all__ = ["PRECISIONS", "FORMS", "check_precision", "float32_literal", "delta_form"]

PRECISIONS = ("double", "single")
#: "direct": x+ = A x + B z; "delta": x+ = x + ((A - I) x + B z); "compensated": the delta form whose addition
#: x + d carries its rounding error to the next sample (Kahan's compensated summation, one carry per state)
FORMS = ("direct", "delta", "compensated")


def check_precision(precision: object, form: object = None, where: str = "") -> tuple[str, str]:
    """Validated ``(precision, form)``; the form defaults to ``compensated`` in single and ``direct`` in double
    precision.  The one check of a precision (the CLI's ``--precision`` and ``[codegen] precision`` included).

    Parameters
    ----------
    precision : {"double", "single"}
        The precision to check.
    form : {"direct", "delta", "compensated"}, optional
        The realization form; None: the precision's default.
    where : str
        Where the precision came from, named in the error (e.g. ``"--precision"``); empty: not named.

    Examples
    --------
    >>> check_precision("single")
    ('single', 'compensated')
    """
    if precision not in PRECISIONS:
        src = f" ({where})" if where else ""
        raise CodegenError(f"precision must be one of {list(PRECISIONS)}{src}, got {precision!r}")
    if form is None:
        form = "compensated" if precision == "single" else "direct"
    if form not in FORMS:
        raise CodegenError(f"form must be one of {list(FORMS)}, got {form!r}")
    return str(precision), str(form)


def float32_literal(v: float) -> str:
    """The shortest decimal that reads back as the binary32 nearest to *v*, as a C ``float`` literal (NAN for NaN).

    Parameters
    ----------
    v : float
        The value (any double; NaN and infinities allowed).

    Returns
    -------
    str
        The C literal (``0.9987318f``).

    Examples
    --------
    >>> float32_literal(0.9987317691819911), float32_literal(3.0), float32_literal(float("nan"))
    ('0.9987318f', '3.0f', 'NAN')
    """
    v = float(v)
    if v != v:
        return "NAN"
    if not math.isfinite(v) or abs(v) > float(np.finfo(np.float32).max):
        raise CodegenError(f"coefficient {v!r} does not fit single precision")
    s = str(np.float32(v))
    if "." not in s and "e" not in s:
        s += ".0"
    return s + "f"


def delta_form(filt: DiscreteResidualFilter) -> DiscreteResidualFilter:
    """A copy of *filt* whose ``A`` is ``A - I`` (numeric and, for runtime parameters, symbolic and cancelled), for
    code that computes ``x + ((A - I) x + B z)``.  The copy remembers the filter it came from (its poles).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.

    Returns
    -------
    DiscreteResidualFilter
        The copy with ``A - I`` in place of ``A``.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> bool(abs(delta_form(f).A[0, 0] - (f.A[0, 0] - 1)) == 0)
    True
    """
    if not isinstance(filt, DiscreteResidualFilter):
        raise CodegenError(f"expected a DiscreteResidualFilter, got {type(filt).__name__}")
    A = filt.A - np.eye(filt.nx)
    symbolic = filt.symbolic
    if symbolic is not None:
        As = sp.Matrix(symbolic[0]) - sp.eye(filt.nx)
        As = As.applyfunc(sp.cancel)
        symbolic = (As, *symbolic[1:])
    out = dataclasses.replace(filt, A=A, symbolic=symbolic)
    out.__dict__["_direct"] = filt.__dict__.get("_direct", filt)
    return out
