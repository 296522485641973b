"""Emitters of the sequential (CUSUM) statistics and decisions beside a filter: the validated constants of a
:class:`~fdi_symbolic.sequential.CusumTest` (each residual's whitening predictor, drift, threshold and cap) and of
its dead zone, a :class:`~fdi_symbolic.sequential.WhitenedBound` of a model-error bound, and their C and Python
code (C ``<name>_cusum_reset`` / ``<name>_cusum``, Python class ``Cusum``).

The generated step is the online reference of :mod:`fdi_symbolic.sequential` (``_CusumState`` and
``_WhitenedBoundState``, as :meth:`fdi_symbolic.monitor.ResidualMonitor.step` drives them) in the same order of
operations: the bound's filter ``s+ = A s + B z``, ``phi = C s + D z``; every term of residual ``i`` through
residual ``i``'s whitening filter, ``J_w,i = offset_i + sum_j w_ij |F_i phi_j| / sqrt(S_i)``; the residual through
it, ``e = r - c x``, ``x+ = Aw x + K r``, ``w = e / sqrt(S)``; ``p = min(max(0, p + w - J_w - k), cap)``,
``m = min(max(0, m - w - J_w - k), cap)``, ``g = max(p, m) / h``, fired where ``g >= 1``.  A sample whose ``z``
holds NaN or inf, or (where the model declares signal ranges) a value outside them, changes nothing (the monitor
skips it); a non-finite ``r_i`` leaves residual ``i``'s whitening state and statistics as they are.  In single
precision every filter is computed in delta form (``x + ((A - I) x + B u)``), as the residual filter and the
thresholds are.

Owns: generated sequential-test code.  May import: :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.realize`,
:mod:`fdi_symbolic.sequential` and the codegen modules ``names`` and ``thresholds``.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> from fdi_symbolic.sequential import CusumTest
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> spec = _cusum_spec(f, CusumTest(f, {"y1": 0.5, "y2": 0.5}, hours=10.0), None)
>>> "void servo_cusum(double *q" in _c_cusum(spec, "servo")[1]
True
"""

from __future__ import annotations

import textwrap
from typing import Any

import numpy as np

from ..errors import CodegenError
from ..realize import DiscreteResidualFilter
from ..sequential import CAP, CusumTest, WhitenedBound
from .names import _c_num, _c_real, _num
from .thresholds import _assumption, _c_valid, _check_bound_signals, _py_invalid, _skip_doc

__all__ = []


def _cusum_spec(filt: DiscreteResidualFilter, test: Any, envelope: Any) -> dict:
    """Validated constants of the sequential test *test* of *filt*, with the dead zone of the model-error bound
    *envelope* (a :class:`~fdi_symbolic.modelerror.ModelErrorBound` of the same filter, or None)."""
    if not isinstance(test, CusumTest):
        raise CodegenError(f"sequential must be a CusumTest of this filter, got {type(test).__name__}")
    if getattr(test, "nuisance", None) is not None:
        raise CodegenError(f"the generated code holds the CUSUM alone; this test has nuisance GLR windows of up to "
                           f"{test.nuisance} samples beside it: generate the test without nuisance=")
    if getattr(test, "window", None) is not None:
        raise CodegenError(f"the generated code holds the CUSUM alone; this test has a GLR window of {test.window} "
                           "samples beside it: generate the test without window=")
    if test.nr != filt.nr or abs(float(test.Ts) - filt.Ts) > 1e-12 * filt.Ts:
        raise CodegenError(f"the sequential test is for {test.nr} residuals at Ts = {test.Ts:g} s; the filter has "
                           f"{filt.nr} at {filt.Ts:g} s")
    if tuple(test.filter.inputs) != tuple(filt.inputs):
        raise CodegenError(f"the sequential test is for a filter of {list(test.filter.inputs)}; this filter takes "
                           f"{list(filt.inputs)}")
    wb = None
    if envelope is not None:
        if not getattr(envelope, "uses_outputs", False) or getattr(envelope, "scheduled", False):
            raise CodegenError(f"a sequential test takes a ModelErrorBound or none as envelope (its dead zone), got "
                               f"{type(envelope).__name__}")
        _check_bound_signals(filt, envelope)
        A, B, C, D, W = (np.asarray(getattr(envelope, k), float) for k in ("A", "B", "C", "D", "weights"))
        nb = A.shape[0]
        if B.shape != (nb, filt.nz) or C.shape[1:] != (nb,) or D.shape != (C.shape[0], filt.nz) \
                or W.shape != (filt.nr, C.shape[0]):
            raise CodegenError(f"the model-error bound's matrices A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape}, "
                               f"weights {W.shape} do not fit {filt.nz} signals and {filt.nr} residuals")
        wb = WhitenedBound(test, envelope)
    whiten = [tuple(np.asarray(v, float) for v in w) for w in test._w]
    spec = {"nr": filt.nr, "nz": filt.nz, "residuals": list(filt.residuals), "hours": float(test.hours),
            "change": np.asarray(test.change, float), "k": np.asarray(test.k, float),
            "h": np.asarray(test.h, float), "cap": CAP * np.asarray(test.h, float),
            "sd": np.sqrt(np.asarray(test.S, float)), "whiten": whiten, "bound": None}
    if wb is not None:
        spec["bound"] = {"A": A, "B": B, "C": C, "D": D, "weights": W, "terms": [list(map(int, t)) for t in wb.terms],
                         "offset": np.asarray(wb.offset, float), "assumption": _assumption(envelope)}
    vals = [spec["k"], spec["h"], spec["sd"], *(v for w in whiten for v in w)]
    if spec["bound"] is not None:
        vals += [A, B, C, D, W, spec["bound"]["offset"]]
    if not all(np.all(np.isfinite(v)) for v in vals) or not np.all(spec["sd"] > 0):
        raise CodegenError("the sequential test or its dead zone holds non-finite coefficients")
    return spec


def _comment(spec: dict, lead: str) -> str:
    """The header comment's lines (each starting with *lead*): the stated rate, the change per residual, the bound's
    assumption."""
    rows = [f"Two-sided CUSUM per residual (fdi_symbolic.sequential.CusumTest): stated mean time between false "
            f"alarms {_num(spec['hours'])} h per residual; each residual is set for a step of its mean of at least "
            + ", ".join(f"{r} {c:.6g}" for r, c in zip(spec["residuals"], spec["change"]))
            + " (residual units), drift k = " + ", ".join(f"{v:.6g}" for v in spec["k"])
            + " and threshold h = " + ", ".join(f"{v:.6g}" for v in spec["h"])
            + f" (whitened standard deviations), statistics capped at {CAP:g} h."]
    b = spec["bound"]
    if b is None:
        rows.append("No dead zone: the false-alarm rate holds for the plant the filter was designed for.")
    else:
        rows.append("Dead zone: the model-error bound (fdi_symbolic.modelerror.ModelErrorBound) through each "
                    "residual's whitening filter (fdi_symbolic.sequential.WhitenedBound): the stated rate holds for "
                    "every plant in the declared parameter box.")
        if b["assumption"]:
            rows.append("Plant as sampled: " + b["assumption"])
    text = "\n".join("\n".join(textwrap.wrap(r.replace("*/", "* /"), 110, initial_indent=lead,
                                             subsequent_indent=lead)) for r in rows)
    return text + "\n"


def _layout(spec: dict) -> dict:
    """Offsets of the state vector q: the bound's state, the whitening states of the residuals, those of every
    bound term, then p and m; and the per-residual offsets into the flat constant arrays."""
    n = [w[0].shape[0] for w in spec["whiten"]]
    b = spec["bound"]
    nb = 0 if b is None else b["A"].shape[0]
    terms = [[] for _ in n] if b is None else b["terms"]
    out = {"n": n, "nb": nb, "terms": terms, "ao": [], "ko": [], "to": [], "yo": []}
    a = k = t = y = 0
    for i, ni in enumerate(n):
        out["ao"].append(a)
        out["ko"].append(k)
        out["to"].append(t)
        a, k = a + ni * ni, k + ni
        for _ in terms[i]:
            out["yo"].append(y)
            y += ni
        t += len(terms[i])
    out.update(na=a, nk=k, nt=t, ny=y, qx=nb, qy=nb + k, qp=nb + k + y, qm=nb + k + y + spec["nr"],
               nq=nb + k + y + 2 * spec["nr"], maxn=max([1, *n]))
    return out


def _bound_rows(b: dict, single: bool) -> list[list[tuple[int, float]]]:
    """The non-zero entries ``(column, value)`` of the rows of ``[C D]`` (phi), then of ``[A B]`` (the next state;
    ``A - I`` in single precision), over ``v = [s; z]``, in the order of the columns (the dense sum's order: the
    zeros it skips add nothing)."""
    nb = b["A"].shape[0]
    A = b["A"] - np.eye(nb) if single else b["A"]
    M = np.vstack([np.hstack([b["C"], b["D"]]), np.hstack([A, b["B"]])])
    return [[(int(j), float(row[j])) for j in np.flatnonzero(row)] for row in M]


def _c_cusum(spec: dict, name: str, precision: str = "double") -> tuple[str, str]:
    """(C definitions, header declarations) of ``<name>_cusum_reset`` / ``<name>_cusum``."""
    N = name.upper()
    R, F, M = _c_real(precision)
    single = precision == "single"
    L = _layout(spec)
    nr, nz = spec["nr"], spec["nz"]
    b = spec["bound"]

    def arr(v):
        vals = np.ravel(np.asarray(v, float))
        return ", ".join(_c_num(x, precision) for x in vals) if vals.size else f"0.0{F}"

    def ints(v):
        return ", ".join(str(int(x)) for x in v) if len(v) else "0"

    Aw = [w[0] - np.eye(w[0].shape[0]) if single else w[0] for w in spec["whiten"]]

    def cat(parts):
        return np.concatenate([np.ravel(p) for p in parts]) if parts else np.zeros(0)
    A_all, K_all, c_all = cat(Aw), cat([w[1] for w in spec["whiten"]]), cat([w[2] for w in spec["whiten"]])
    upd = "x[i] + (acc + K[i] * v)" if single else "acc + K[i] * v"
    aw_doc, ab_doc = ("Aw - I (delta form)", "A - I") if single else ("Aw", "A")
    law = "x+ = x + ((Aw - I) x + K v) (delta form)" if single else "x+ = Aw x + K v"
    consts = f"""static const int {name}_cu_n[{nr}] = {{ {ints(L["n"])} }};    /* whitening order per residual */
static const int {name}_cu_ao[{nr}] = {{ {ints(L["ao"])} }};   /* offset of residual i's block in {name}_cu_Aw */
static const int {name}_cu_ko[{nr}] = {{ {ints(L["ko"])} }};   /* ... in {name}_cu_K, {name}_cu_c and q's states */
static const {R} {name}_cu_Aw[{max(L["na"], 1)}] = {{ {arr(A_all)} }};   /* {aw_doc}, row-major blocks */
static const {R} {name}_cu_K[{max(L["nk"], 1)}] = {{ {arr(K_all)} }};
static const {R} {name}_cu_c[{max(L["nk"], 1)}] = {{ {arr(c_all)} }};
static const {R} {name}_cu_sd[{nr}] = {{ {arr(spec["sd"])} }};   /* sqrt(S): the innovations' standard deviation */
static const {R} {name}_cu_k[{nr}] = {{ {arr(spec["k"])} }};
static const {R} {name}_cu_h[{nr}] = {{ {arr(spec["h"])} }};
static const {R} {name}_cu_cap[{nr}] = {{ {arr(spec["cap"])} }};
"""
    if b is not None:
        nb, m = b["A"].shape[0], b["C"].shape[0]
        rows = _bound_rows(b, single)
        ptr = np.cumsum([0, *(len(r) for r in rows)])
        tj = [j for t in b["terms"] for j in t]
        tw = [b["weights"][i, j] for i, t in enumerate(b["terms"]) for j in t]
        nnz = max(int(ptr[-1]), 1)
        cols, vals = [j for r in rows for j, _ in r], [v for r in rows for _, v in r]
        consts += f"""static const int {name}_cu_bp[{len(rows) + 1}] = {{ {ints(ptr)} }};   /* rows: phi, then the state */
static const int {name}_cu_bi[{nnz}] = {{ {ints(cols)} }};   /* columns over [s; z] */
static const {R} {name}_cu_bv[{nnz}] = {{ {arr(vals)} }};   /* [C D; {ab_doc} B], non-zero entries */
static const int {name}_cu_nt[{nr}] = {{ {ints([len(t) for t in b["terms"]])} }};   /* bound terms per residual */
static const int {name}_cu_to[{nr}] = {{ {ints(L["to"])} }};   /* offset of residual i's terms */
static const int {name}_cu_tj[{max(L["nt"], 1)}] = {{ {ints(tj)} }};   /* the term (index of phi) */
static const int {name}_cu_yo[{max(L["nt"], 1)}] = {{ {ints(L["yo"])} }};   /* its whitening state in q */
static const {R} {name}_cu_tw[{max(L["nt"], 1)}] = {{ {arr(tw)} }};   /* its weight */
static const {R} {name}_cu_off[{nr}] = {{ {arr(b["offset"])} }};   /* the constant part of J_w */
"""
        supd = "v[i] + acc" if single else "acc"
        zone = f"""    {{
        {R} phi[{max(m, 1)}], v[{nb + nz}];
        {R} *s = q;
        for (j = 0; j < {nb}; ++j) v[j] = s[j];
        for (j = 0; j < {nz}; ++j) v[{nb} + j] = z[j];
        for (t = 0; t < {m}; ++t) {{
            {R} acc = 0.0{F};
            for (j = {name}_cu_bp[t]; j < {name}_cu_bp[t + 1]; ++j) acc += {name}_cu_bv[j] * v[{name}_cu_bi[j]];
            phi[t] = acc;
        }}
        for (i = 0; i < {nb}; ++i) {{
            {R} acc = 0.0{F};
            for (j = {name}_cu_bp[{m} + i]; j < {name}_cu_bp[{m} + i + 1]; ++j) acc += {name}_cu_bv[j] * v[{name}_cu_bi[j]];
            s[i] = {supd};
        }}
        for (i = 0; i < {nr}; ++i) {{
            int n = {name}_cu_n[i];
            const {R} *A = {name}_cu_Aw + {name}_cu_ao[i], *K = {name}_cu_K + {name}_cu_ko[i];
            const {R} *c = {name}_cu_c + {name}_cu_ko[i];
            {R} acc = 0.0{F};
            for (t = {name}_cu_to[i]; t < {name}_cu_to[i] + {name}_cu_nt[i]; ++t) {{
                {R} e = {name}_cu_whiten(q + {L["qy"]} + {name}_cu_yo[t], n, A, K, c, phi[{name}_cu_tj[t]]);
                acc += {name}_cu_tw[t] * fabs{M}(e);
            }}
            jw[i] = {name}_cu_off[i] + acc / {name}_cu_sd[i];
        }}
    }}
"""
        zone_doc = "the bound's filter state, "
    else:
        zone = f"    for (i = 0; i < {nr}; ++i) jw[i] = 0.0{F};\n"
        zone_doc = ""
    c_text = f"""
/* Sequential test (fdi_symbolic.sequential): each residual whitened by its steady-state Kalman predictor,
 * e = r - c x, {law}, w = e / sqrt(S); p = min(max(0, p + w - J_w - k), cap),
 * m = min(max(0, m - w - J_w - k), cap); g = max(p, m) / h, fired where g >= 1.
{_comment(spec, " * ")} */
{consts}
/* One residual's whitening filter of order n: returns e = v - c x and advances x. */
static {R} {name}_cu_whiten({R} *x, int n, const {R} *A, const {R} *K, const {R} *c, {R} v)
{{
    {R} xn[{L["maxn"]}], cx = 0.0{F};
    int i, j;
    for (j = 0; j < n; ++j) cx += c[j] * x[j];
    for (i = 0; i < n; ++i) {{
        {R} acc = 0.0{F};
        for (j = 0; j < n; ++j) acc += A[i * n + j] * x[j];
        xn[i] = {upd};
    }}
    for (i = 0; i < n; ++i) x[i] = xn[i];
    return v - cx;
}}

void {name}_cusum_reset({R} *q)
{{
    int i;
    for (i = 0; i < {N}_CUSUM_NQ; ++i) q[i] = 0.0{F};
}}

void {name}_cusum({R} *q, const {R} *z, const {R} *r, int active, int *fired, {R} *g)
{{
    {R} jw[{nr}];
    int i, j, t;
    for (j = 0; j < {nz}; ++j) {{
        if (!{_c_valid(spec, name)}) {{
            for (i = 0; i < {nr}; ++i) fired[i] = 0;
            return;
        }}
    }}
{zone}    for (i = 0; i < {nr}; ++i) {{
        {R} *p = q + {L["qp"]} + i, *m = q + {L["qm"]} + i, v = r[i], gi;
        if (isfinite(v)) {{
            {R} e = {name}_cu_whiten(q + {L["qx"]} + {name}_cu_ko[i], {name}_cu_n[i], {name}_cu_Aw + {name}_cu_ao[i],
                                  {name}_cu_K + {name}_cu_ko[i], {name}_cu_c + {name}_cu_ko[i], v);
            if (active) {{
                {R} w = e / {name}_cu_sd[i], a;
                a = *p + w - jw[i] - {name}_cu_k[i];
                a = a > 0.0{F} ? a : 0.0{F};
                *p = {name}_cu_cap[i] < a ? {name}_cu_cap[i] : a;
                a = *m - w - jw[i] - {name}_cu_k[i];
                a = a > 0.0{F} ? a : 0.0{F};
                *m = {name}_cu_cap[i] < a ? {name}_cu_cap[i] : a;
            }}
        }}
        gi = (*p > *m ? *p : *m) / {name}_cu_h[i];
        g[i] = gi;
        fired[i] = gi >= 1.0{F};
    }}
}}
"""
    if b is None:
        c_text = c_text.replace("    int i, j, t;\n    for (j = 0;", "    int i, j;\n    for (j = 0;", 1)
    skip_c = "A z holding NaN or inf" if spec.get("bounds") is None else \
        f"A z that {name}_step skips (NaN, inf, or outside [{N}_ZMIN, {N}_ZMAX])"
    usage = (f"Sequential test (two-sided CUSUM) of every residual, sample by sample: z as {name}_step takes it, r "
             f"the residuals {name}_step wrote; active: 0 while the filter settles (the monitor's mask: statistics "
             f"held at their values, the whitening filters run), 1 after.  Writes fired ({N}_NR values, 1 where the "
             f"statistic is at or above its threshold) and g ({N}_NR values, max(p, m) / h).  {skip_c} "
             f"changes nothing (fired = 0, g unchanged); a non-finite r[i] leaves residual i's state as it is.  q "
             f"holds {N}_CUSUM_NQ values: {zone_doc}the whitening states, then p and m.")
    usage = "\n".join(textwrap.wrap(usage, 113, initial_indent="/* ", subsequent_indent=" * "))
    h_text = f"""
{usage}
{_comment(spec, " * ")} */
#define {N}_CUSUM_NQ {max(L["nq"], 1)}
void {name}_cusum_reset({R} *q);
void {name}_cusum({R} *q, const {R} *z, const {R} *r, int active, int *fired, {R} *g);
"""
    return c_text, h_text


def _py_cusum(spec: dict, precision: str = "double") -> str:
    """The Python class ``Cusum`` (appended to ``<name>.py``): the C code's arithmetic in its order."""
    single = precision == "single"
    nr, nz = spec["nr"], spec["nz"]
    b = spec["bound"]
    wrap = "[F(v) for v in {}]" if single else "{}"
    zero = "F(0.0)" if single else "0.0"
    conv = "F(v)" if single else "float(v)"

    def vec(v):
        return wrap.format([float(x) for x in np.ravel(v)])

    def mat(M):
        return "[" + ", ".join(vec(row) for row in M) + "]"

    Aw = [w[0] - np.eye(w[0].shape[0]) if single else w[0] for w in spec["whiten"]]
    blocks = "[" + ", ".join(mat(a) for a in Aw) + "]"
    Ks = "[" + ", ".join(vec(w[1]) for w in spec["whiten"]) + "]"
    cs = "[" + ", ".join(vec(w[2]) for w in spec["whiten"]) + "]"
    upd = "x[t] + (acc + K[t] * v)" if single else "acc + K[t] * v"
    lines = f'''


CU_AW = {blocks}{"  # Aw - I per residual (delta form)" if single else ""}
CU_K = {Ks}
CU_C = {cs}
CU_SD = {vec(spec["sd"])}
CU_K_DRIFT = {vec(spec["k"])}
CU_H = {vec(spec["h"])}
CU_CAP = {vec(spec["cap"])}
'''
    if b is not None:
        nb, m = b["A"].shape[0], b["C"].shape[0]
        rows = _bound_rows(b, single)
        lit = (lambda v: f"F({v!r})") if single else repr
        brows = "[" + ", ".join("[" + ", ".join(f"({j}, {lit(v)})" for j, v in r) + "]" for r in rows) + "]"
        lines += f'''CU_BROWS = {brows}  # non-zero (column, value) of [C D; {"A - I" if single else "A"} B] over [s; z]
CU_TERMS = {b["terms"]!r}
CU_TW = [{", ".join(vec([b["weights"][i, j] for j in t]) for i, t in enumerate(b["terms"]))}]
CU_OFF = {vec(b["offset"])}
'''
        supd = "v[i] + acc" if single else "acc"
        zone = f'''        v = self.s + zz
        phi = []
        for row in CU_BROWS[:{m}]:
            acc = {zero}
            for j, a in row:
                acc += a * v[j]
            phi.append(acc)
        new = []
        for i, row in enumerate(CU_BROWS[{m}:]):
            acc = {zero}
            for j, a in row:
                acc += a * v[j]
            new.append({supd})
        self.s = new
        jw = []
        for i in range({nr}):
            acc = {zero}
            for n, j in enumerate(CU_TERMS[i]):
                acc += CU_TW[i][n] * abs(_whiten(self.y[i][n], i, phi[j]))
            jw.append(CU_OFF[i] + acc / CU_SD[i])
'''
        reset_zone = (f"        self.s = [{zero}] * {nb}\n"
                      f"        self.y = [[[{zero}] * len(CU_K[i]) for _ in CU_TERMS[i]] for i in range({nr})]\n")
    else:
        zone = f"        jw = [{zero}] * {nr}\n"
        reset_zone = ""
    doc = "\n".join("    " + s for s in _comment(spec, "").splitlines())
    skip_py = "A z holding NaN or inf" if spec.get("bounds") is None else \
        f"A z that\n        ResidualFilter.step skips ({_skip_doc(spec)})"
    lines += f'''

def _whiten(x, i, v):
    """Residual i's whitening filter on one value v: returns e = v - c x and advances x (a list, in place)."""
    A, K, c = CU_AW[i], CU_K[i], CU_C[i]
    cx = {zero}
    for a, s in zip(c, x):
        cx += a * s
    new = []
    for t in range(len(x)):
        acc = {zero}
        for a, s in zip(A[t], x):
            acc += a * s
        new.append({upd})
    x[:] = new
    return v - cx


class Cusum:
    """The sequential test (two-sided CUSUM) of every residual, as C's _cusum: step(z, r, active) per sample.

{doc}
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Zero the whitening states and the statistics."""
{reset_zone}        self.x = [[{zero}] * len(k) for k in CU_K]
        self.p = [{zero}] * {nr}
        self.m = [{zero}] * {nr}
        self.g = [{zero}] * {nr}

    def step(self, z, r, active=True):
        """(fired, g) for one sample: z (NZ values, as ResidualFilter.step takes it) and r (the NR residuals it
        returned); active: False while the filter settles (the statistics held).  {skip_py} changes
        nothing (fired all 0, g unchanged); a non-finite r[i] leaves residual i as it is."""
        zz = [{conv} for v in z]
        if len(zz) != {nz} or {_py_invalid(spec)}:
            if len(zz) != {nz}:
                raise ValueError(f"z must hold {nz} values, got {{len(zz)}}")
            return [0] * {nr}, list(self.g)
{zone}        fired = []
        for i in range({nr}):
            v = {"F(r[i])" if single else "float(r[i])"}
            if isfinite(float(v)):
                e = _whiten(self.x[i], i, v)
                if active:
                    w = e / CU_SD[i]
                    a = self.p[i] + w - jw[i] - CU_K_DRIFT[i]
                    a = a if a > {zero} else {zero}
                    self.p[i] = CU_CAP[i] if CU_CAP[i] < a else a
                    a = self.m[i] - w - jw[i] - CU_K_DRIFT[i]
                    a = a if a > {zero} else {zero}
                    self.m[i] = CU_CAP[i] if CU_CAP[i] < a else a
            p, m = self.p[i], self.m[i]
            self.g[i] = (p if p > m else m) / CU_H[i]
            fired.append(int(self.g[i] >= 1.0))
        return fired, list(self.g)

    def run(self, Z, R, start=0):
        """(fired, g), N x NR each, for a record Z (N x NZ) and its residuals R (N x NR), active from sample start."""
        zs = Z.tolist() if hasattr(Z, "tolist") else Z
        rs = R.tolist() if hasattr(R, "tolist") else R
        if len(zs) != len(rs):
            raise ValueError(f"Z and R must have the same number of rows, got {{len(zs)}} and {{len(rs)}}")
        fired, g = [], []
        for k, (z, r) in enumerate(zip(zs, rs)):
            f, gk = self.step(z, r, k >= start)
            fired.append(f)
            g.append(gk)
        if hasattr(Z, "tolist"):
            import numpy

            return (numpy.array(fired, dtype=numpy.int8).reshape(len(fired), {nr}),
                    numpy.array(g, dtype={"numpy.float32" if single else "float"}).reshape(len(g), {nr}))
        return fired, g
'''
    return lines


def _manifest_entry(spec: dict, name: str) -> dict:
    """What the manifest states of the generated sequential test."""
    return {"functions": [f"{name}_cusum_reset", f"{name}_cusum"], "python_class": "Cusum",
            "hours": spec["hours"], "state": _layout(spec)["nq"],
            "change": {r: float(f"{v:.6g}") for r, v in zip(spec["residuals"], spec["change"])},
            "k": [float(f"{v:.6g}") for v in spec["k"]], "h": [float(f"{v:.6g}") for v in spec["h"]],
            "dead_zone": spec["bound"] is not None, "cap": CAP}
