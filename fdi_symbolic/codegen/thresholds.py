"""Emitters of the robust thresholds ``J = noise + model-error bound`` beside a filter: the validated constants of
a noise threshold and a model-error bound or envelope, and their C and Python code.  A sample the filter's step
skips (a z not finite or, where the model declares ranges, outside them) changes nothing and gives the last J, as
:meth:`~fdi_symbolic.monitor.ResidualMonitor.step` leaves the bound's state alone on it.

Owns: generated threshold code.  May import: :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.realize` and
:mod:`fdi_symbolic.codegen.names`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import CodegenError
from ..realize import DiscreteResidualFilter
from .names import _c_num, _c_real

__all__ = []


def _threshold_spec(filt: DiscreteResidualFilter, thresholds: Any, envelope: Any) -> dict | None:
    """Validated constants of the robust thresholds J = noise + offset + sum_j c_ij s_ij (or None)."""
    if thresholds is None:
        if envelope is not None:
            raise CodegenError("an envelope needs the noise thresholds it is added to: pass thresholds=")
        return None
    th = np.asarray(thresholds, dtype=float).reshape(-1)
    if th.size != filt.nr or not np.all(np.isfinite(th)) or np.any(th <= 0):
        raise CodegenError(f"thresholds must be {filt.nr} positive finite numbers, got {th.tolist()}")
    ny = len(filt.design.model.outputs) if filt.design is not None else filt.nz
    nu = filt.nz - ny
    if getattr(envelope, "uses_outputs", False):
        _check_bound_signals(filt, envelope)
        mats = {k: np.asarray(getattr(envelope, k), float) for k in ("A", "B", "C", "D", "weights", "offset")}
        if not all(np.all(np.isfinite(v)) for v in mats.values()):
            raise CodegenError("the model-error bound holds non-finite coefficients")
        return {"kind": "bound", "noise": th, "ny": ny, "nu": nu, "assumption": _assumption(envelope), **mats}
    if envelope is None:
        c, rho, order, offset = np.zeros((filt.nr, nu)), np.zeros((filt.nr, nu)), np.ones((filt.nr, nu), int), \
            np.zeros(filt.nr)
    else:
        if not all(hasattr(envelope, a) for a in ("coef", "rho", "order", "offset")):
            raise CodegenError(f"envelope must be a ModelErrorEnvelope or ModelErrorBound, got {type(envelope).__name__}")
        c, rho, order, offset = (np.asarray(envelope.coef, float), np.asarray(envelope.rho, float),
                                 np.asarray(envelope.order, int), np.asarray(envelope.offset, float))
        if c.shape != (filt.nr, nu):
            raise CodegenError(f"the envelope bounds {c.shape[0]} residuals of {c.shape[1]} inputs; the filter has "
                               f"{filt.nr} residuals and {nu} inputs")
        if abs(float(envelope.Ts) - filt.Ts) > 1e-12 * filt.Ts:
            raise CodegenError(f"the envelope was computed for Ts = {envelope.Ts:g} s, the filter has {filt.Ts:g} s")
    return {"kind": "envelope", "noise": th, "offset": offset, "c": c, "rho": rho, "order": order, "ny": ny, "nu": nu,
            "assumption": _assumption(envelope)}


def _c_valid(spec: dict, name: str, z: str = "z", j: str = "j") -> str:
    """The C condition that the value ``z[j]`` is one the filter's step takes: in its declared range
    (``spec["bounds"]``, the arrays ``<name>_zmin``/``<name>_zmax``), else finite."""
    v = f"{z}[{j}]"
    if spec.get("bounds") is None:
        return f"isfinite({v})"
    return f"({v} >= {name}_zmin[{j}] && {v} <= {name}_zmax[{j}])"


def _py_invalid(spec: dict, zz: str = "zz") -> str:
    """The Python condition that the sample *zz* is one ResidualFilter.step skips (not finite, or outside
    [ZMIN, ZMAX] where the model declares ranges)."""
    if spec.get("bounds") is None:
        return f"not all(isfinite(float(v)) for v in {zz})"
    return f"not all(lo <= v <= hi for v, lo, hi in zip({zz}, ZMIN, ZMAX))"


def _skip_doc(spec: dict, N: str = "") -> str:
    """What a skipped sample is, for the generated docstrings (and with *N*, the C name's prefix, its comments)."""
    if spec.get("bounds") is None:
        return "not finite"
    return f"not finite or outside [{N}_ZMIN, {N}_ZMAX]" if N else "not finite or outside [ZMIN, ZMAX]"


def _check_bound_signals(filt: DiscreteResidualFilter, bound: Any) -> None:
    """A model-error bound of *filt*'s signals, residuals and sample time, else a CodegenError naming the mismatch."""
    if tuple(bound.inputs) != tuple(filt.inputs) or len(bound.residuals) != filt.nr:
        raise CodegenError(f"the model-error bound is for signals {list(bound.inputs)} and "
                           f"{len(bound.residuals)} residuals; the filter has {list(filt.inputs)} and {filt.nr}")
    if abs(float(bound.Ts) - filt.Ts) > 1e-12 * filt.Ts:
        raise CodegenError(f"the model-error bound was computed for Ts = {bound.Ts:g} s, the filter has "
                           f"{filt.Ts:g} s")


def _assumption(envelope: Any) -> str:
    """The plant as sampled that the bound covers (its ``assumption``), or "" without one."""
    text = getattr(envelope, "assumption", "") if envelope is not None else ""
    return text if isinstance(text, str) else ""


def _comment_lines(spec: dict, lead: str) -> str:
    """The bound's assumption as comment lines starting with *lead* (``" * "`` in C, ``"# "`` in Python), or ""."""
    import textwrap

    text = spec.get("assumption", "").replace("*/", "* /")
    if not text:
        return ""
    return "\n".join(textwrap.wrap("Plant as sampled: " + text, 110, initial_indent=lead, subsequent_indent=lead)) + "\n"


def _c_bound(spec: dict, name: str, precision: str = "double") -> tuple[str, str]:
    """(C definitions, header declarations) of the thresholds from a ModelErrorBound (filters of z, then |.|); in
    single precision in float and in delta form (s + ((A - I) s + B z)), as the residual filter."""
    N = name.upper()
    R, F, M = _c_real(precision)
    single = precision == "single"
    A, B, C, D, Wt = spec["A"], spec["B"], spec["C"], spec["D"], spec["weights"]
    nx, nz = B.shape
    m, nr = C.shape[0], Wt.shape[0]
    ns = max(nx, 1)
    Ak = A - np.eye(nx) if single else A

    def arr(v):
        vals = np.ravel(v)
        return ", ".join(_c_num(x, precision) for x in vals) if vals.size else f"0.0{F}"
    start = "s[i]" if single else f"0.0{F}"
    law = "s+ = s + ((A - I) s + B z) (delta form)" if single else "s+ = A s + B z"
    c_text = f"""
/* Robust thresholds (fdi_symbolic.modelerror.ModelErrorBound): J = noise + offset + W |phi|, with phi = C s + D z
 * and {law}: fixed filters of the measured z whose weighted magnitudes bound the fault-free residual of
 * every plant in the declared parameter box.  A residual is at 1 above J, undecided between noise and J.
{_comment_lines(spec, " * ")} */
static const {R} {name}_th_noise[{nr}] = {{ {arr(spec["noise"])} }};
static const {R} {name}_th_offset[{nr}] = {{ {arr(spec["offset"])} }};
static const {R} {name}_th_A[{max(nx * nx, 1)}] = {{ {arr(Ak)} }};
static const {R} {name}_th_B[{max(nx * nz, 1)}] = {{ {arr(B)} }};
static const {R} {name}_th_C[{max(m * nx, 1)}] = {{ {arr(C)} }};
static const {R} {name}_th_D[{max(m * nz, 1)}] = {{ {arr(D)} }};
static const {R} {name}_th_W[{max(nr * m, 1)}] = {{ {arr(Wt)} }};

void {name}_thresholds_reset({R} *s)
{{
    int i;
    for (i = 0; i < {N}_NS; ++i) s[i] = 0.0{F};
}}

void {name}_thresholds({R} *s, const {R} *z, {R} *J)
{{
    {R} xn[{ns}];
    int i, j, t;
    /* a z that {name}_step skips changes nothing: s and J as they were */
    for (j = 0; j < {nz}; ++j) if (!{_c_valid(spec, name)}) return;
    for (i = 0; i < {nr}; ++i) J[i] = {name}_th_noise[i] + {name}_th_offset[i];
    for (t = 0; t < {m}; ++t) {{
        {R} phi = 0.0{F};
        for (j = 0; j < {nx}; ++j) phi += {name}_th_C[t * {nx} + j] * s[j];
        for (j = 0; j < {nz}; ++j) phi += {name}_th_D[t * {nz} + j] * z[j];
        phi = fabs{M}(phi);
        for (i = 0; i < {nr}; ++i) J[i] += {name}_th_W[i * {m} + t] * phi;
    }}
    for (i = 0; i < {nx}; ++i) {{
        {R} acc = 0.0{F};
        for (j = 0; j < {nx}; ++j) acc += {name}_th_A[i * {nx} + j] * s[j];
        for (j = 0; j < {nz}; ++j) acc += {name}_th_B[i * {nz} + j] * z[j];
        xn[i] = {start} + acc;
    }}
    for (i = 0; i < {nx}; ++i) s[i] = xn[i];
}}
""".replace("xn[i] = 0.0 + acc;", "xn[i] = acc;")
    h_text = f"""
/* Robust thresholds for every residual, sample by sample, from z (same z as {name}_step):
 * J ({N}_NR values) = noise threshold + model-error bound.  s holds {N}_NS values of state.  A z that
 * {name}_step skips ({_skip_doc(spec, N)}) changes nothing: s and J as they were. */
#define {N}_NS {ns}
void {name}_thresholds_reset({R} *s);
void {name}_thresholds({R} *s, const {R} *z, {R} *J);
"""
    return c_text, h_text


def _py_consts(single: bool) -> tuple[str, str]:
    """(how a list of constants is written, the zero) in the Python thresholds of a precision."""
    return ("[F(v) for v in {}]", "F(0.0)") if single else ("{}", "0.0")


def _py_bound(spec: dict, precision: str = "double") -> str:
    single = precision == "single"
    A, B, C, D, Wt = spec["A"], spec["B"], spec["C"], spec["D"], spec["weights"]
    nx, nz = B.shape
    m, nr = C.shape[0], Wt.shape[0]
    wrap, zero = _py_consts(single)
    Ak = A - np.eye(nx) if single else A

    def lists(M):
        return "[" + ", ".join(wrap.format([float(v) for v in row]) for row in M) + "]"

    def vec(v):
        return wrap.format([float(x) for x in v])
    start = "self.s[i]" if single else None
    conv = "F(v)" if single else "float(v)"
    return f'''


TH_NOISE = {vec(spec["noise"])}
TH_OFFSET = {vec(spec["offset"])}
TH_A = {lists(Ak)}
TH_B = {lists(B)}
TH_C = {lists(C)}
TH_D = {lists(D)}
TH_W = {lists(Wt)}


{_comment_lines(spec, "# ")}class Thresholds:
    """Robust thresholds J (noise + model-error bound) per sample, from z (as ResidualFilter.step)."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Zero the bound's filter state."""
        self.s = [{zero}] * {nx}
        self.J = [TH_NOISE[i] + TH_OFFSET[i] for i in range({nr})]

    def step(self, z):
        """J for one sample z (NZ values); a z that ResidualFilter.step skips
        ({_skip_doc(spec)}) changes nothing and gives the last J."""
        zz = [{conv} for v in z]
        if {_py_invalid(spec)}:
            return list(self.J)
        out = [TH_NOISE[i] + TH_OFFSET[i] for i in range({nr})]
        for t in range({m}):
            phi = {zero}
            for c, x in zip(TH_C[t], self.s):
                phi += c * x
            for d, v in zip(TH_D[t], zz):
                phi += d * v
            phi = abs(phi)
            for i in range({nr}):
                out[i] += TH_W[i][t] * phi
        new = []
        for i in range({nx}):
            acc = {zero}
            for a, x in zip(TH_A[i], self.s):
                acc += a * x
            for b, v in zip(TH_B[i], zz):
                acc += b * v
            new.append({start + " + acc" if start else "acc"})
        self.s = new
        self.J = out
        return list(out)

    def run(self, Z):
        """J for a whole record (N x NZ)."""
        rows = Z.tolist() if hasattr(Z, "tolist") else Z
        return [self.step(z) for z in rows]
'''


def _c_thresholds(spec: dict, name: str, precision: str = "double") -> tuple[str, str]:
    """(C definitions, header declarations) of <name>_thresholds_reset / <name>_thresholds."""
    if spec["kind"] == "bound":
        return _c_bound(spec, name, precision)
    N = name.upper()
    R, F, M = _c_real(precision)
    single = precision == "single"
    nr, nu = spec["c"].shape

    def arr(v):
        return ", ".join(_c_num(x, precision) for x in np.ravel(v))
    if single:      # delta form: s + ((rho - 1) s + a), rho - 1 stored
        rec1 = f"s[2 * k] = s[2 * k] + ({name}_th_rho[k] * s[2 * k] + a);"
        rec2 = f"s[2 * k + 1] = s[2 * k + 1] + ({name}_th_rho[k] * s[2 * k + 1] + s[2 * k]);"
        rho, what = spec["rho"] - 1.0, "rho_ij - 1 (delta form)"
    else:
        rec1 = f"s[2 * k] = {name}_th_rho[k] * s[2 * k] + a;"
        rec2 = f"s[2 * k + 1] = {name}_th_rho[k] * s[2 * k + 1] + s[2 * k];"
        rho, what = spec["rho"], "rho_ij"
    c_text = f"""
/* Robust thresholds (fdi_symbolic.thresholds): J = noise + offset + sum_j c_ij s_ij, s_ij = |u_j| through
 * 1 / (1 - rho_ij z^-1)^order_ij ({name}_th_rho holds {what}).  A residual is at 1 above J, undecided between
 * noise and J.
{_comment_lines(spec, " * ")} */
static const {R} {name}_th_noise[{nr}] = {{ {arr(spec["noise"])} }};
static const {R} {name}_th_offset[{nr}] = {{ {arr(spec["offset"])} }};
static const {R} {name}_th_c[{nr * nu}] = {{ {arr(spec["c"])} }};
static const {R} {name}_th_rho[{nr * nu}] = {{ {arr(rho)} }};
static const int {name}_th_order[{nr * nu}] = {{ {", ".join(str(int(x)) for x in np.ravel(spec["order"]))} }};

void {name}_thresholds_reset({R} *s)
{{
    int i;
    for (i = 0; i < {N}_NS; ++i) s[i] = 0.0{F};
}}

void {name}_thresholds({R} *s, const {R} *z, {R} *J)
{{
    int i, j;
    /* a z that {name}_step skips changes nothing: s and J as they were */
    for (j = 0; j < {N}_NZ; ++j) if (!{_c_valid(spec, name)}) return;
    for (i = 0; i < {N}_NR; ++i) {{
        {R} acc = {name}_th_noise[i] + {name}_th_offset[i];
        for (j = 0; j < {nu}; ++j) {{
            int k = i * {nu} + j;
            {R} a = fabs{M}(z[{spec["ny"]} + j]);
            {rec1}
            {rec2}
            acc += {name}_th_c[k] * ({name}_th_order[k] == 2 ? s[2 * k + 1] : s[2 * k]);
        }}
        J[i] = acc;
    }}
}}
"""
    h_text = f"""
/* Robust thresholds for every residual, sample by sample, from the inputs in z (same z as {name}_step):
 * J ({N}_NR values) = noise threshold + model-error bound.  s holds {N}_NS values of state.  A z that
 * {name}_step skips ({_skip_doc(spec, N)}) changes nothing: s and J as they were. */
#define {N}_NS {2 * nr * nu}
void {name}_thresholds_reset({R} *s);
void {name}_thresholds({R} *s, const {R} *z, {R} *J);
"""
    return c_text, h_text


def _py_thresholds(spec: dict, precision: str = "double") -> str:
    if spec["kind"] == "bound":
        return _py_bound(spec, precision)
    single = precision == "single"
    nr, nu = spec["c"].shape
    wrap, zero = _py_consts(single)
    rho = spec["rho"] - 1.0 if single else spec["rho"]

    def lists(M):
        return "[" + ", ".join(wrap.format([float(v) for v in row]) for row in M) + "]"
    if single:
        rec1 = "self.s1[i][j] = self.s1[i][j] + (rho * self.s1[i][j] + a)"
        rec2 = "self.s2[i][j] = self.s2[i][j] + (rho * self.s2[i][j] + self.s1[i][j])"
    else:
        rec1 = "self.s1[i][j] = rho * self.s1[i][j] + a"
        rec2 = "self.s2[i][j] = rho * self.s2[i][j] + self.s1[i][j]"
    conv = "F(v)" if single else "float(v)"
    return f'''


TH_NOISE = {wrap.format([float(v) for v in spec["noise"]])}
TH_OFFSET = {wrap.format([float(v) for v in spec["offset"]])}
TH_C = {lists(spec["c"])}
TH_RHO = {lists(rho)}{"  # rho - 1 (delta form)" if single else ""}
TH_ORDER = {[[int(v) for v in row] for row in spec["order"]]!r}
TH_NY = {spec["ny"]}


{_comment_lines(spec, "# ")}class Thresholds:
    """Robust thresholds J (noise + model-error bound) per sample, from the inputs of z (as ResidualFilter.step)."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Zero the envelope state."""
        self.s1 = [[{zero}] * {nu} for _ in range({nr})]
        self.s2 = [[{zero}] * {nu} for _ in range({nr})]
        self.J = [TH_NOISE[i] + TH_OFFSET[i] for i in range({nr})]

    def step(self, z):
        """J for one sample z (NZ values); a z that ResidualFilter.step skips
        ({_skip_doc(spec)}) changes nothing and gives the last J."""
        zz = [{conv} for v in z]
        if {_py_invalid(spec)}:
            return list(self.J)
        out = []
        for i in range({nr}):
            acc = TH_NOISE[i] + TH_OFFSET[i]
            for j in range({nu}):
                a = abs(zz[TH_NY + j])
                rho = TH_RHO[i][j]
                {rec1}
                {rec2}
                acc += TH_C[i][j] * (self.s2[i][j] if TH_ORDER[i][j] == 2 else self.s1[i][j])
            out.append(acc)
        self.J = out
        return list(out)

    def run(self, Z):
        """J for a whole record (N x NZ)."""
        rows = Z.tolist() if hasattr(Z, "tolist") else Z
        return [self.step(z) for z in rows]
'''
