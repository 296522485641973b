"""The C emitter: the translation unit ``<name>.c`` (CasADi's kernels and the wrapper functions) and the header
``<name>.h``, and :func:`tidy_casadi`, the one rewriter of CasADi's generated C (warning-free, single-precision
literals, inlined kernels and helpers).

Owns: C source text of a residual filter.  May import: :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.realize` and
the codegen modules ``precision``, ``names`` and ``structure``.
"""

from __future__ import annotations

import re

from ..errors import CodegenError
from ..realize import DiscreteResidualFilter
from .names import _c_num, _c_real, _identifiers, _num, safe_name
from .precision import PRECISIONS, delta_form, float32_literal
from .structure import (
    _check_filter,
    _check_form,
    _coefficient_grid,
    _coefficients,
    _declared_bounds,
    _positive_indices,
    operating_point,
    pole_rule,
)

__all__ = ["c_source", "c_header", "tidy_casadi", "CASADI_HELPERS"]

_F_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")


_KERNEL_SIG = re.compile(r"(int casadi_f\d+\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, "
                         r"casadi_real\* w, int mem\) \{)\n")


#: CasADi's runtime helpers that :func:`tidy_casadi` can make ``static inline``
CASADI_HELPERS = ("fmax", "fmin", "fabs", "sign")


def tidy_casadi(code: str, precision: str = "double", *, kernels: int = 0, inline: str = "static inline",
                helpers: bool = False, finite_minmax: bool = False) -> str:
    """CasADi's generated C (``CodeGenerator.dump()``) rewritten for embedding: the one rewriter of CasADi's output.

    Always warning-free under ``-Wall -Wextra -Wconversion -Wdouble-promotion`` (the kernels' unused work arguments
    are cast to void); in single precision every floating constant of the kernels is written as the nearest binary32
    with an ``f`` suffix (no double arithmetic anywhere).

    Parameters
    ----------
    code : str
        The C text CasADi generated.
    precision : {"double", "single"}
        The arithmetic of the code (``casadi_real`` is ``float`` in single precision).
    kernels : int
        How many kernels ``casadi_f0 ... casadi_f<kernels-1>`` to declare *inline* instead of ``static`` (0: none);
        each must occur exactly once, else :class:`~fdi_symbolic.errors.CodegenError` (a CasADi format change).
    inline : str
        What those kernels are declared with (a storage class, or a macro that expands to one).
    helpers : bool
        Make CasADi's runtime helpers (:data:`CASADI_HELPERS`) ``static inline`` too, so the compiler inlines them
        instead of calling each through a shared library's PLT.
    finite_minmax : bool
        ``casadi_fmin``/``casadi_fmax`` as comparisons instead of libm calls: equal for finite values, so only for
        code whose signals are finite.

    Examples
    --------
    >>> code = "static int casadi_f0(const casadi_real** arg) {\\n  a0=0.1;\\n}"
    >>> print(tidy_casadi(code, "single", kernels=1))
    static inline int casadi_f0(const casadi_real** arg) {
      a0=0.1f;
    }
    """
    if not isinstance(code, str):
        raise CodegenError(f"code must be CasADi's generated C as a str, got {type(code).__name__}")
    if precision not in PRECISIONS:
        raise CodegenError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")
    if not isinstance(kernels, int) or isinstance(kernels, bool) or kernels < 0:
        raise CodegenError(f"kernels must be a count of kernels (an int >= 0), got {kernels!r}")
    code = _KERNEL_SIG.sub(lambda m: m.group(1) + "\n  (void)arg; (void)res; (void)iw; (void)w; (void)mem;\n", code)
    code = re.sub(r"(void \w+_release\(int mem\) \{)\n\}", r"\1\n  (void)mem;\n}", code)
    if precision == "single":
        lines = code.split("\n")
        for k, line in enumerate(lines):
            if re.match(r"\s+a\d+=", line):
                lines[k] = _F_LITERAL.sub(lambda m: float32_literal(float(m.group(1))), line)
        code = "\n".join(lines)
    for k in range(kernels):
        kernel = f"static int casadi_f{k}("
        if code.count(kernel) != 1:  # pragma: no cover - guards against a CasADi format change
            raise CodegenError("unexpected CasADi code layout: cannot find the generated kernels")
        code = code.replace(kernel, f"{inline} int casadi_f{k}(")
    if helpers:
        for h in CASADI_HELPERS:
            code = code.replace(f"\ncasadi_real casadi_{h}(", f"\nstatic inline casadi_real casadi_{h}(")
    if finite_minmax:
        code = code.replace("return fmax(x, y);", "return x>y ? x : y;").replace("return fmin(x, y);",
                                                                                 "return x<y ? x : y;")
    return code


def _casadi_functions(filt: DiscreteResidualFilter, name: str, delta: bool = False, group: bool = False):
    """(step kernel, coefficient function or None); *delta*: the filter's A is A - I and the kernel computes
    x + (A x + B z); *group*: equal and opposite input coefficients share one product
    (:func:`~fdi_symbolic.realize.affine_terms`)."""
    import casadi as ca

    from ..realize import _sx_affine

    if not filt.runtime_parameters:
        x, z = ca.SX.sym("x", filt.nx), ca.SX.sym("z", filt.nz)
        xn = _sx_affine(filt.A.tolist(), filt.B.tolist(), x, z, group)
        r = _sx_affine(filt.C.tolist(), filt.D.tolist(), x, z, group)
        step = ca.Function(f"{name}_casadi_step", [x, z], [x + xn if delta else xn, r], ["x", "z"], ["x_next", "r"])
        return step, None
    x = ca.SX.sym("x", filt.nx)
    z = ca.SX.sym("z", filt.nz)
    p, entries, exprs, charpoly, _ = _coefficients(filt)
    c = ca.SX.sym("c", len(entries))
    g = _coefficient_grid(filt, lambda k: c[k])
    xn = _sx_affine(g["A"], g["B"], x, z)
    step = ca.Function(f"{name}_casadi_step", [x, z, c],
                       [x + xn if delta else xn, _sx_affine(g["C"], g["D"], x, z)],
                       ["x", "z", "c"], ["x_next", "r"])
    coeffs = ca.Function(f"{name}_casadi_coeffs", [p], [ca.vertcat(*exprs) if exprs else ca.SX(0, 1),
                                                          ca.vertcat(*charpoly) if charpoly else ca.SX(0, 1)],
                         ["p"], ["c", "a"])
    return step, coeffs


_C_SCHUR = """/* 1 when every root of z^n + a[0] z^(n-1) + ... + a[n-1] lies strictly inside the unit circle (Schur-Cohn-Jury
 * step-down recursion), else 0.  Applied to each parameter-dependent square-free factor of det(zI - A). */
static int {name}_schur_stable(const double *a, int n)
{
    double b[{N}_NX + 1], c[{N}_NX + 1];
    int i, m;
    b[0] = 1.0;
    for (i = 1; i <= n; ++i) b[i] = a[i - 1];
    for (m = n; m >= 1; --m) {
        double k = b[m] / b[0];
        if (!(fabs(k) < 1.0)) return 0;
        for (i = 0; i < m; ++i) c[i] = b[i] - k * b[m - i];
        for (i = 0; i < m; ++i) b[i] = c[i] / c[0];
    }
    return 1;
}

"""


def c_source(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None,
             ranges: bool = True) -> str:
    """The C translation unit: CasADi-generated kernels plus the wrapper functions of ``<name>.h``.

    *precision* ``"single"`` makes every array, constant and operation ``float`` (no double arithmetic; the
    ``casadi_real`` of CasADi's code is ``float``); *form* ``"delta"`` (the default in single precision) computes
    ``x + ((A - I) x + B z)``, ``"direct"`` (the default in double) ``A x + B z``
    (:mod:`fdi_symbolic.codegen.precision`).  Where the model declares signal ranges (and *ranges*), ``<name>_step``
    skips a sample outside them as :meth:`~fdi_symbolic.monitor.ResidualMonitor.step` does (returns 1, r NaN, x
    unchanged), against the header's ``<NAME>_ZMIN``/``<NAME>_ZMAX`` (the ranges less z0).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    name : str
        Identifier for the C symbols (``<name>_step``) and files (a safe C and Python name).
    precision : {"double", "single"}
        The arithmetic of the code (default double).
    form : {"direct", "delta", "compensated"}, optional
        The realization computed (default: compensated in single, direct in double precision).
    ranges : bool
        Check each sample against the model's declared signal ranges (default True; without declared ranges, or
        False, only that it is finite).  The header must be generated with the same value.

    Returns
    -------
    str
        The text of ``<name>.c``.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "long servo_run(" in c_source(f, "servo")
    True
    """
    _check_filter(filt)
    name = safe_name(name)
    precision, form = _check_form(filt, precision, form)
    filt = filt if form == "direct" else delta_form(filt)
    step, coeffs = _casadi_functions(filt, name, delta=form == "delta", group=precision == "single")
    head = f"/* Residual filter '{name}' generated by fdi-symbolic from model '{filt.name}'. Do not edit. */\n"
    bounds = _declared_bounds(filt) if ranges else None
    return head + _c_kernels(step, coeffs, name, precision) + _c_wrapper(filt, name, precision, form, step, coeffs,
                                                                         bounds is not None)


def _c_kernels(step, coeffs, name: str, precision: str) -> str:
    """CasADi's C of the step kernel (and of the coefficient function), tidied, its kernels always inlined."""
    import casadi as ca

    R, _, _ = _c_real(precision)
    N = name.upper()
    cg = ca.CodeGenerator(f"{name}_casadi", {"with_header": False, "casadi_real": R,
                                              "casadi_int": "long long int", "with_mem": False})
    cg.add(step)
    if coeffs is not None:
        cg.add(coeffs)
    casadi_code = tidy_casadi(cg.dump(), precision, kernels=2 if coeffs is not None else 1, inline=f"{N}_INLINE_KERNEL")
    inline_kernel = (f"#if defined(__GNUC__) || defined(__clang__)\n#define {N}_INLINE_KERNEL static inline "
                     f"__attribute__((always_inline))\n#else\n#define {N}_INLINE_KERNEL static inline\n#endif\n")
    return inline_kernel + casadi_code


def _work_sizes(step, coeffs) -> tuple[int, int]:
    """(real, integer) work sizes of the CasADi kernels (the larger of the step's and the coefficients')."""
    sz_w = max(int(step.sz_w()), int(coeffs.sz_w()) if coeffs is not None else 0)
    sz_iw = max(int(step.sz_iw()), int(coeffs.sz_iw()) if coeffs is not None else 0)
    return sz_w, sz_iw


def _c_finite_test(filt: DiscreteResidualFilter) -> str:
    """The C expression that is NaN when a sample's z held NaN or inf (one test per sample, after the kernel)."""
    # x - x is 0 for finite x and NaN for NaN or +-inf.  A non-finite input reaches the new state through every
    # non-zero column of B, so testing the new state covers those inputs (and overflow); inputs that reach no state
    # are tested directly.
    Bnz = filt.symbolic[1] if filt.runtime_parameters else filt.B
    reach = [any(Bnz[i, j] != 0 for i in range(filt.nx)) for j in range(filt.nz)]
    terms = [f"(xn[{i}] - xn[{i}])" for i in range(filt.nx)] + [f"(z[{j}] - z[{j}])" for j in range(filt.nz) if not reach[j]]
    return " + ".join(terms) or "0.0"


def _c_coefficients_fn(filt: DiscreteResidualFilter, name: str, sz_w: int, sz_iw: int) -> str:
    """The C of a runtime-parameter filter's defaults, Schur test and ``<name>_coefficients`` (checked: finite
    parameters and coefficients, positive where declared, a stable filter)."""
    N = name.upper()
    defaults = ", ".join(_c_num(filt.params.get(n, float("nan"))) for n in filt.runtime_parameters)
    sign_checks = "".join(f"    if (!(pp[{k}] > 0.0)) return 3;   /* {filt.runtime_parameters[k]} is declared positive */\n"
                          for k in _positive_indices(filt))
    degrees = _coefficients(filt)[4]
    na = max(sum(degrees), 1)
    schur_fn = _C_SCHUR.replace("{name}", name).replace("{N}", N) if degrees else ""
    stab_checks, off = "", 0
    for deg in degrees:
        stab_checks += f"    if (!{name}_schur_stable(a + {off}, {deg})) return 4;\n"
        off += deg
    return f"""
static const double {name}_default_p[{N}_NP] = {{ {defaults} }};

{schur_fn}int {name}_coefficients(const double *p, double *c)
{{
    const casadi_real *arg[1];
    casadi_real *res[2];
    casadi_real a[{na} + 1];
    casadi_real w[{sz_w} + 1];
    long long int iw[{sz_iw} + 1];
    const double *pp = p ? p : {name}_default_p;
    int i;
    for (i = 0; i < {N}_NP; ++i) if (!isfinite(pp[i])) return 2;
{sign_checks}    arg[0] = pp;
    res[0] = c;
    res[1] = a;
    casadi_f1(arg, res, iw, w, 0);
    for (i = 0; i < {N}_NC; ++i) if (!isfinite(c[i])) return 2;
    for (i = 0; i < {sum(degrees)}; ++i) if (!isfinite(a[i])) return 2;
{stab_checks}    return 0;
}}
"""


def _c_calls(filt: DiscreteResidualFilter, name: str, runtime: bool, sz_w: int, sz_iw: int) -> dict[str, str]:
    """The pieces of the wrapper that differ between baked-in and runtime parameters: the core's coefficient
    argument, the coefficient function, the bodies of ``_step`` and ``_run`` and the core's call in the loop."""
    N = name.upper()
    if not runtime:
        return {"c_arg": "", "c_set": "", "c_param": "", "step_body": f"    (void)p;\n    return {name}_core(x, z, r);",
                "run_prep": "    (void)p;\n", "run_call": f"{name}_core(x, Zk, Rk)"}
    return {
        "c_arg": ", const double *c",
        "c_set": "\n    arg[2] = c;",
        "c_param": _c_coefficients_fn(filt, name, sz_w, sz_iw),
        "step_body": (f"    double c[{N}_NC + 1];\n    int e = {name}_coefficients(p, c);\n    if (e) {{\n        int i;\n"
                      f"        for (i = 0; i < {N}_NR; ++i) r[i] = (double)NAN;\n        return e;\n    }}\n"
                      f"    return {name}_core(x, z, c, r);"),
        "run_prep": (f"    double c[{N}_NC + 1];\n    if ({name}_coefficients(p, c)) {{\n"
                     f"        for (k = 0; k < n; ++k, Rk += {N}_NR) for (i = 0; i < {N}_NR; ++i) Rk[i] = (double)NAN;\n"
                     f"        return n < 0 ? 0 : n;\n    }}\n"),
        "run_call": f"{name}_core(x, Zk, c, Rk)",
    }


def _c_state_update(nx: int, N: str, R: str, form: str) -> str:
    """The C that stores the new state: a copy, or in the compensated form x + d with Kahan's carry (x[0..n) the
    states, x[n..2n) their carries)."""
    if form == "compensated":
        return (f"    for (i = 0; i < {nx}; ++i) {{\n        {R} y = xn[i] - x[{nx} + i];\n"
                f"        {R} s = x[i] + y;\n        x[{nx} + i] = (s - x[i]) - y;\n        x[i] = s;\n    }}")
    return f"    for (i = 0; i < {N}_NX; ++i) x[i] = xn[i];"


def _c_range_check(name: str, precision: str) -> tuple[str, str]:
    """(the arrays of the declared bounds, the core's test that skips a sample outside them) of ``<name>.c``."""
    R, _, _ = _c_real(precision)
    N = name.upper()
    nan = "NAN" if precision == "single" else "(double)NAN"
    arrays = (f"\n/* The declared ranges less z0 ({N}_ZMIN, {N}_ZMAX of {name}.h): a z outside them is skipped. */\n"
              f"static const {R} {name}_zmin[{N}_NZ] = {N}_ZMIN;\n"
              f"static const {R} {name}_zmax[{N}_NZ] = {N}_ZMAX;\n")
    test = (f"    for (i = 0; i < {N}_NZ; ++i) {{   /* outside its declared range, or NaN: the sample is skipped */\n"
            f"        if (!(z[i] >= {name}_zmin[i] && z[i] <= {name}_zmax[i])) {{\n"
            f"            for (i = 0; i < {N}_NR; ++i) r[i] = {nan};\n"
            f"            return 1;\n        }}\n    }}\n")
    return arrays, test


def _c_wrapper(filt: DiscreteResidualFilter, name: str, precision: str, form: str, step, coeffs,
               bounded: bool = False) -> str:
    """The wrapper functions of ``<name>.h`` around the kernels: reset, the inlined core, step and the batch loop
    (*bounded*: the core skips a sample outside the declared ranges)."""
    R, F, _ = _c_real(precision)
    N = name.upper()
    runtime = coeffs is not None
    sz_w, sz_iw = _work_sizes(step, coeffs)
    finite = _c_finite_test(filt)
    parts = _c_calls(filt, name, runtime, sz_w, sz_iw)
    c_arg, c_set, c_param = parts["c_arg"], parts["c_set"], parts["c_param"]
    step_body, run_prep, run_call = parts["step_body"], parts["run_prep"], parts["run_call"]
    run_i = "    int i;\n" if runtime else ""
    n_args = 3 if runtime else 2
    update = _c_state_update(filt.nx, N, R, form)
    arrays, range_test = _c_range_check(name, precision) if bounded else ("", "")
    return f"""
/* ------------------------------------------------------------------------------------------------ */
/* fdi-symbolic wrapper: see {name}.h. C99, no heap allocation, no mutable globals.                   */
#include "{name}.h"

/* The guard against NaN and inf samples needs IEEE arithmetic: -ffast-math (or -ffinite-math-only) lets the
   compiler assume every value finite and remove it, and every residual after a bad sample would be NaN. */
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)
#error "{name}.c: compile it without -ffast-math / -ffinite-math-only: its NaN/inf guard needs IEEE arithmetic"
#endif

/* Inline the CasADi kernel into the loops (its pointer checks then fold away). */
#if defined(__GNUC__) || defined(__clang__)
#define {N}_INLINE static inline __attribute__((always_inline))
#else
#define {N}_INLINE static inline
#endif
{arrays}{c_param}
void {name}_reset({R} *x)
{{
    int i;
    for (i = 0; i < {N}_NX; ++i) x[i] = 0.0{F};
}}

{N}_INLINE int {name}_core({R} *x, const {R} *z{c_arg}, {R} *r)
{{
    const casadi_real *arg[{n_args}];
    casadi_real *res[2];
    casadi_real xn[{N}_NX + 1];
    casadi_real w[{sz_w} + 1];
    long long int iw[{sz_iw} + 1];
    int i;
#if defined(__GNUC__) || defined(__clang__)
    if (x == 0 || z == 0 || r == 0) __builtin_unreachable();   /* lets the kernel's null checks fold */
#endif
    {R} t;
{range_test}    arg[0] = x;
    arg[1] = z;{c_set}
    res[0] = xn;
    res[1] = r;
    casadi_f0(arg, res, iw, w, 0);
    t = {finite};   /* NaN when z held NaN or inf (see codegen.py) */
    if (t != t) {{
        for (i = 0; i < {N}_NR; ++i) r[i] = {"NAN" if precision == "single" else "(double)NAN"};
        return 1;
    }}
{update}
    return 0;
}}

int {name}_step({R} *x, const {R} *z, const {R} *p, {R} *r)
{{
{step_body}
}}

long {name}_run({R} *x, const {R} *Z, long n, const {R} *p, {R} *R)
{{
    long k, bad = 0;
    const {R} *Zk = Z;
    {R} *Rk = R;
{run_i}{run_prep}    for (k = 0; k < n; ++k, Zk += {N}_NZ, Rk += {N}_NR) bad += {run_call} != 0;
    return bad;
}}
"""


def _c_params_struct(filt: DiscreteResidualFilter, names: list[str], precision: str) -> tuple[str, str, str]:
    """(fields of ``<name>_params``, its default initializer, the ``<math.h>`` include where a default is NaN)."""
    R, F, _ = _c_real(precision)
    ident = _identifiers(names, ("unused",))
    fields = "\n".join(f"    {R} {ident[k]};" + (f"   /* {k} */" if ident[k] != k else "") for k in names) \
        or f"    {R} unused;"
    values = [filt.params.get(k, float("nan")) for k in names]
    init = ", ".join(_c_num(v, precision) for v in values) or f"0.0{F}"
    math_h = "#include <math.h>   /* NAN: runtime parameters without a default value */\n\n" \
        if any(v != v for v in values) else ""
    return fields, init, math_h


def _c_parameter_docs(filt: DiscreteResidualFilter, name: str, names: list[str],
                      runtime: bool) -> tuple[int, int, str, str, str]:
    """(NC, NP, the header's lines on the parameters, the declaration of ``<name>_coefficients`` or "", what the
    parameter struct's values are)."""
    N = name.upper()
    if not runtime:
        return 0, 0, f" * The parameters are baked into the code ({N}_NP = 0): pass p = NULL.", "", \
            "the values baked into the code"
    pdoc = (f" * Runtime parameters p = [{', '.join(names)}] ({N}_NP values, the fields of {name}_params in order):\n"
            f" * pass p (an array, or a {name}_params cast to const double *), or NULL for the defaults.\n"
            f" * {name}_run evaluates the coefficients once per call, {name}_step on every call.")
    extra = (f"\n/* The {N}_NC non-zero coefficients of [A B; C D] for parameters p (NULL: defaults).\n"
             f" * Returns 0; 2 when a parameter or a coefficient is not finite; 3 when a parameter declared\n"
             f" * positive in the model is not; 4 when the filter would be unstable for these parameters\n"
             f" * (Schur-Cohn-Jury test of det(zI - A)). {name}_step returns the same code and {name}_run\n"
             f" * returns n (r set to NaN) when the coefficients are refused. */\n"
             f"int {name}_coefficients(const double *p, double *c);\n")
    return len(filt.coefficient_entries()), len(names), pdoc, extra, "defaults of the runtime parameters"


def _c_law(form: str) -> str:
    """The filter's law in the header's comment, for a form."""
    if form == "compensated":
        return ("x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form; the addition carries its rounding error, Kahan),\n"
                " * r[k] = C x[k] + D z[k]")
    if form == "delta":
        return "x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form),  r[k] = C x[k] + D z[k]"
    return "x[k+1] = A x[k] + B z[k],  r[k] = C x[k] + D z[k]"


def _comment_block(text: str) -> str:
    """*text* as a C comment of lines within 116 characters."""
    import textwrap

    return "\n".join(textwrap.wrap(text, 113, initial_indent="/* ", subsequent_indent=" * ")) + " */"


def c_header(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None,
             accuracy: str = "", ranges: bool = True) -> str:
    """The hand-readable header ``<name>.h`` (*accuracy*: lines on the rounding error, written into its comment;
    with declared signal ranges and *ranges*, their bounds ``<NAME>_ZMIN``, ``<NAME>_ZMAX``).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    name : str
        Identifier for the C symbols (``<name>_step``) and files (a safe C and Python name).
    precision : {"double", "single"}
        The arithmetic of the code (default double).
    form : {"direct", "delta", "compensated"}, optional
        The realization computed (default: compensated in single, direct in double precision).
    accuracy : str
        Lines on the rounding error written into the header's comment (default none).
    ranges : bool
        The bounds of the model's declared signal ranges, which ``<name>_step`` checks (default True; as for
        :func:`c_source`).

    Returns
    -------
    str
        The text of ``<name>.h``.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "#define SERVO_NX 2" in c_header(f, "servo")
    True
    """
    _check_filter(filt)
    name = safe_name(name)
    precision, form = _check_form(filt, precision, form)
    R, F, _ = _c_real(precision)
    N = name.upper()
    runtime = bool(filt.runtime_parameters)
    names = list(filt.runtime_parameters) if runtime else list(filt.params)
    fields, init, math_h = _c_params_struct(filt, names, precision)
    zdoc = ", ".join(filt.inputs)
    rdoc = ", ".join(filt.residuals)
    nc, np_, pdoc, extra, what = _c_parameter_docs(filt, name, names, runtime)
    law = _c_law(form)
    prec = ("single precision (IEEE binary32 float): every array, constant and operation is float"
            if precision == "single" else "double precision")
    acc = "".join(f" * {line}\n" if line else " *\n" for line in accuracy.splitlines())
    nx_doc = (f"{2 * filt.nx}   /* filter states, then their carries */" if form == "compensated"
              else f"{filt.nx}   /* filter states */")
    z0, z0_doc = operating_point(filt)
    z0_init = ", ".join(_c_num(v, precision) for v in z0)
    bounds = _declared_bounds(filt) if ranges else None
    step_doc = (f"/* One sample: updates x ({N}_NX) in place and writes r ({N}_NR) from z ({N}_NZ).\n"
                " * Returns 0; returns 1 (r set to NaN, x unchanged) when z holds NaN or inf (IEEE arithmetic: the .c "
                "refuses to\n * compile under -ffast-math or -ffinite-math-only, which would remove that test). */")
    run_doc = (f"/* n samples: Z is n x {N}_NZ and R is n x {N}_NR, row-major. Returns the number of non-finite samples\n"
               " * (a long, as n: it cannot overflow). */")
    zlim = ""
    if bounds is not None:
        zlim = (f"#define {N}_ZMIN {{ {', '.join(_c_num(v, precision) for v in bounds[0])} }}   /* the declared "
                f"[signals] ranges less z0: lower */\n#define {N}_ZMAX {{ {', '.join(_c_num(v, precision) for v in bounds[1])} }}"
                f"   /* and upper bounds; step() skips a z outside them */\n")
        step_doc = _comment_block(
            f"One sample: updates x ({N}_NX) in place and writes r ({N}_NR) from z ({N}_NZ).  Returns 0; returns 1 (r "
            f"set to NaN, x unchanged: the sample skipped, as ResidualMonitor.step skips it, valid False) when z holds "
            f"NaN or inf or a value outside [{N}_ZMIN, {N}_ZMAX], the model's declared [signals] ranges less z0 (IEEE "
            "arithmetic: the .c refuses to compile under -ffast-math or -ffinite-math-only, which would remove that "
            "test).")
        run_doc = _comment_block(f"n samples: Z is n x {N}_NZ and R is n x {N}_NR, row-major. Returns the number of "
                                 "skipped samples (non-finite or out of range; a long, as n: it cannot overflow).")
    return f"""/* Residual filter '{name}' generated by fdi-symbolic. Do not edit.
 *
 * {law}
 * Ts = {_num(filt.Ts)} s ({filt.method}), {prec}
 * z = [{zdoc}]   (measured outputs, then inputs, in the model's units)
 * {z0_doc}
 * r = [{rdoc}]
 * {pole_rule(filt)}
 *
 * Usage:  {name}_real x[{N}_NX]; {name}_reset(x);  every sample: {name}_step(x, z, p, r);
{pdoc}
{acc} */
#ifndef {N}_H
#define {N}_H

{math_h}#ifdef __cplusplus
extern "C" {{
#endif

#define {N}_NX {nx_doc}
#define {N}_NZ {filt.nz}   /* inputs z = [y; u] per sample */
#define {N}_NR {filt.nr}   /* residuals per sample */
#define {N}_NP {np_}   /* runtime parameters (0: baked in) */
#define {N}_NC {nc}   /* coefficients computed from the parameters (0: baked in) */
#define {N}_TS {_c_num(filt.Ts, precision)}
#define {N}_SINGLE {int(precision == "single")}   /* 1: float arithmetic, 0: double */
#define {N}_Z0 {{ {z0_init} }}   /* the operating point: step() takes z - z0 */
{zlim}typedef {R} {name}_real;

/* Parameter values: {what}. */
typedef struct {{
{fields}
}} {name}_params;
#define {N}_PARAMS_DEFAULT {{ {init} }}

/* Set the state to zero (call before the first sample). */
void {name}_reset({R} *x);

{step_doc}
int {name}_step({R} *x, const {R} *z, const {R} *p, {R} *r);

{run_doc}
long {name}_run({R} *x, const {R} *Z, long n, const {R} *p, {R} *R);
{extra}
#ifdef __cplusplus
}}
#endif

#endif /* {N}_H */
"""
