"""Residual-filter speed: the paper's three residuals (Ts = 1 ms, 2 states) over many samples.

Variants side by side in one run: hand-written C over the non-zero terms (the baseline), the CasADi-generated
step in a C loop, the compiled batch loop from Python (ctypes), scipy.signal.lfilter per channel, chunked
mapaccum from Python, one CasADi call per sample, dlsim, and the standalone pure-Python module.  :func:`run_cusum`
(``python bench/filters.py cusum`` alone): the generated C per sample of the physical servo's filter, beside its
robust thresholds and its sequential test (``emit(..., sequential=...)``).
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.signal as sig

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize  # noqa: E402
from fdi_symbolic.codegen import compile_filter, emit  # noqa: E402
from fdi_symbolic.files import write_file  # noqa: E402

N_C = 1_000_000


def hand_written_c(filt) -> str:
    """The baseline: straight-line C over the non-zero terms, written out from A, B, C, D."""
    def affine(M, N, i):
        def term(c, v):
            return v if c == 1.0 else f"{float(c)!r}*{v}"
        terms = [term(M[i, j], f"x[{j}]") for j in range(M.shape[1]) if M[i, j] != 0]
        terms += [term(N[i, j], f"z[{j}]") for j in range(N.shape[1]) if N[i, j] != 0]
        return " + ".join(terms) or "0.0"
    body = "\n".join(f"        r[{i}] = {affine(filt.C, filt.D, i)};" for i in range(filt.nr))
    body += "\n" + "\n".join(f"        xn[{i}] = {affine(filt.A, filt.B, i)};" for i in range(filt.nx))
    body += "\n" + "\n".join(f"        x[{i}] = xn[{i}];" for i in range(filt.nx))
    from fdi_symbolic.codegen.structure import _declared_bounds

    bounds = _declared_bounds(filt)
    if bounds is None:         # no declared ranges: the generated code tests only that z is finite
        check = "(" + " + ".join(f"(z[{j}] - z[{j}])" for j in range(filt.nz)) + ") != 0.0"
    else:                      # the declared ranges less z0, as the generated code tests them (NaN fails too)
        check = " || ".join(f"!(z[{j}] >= {lo!r} && z[{j}] <= {hi!r})" for j, (lo, hi) in enumerate(zip(*bounds)))
    return f"""
void hand_run_checked(double *x, const double *Z, long n, double *R) {{
    long k;
    double xn[{filt.nx} + 1];
    for (k = 0; k < n; ++k) {{
        const double *z = Z + k * {filt.nz};
        double *r = R + k * {filt.nr};
        if ({check}) continue;
{body}
    }}
}}

void hand_run(double *x, const double *Z, long n, double *R) {{
    long k;
    double xn[{filt.nx} + 1];
    for (k = 0; k < n; ++k) {{
        const double *z = Z + k * {filt.nz};
        double *r = R + k * {filt.nr};
{body}
    }}
}}
"""


def driver(filt, variant: str) -> str:
    call = {"casadi": "servo_run(x, Z, n, NULL, R)", "hand": "hand_run(x, Z, n, R)",
            "checked": "hand_run_checked(x, Z, n, R)", "none": "(void)0"}[variant]
    return f"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "servo.h"
void hand_run(double *x, const double *Z, long n, double *R);
void hand_run_checked(double *x, const double *Z, long n, double *R);
int main(int argc, char **argv) {{
    long n = atol(argv[1]), k; int i;
    double *Z = malloc(sizeof(double) * n * SERVO_NZ), *R = malloc(sizeof(double) * n * SERVO_NR);
    double x[SERVO_NX + 1] = {{0}}, sum = 0; struct timespec t0, t1;
    for (k = 0; k < n * SERVO_NZ; ++k) Z[k] = (double)((k * 7919) % 1000) * (k % SERVO_NZ == 2 ? 0.0009 : 0.01);
    for (k = 0; k < n * SERVO_NR; ++k) R[k] = 0.0;   /* touch the pages before timing */
    clock_gettime(CLOCK_MONOTONIC, &t0);
    {call};
    clock_gettime(CLOCK_MONOTONIC, &t1);
    for (k = 0; k < n * SERVO_NR; ++k) sum += R[k];
    for (i = 0; i < SERVO_NX; ++i) sum += x[i];
    printf("%.3f %g\\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n, sum);
    free(Z); free(R); return 0;
}}
"""


def callgrind_per_sample(exe: Path, n: int) -> float | None:
    if shutil.which("valgrind") is None:
        return None
    counts = []
    for m in (n, 2 * n):
        out = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", str(exe), str(m)],
                             capture_output=True, text=True)
        hit = re.search(r"Collected : (\d+)", out.stderr)
        if not hit:
            return None
        counts.append(int(hit.group(1)))
    return (counts[1] - counts[0]) / n


def per_sample(fn, n: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best / n * 1e9


def run() -> list[str]:
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    work = Path(tempfile.mkdtemp())
    emit(filt, work, "servo")
    write_file(work / "hand.c", hand_written_c(filt))
    c_results = {}
    for variant in ("none", "hand", "checked", "casadi"):
        write_file(work / f"drv_{variant}.c", driver(filt, variant))
        exe = work / f"bench_{variant}"
        subprocess.run(["cc", "-O2", "-std=c99", f"-I{work}", str(work / f"drv_{variant}.c"), str(work / "servo.c"),
                        str(work / "hand.c"), "-o", str(exe), "-lm"], check=True)
        ns = min(float(subprocess.run([str(exe), str(N_C)], capture_output=True, text=True, check=True).stdout.split()[0])
                 for _ in range(5))
        c_results[variant] = (ns, callgrind_per_sample(exe, 100_000))
    none_ns, none_ir = c_results["none"]
    for v in ("hand", "checked", "casadi"):  # instructions of the loop alone: subtract the driver without the call
        ns, irv = c_results[v]
        c_results[v] = (ns, None if irv is None or none_ir is None else irv - none_ir)
    hand_ns, hand_ir = c_results["hand"]
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(N_C, 3))
    Z[:, 2] = np.clip(0.3 * Z[:, 2], -0.9, 0.9)     # u within its declared range: the generated code filters it

    cf = compile_filter(filt)
    batch_ns = per_sample(lambda: cf.run(Z), N_C)

    nums, den = [], None
    for j in range(filt.nz):
        b, a = sig.ss2tf(filt.A, filt.B, filt.C, filt.D, input=j)
        nums.append(b)
        den = a
    def lfilter_all():
        R = np.zeros((N_C, filt.nr))
        for i in range(filt.nr):
            for j in range(filt.nz):
                if np.any(nums[j][i]):
                    R[:, i] += sig.lfilter(nums[j][i], den, Z[:, j])
        return R
    lfilter_ns = per_sample(lfilter_all, N_C)

    t = time.perf_counter()
    chunk = 1000
    mac = filt.to_casadi_batch(chunk)
    build_s = time.perf_counter() - t
    n_mac = 100_000
    def mapaccum_run():
        x = np.zeros(filt.nx)
        for k in range(0, n_mac, chunk):
            X, R = mac(x, Z[k:k + chunk].T)
            x = np.asarray(X[:, -1]).ravel()
    mac_ns = per_sample(mapaccum_run, n_mac)

    F = filt.to_casadi()
    n_call = 20_000
    def casadi_calls():
        x = np.zeros(filt.nx)
        for z in Z[:n_call]:
            x, _ = F(x, z)
    call_ns = per_sample(casadi_calls, n_call, 1)

    n_dl = 200_000
    dlsim_ns = per_sample(lambda: sig.dlsim((filt.A, filt.B, filt.C, filt.D, filt.Ts), Z[:n_dl]), n_dl, 1)

    spec = importlib.util.spec_from_file_location("servo_gen", work / "servo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    n_py = 200_000
    Zl = Z[:n_py].tolist()
    py_ns = per_sample(lambda: mod.ResidualFilter().run(Zl), n_py)
    pf = mod.ResidualFilter()
    n_step = 50_000
    def py_steps():
        step = pf.step
        for z in Zl[:n_step]:
            step(z)
    py_step_ns = per_sample(py_steps, n_step)
    shutil.rmtree(work, ignore_errors=True)

    def ratio(ns):
        return f"{ns / hand_ns:.2f}"
    casadi_ns, casadi_ir = c_results["casadi"]
    checked_ns, checked_ir = c_results["checked"]
    ir = lambda v: f"{v:.1f}" if v else "-"  # noqa: E731
    table = [
        ("hand-written C loop over the non-zero terms (baseline)", f"{hand_ns:.2f}", "1.00", ir(hand_ir), ""),
        ("hand-written C loop with the generated code's test of z per sample (declared ranges, NaN)",
         f"{checked_ns:.2f}", ratio(checked_ns), ir(checked_ir), ""),
        ("CasADi-generated step in the C batch loop (`servo_run`)", f"{casadi_ns:.2f}", ratio(casadi_ns), ir(casadi_ir),
         f"instructions <= 1.2x the hand-written loop with the same test: "
         f"{'met' if casadi_ir and checked_ir and casadi_ir <= 1.2 * checked_ir else 'MISSED'}"
         f" ({casadi_ir / checked_ir:.2f}x; {casadi_ir / hand_ir:.2f}x the baseline without it)"
         if casadi_ir and checked_ir and hand_ir else ""),
        ("compiled batch loop from Python (ctypes, numpy arrays)", f"{batch_ns:.2f}", ratio(batch_ns), "-",
         f"<= 10 ns: {'met' if batch_ns <= 10 else 'MISSED'}; {lfilter_ns / batch_ns:.1f}x faster than lfilter"),
        ("scipy.signal.lfilter per channel", f"{lfilter_ns:.1f}", ratio(lfilter_ns), "-", ""),
        (f"CasADi mapaccum({chunk}) chunks from Python (build {build_s:.2f} s)", f"{mac_ns:.1f}", ratio(mac_ns), "-", ""),
        ("one CasADi call per sample from Python", f"{call_ns:.0f}", ratio(call_ns), "-", ""),
        ("scipy.signal.dlsim", f"{dlsim_ns:.0f}", ratio(dlsim_ns), "-", ""),
        ("standalone generated Python module, run()", f"{py_ns:.0f}", ratio(py_ns), "-",
         f"<= 2000 ns: {'met' if py_ns <= 2000 else 'MISSED'}"),
        ("standalone generated Python module, step() per sample", f"{py_step_ns:.0f}", ratio(py_step_ns), "-", ""),
    ]
    lines = [
        "## Residual filters (`make codegen` output for models/servo.toml: 3 residuals, 2 states, Ts = 1 ms)",
        "",
        f"ns/sample (best of several runs; C and batch over {N_C:,} samples), ratio to the hand-written loop, and",
        "callgrind instructions per sample for the C variants (difference of 2e5 and 1e5 samples, so start-up cancels,",
        "minus the same driver without the call, so only the loop is counted).",
        "",
        "| variant | ns/sample | ratio | instructions/sample | target |",
        "|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in table]
    for r in table:
        print(r, flush=True)
    return lines


CUSUM_CALLS = {
    "none": "(void)z",
    "filter": "srvn_step(x, z, NULL, r)",
    "filter + thresholds": "srvb_step(x, z, NULL, r); srvb_thresholds(s, z, J)",
    "filter + cusum (no dead zone)": "srvn_step(x, z, NULL, r); srvn_cusum(q, z, r, 1, fired, g)",
    "filter + thresholds + cusum (bound as dead zone)":
        "srvb_step(x, z, NULL, r); srvb_thresholds(s, z, J); srvb_cusum(qb, z, r, 1, fired, g)",
}


def cusum_driver(call: str) -> str:
    return f"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "srvn.h"
#include "srvb.h"
int main(int argc, char **argv) {{
    long n = atol(argv[1]), k; int i;
    double *Z = malloc(sizeof(double) * n * SRVN_NZ), x[SRVN_NX + 1] = {{0}}, r[SRVN_NR] = {{0}}, J[SRVN_NR] = {{0}};
    double g[SRVN_NR] = {{0}}, s[SRVB_NS], q[SRVN_CUSUM_NQ], qb[SRVB_CUSUM_NQ], sum = 0; int fired[SRVN_NR] = {{0}};
    struct timespec t0, t1;
    for (k = 0; k < n * SRVN_NZ; ++k) Z[k] = (double)((k * 7919) % 1000) * 0.001 + (k % 3 == 2 ? 0.0 : 0.5);
    srvb_thresholds_reset(s); srvn_cusum_reset(q); srvb_cusum_reset(qb);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n; ++k) {{
        const double *z = Z + k * SRVN_NZ;
        {call};
        sum += r[0] + J[0] + g[0] + fired[0];
    }}
    clock_gettime(CLOCK_MONOTONIC, &t1);
    for (i = 0; i < SRVN_NX; ++i) sum += x[i];
    printf("%.3f %g\\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n, sum);
    free(Z); return 0;
}}
"""


def run_cusum() -> list[str]:
    """The physical servo's generated C per sample: the filter alone, with its robust thresholds, with its
    sequential test (without and with the model-error bound as dead zone); callgrind instructions of the loop
    body (the driver without calls subtracted) and ns per sample."""
    from fdi_symbolic.modelerror import ModelErrorBound
    from fdi_symbolic.sequential import CusumTest
    from fdi_symbolic.thresholds import noise_thresholds

    m = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    d = design_structured_residuals(m, normalize="paper")
    filt = realize(d, params=m.nominal, Ts=0.001)
    bound = ModelErrorBound(d, 0.001, plant="tustin")
    test = CusumTest(filt, m.noise, hours=30.0)
    th = noise_thresholds(filt, m.noise, 0.1, allowance=bound.noise_terms(m.noise))
    work = Path(tempfile.mkdtemp())
    emit(filt, work, "srvn", langs=("c",), sequential=test)
    emit(filt, work, "srvb", langs=("c",), thresholds=th, envelope=bound, sequential=test)
    res = {}
    for i, (label, call) in enumerate(CUSUM_CALLS.items()):
        write_file(work / f"drv{i}.c", cusum_driver(call))
        exe = work / f"cusum{i}"
        subprocess.run(["cc", "-O2", "-std=c99", f"-I{work}", str(work / f"drv{i}.c"), str(work / "srvn.c"),
                        str(work / "srvb.c"), "-o", str(exe), "-lm"], check=True)
        ns = min(float(subprocess.run([str(exe), str(N_C)], capture_output=True, text=True, check=True).stdout.split()[0])
                 for _ in range(3))
        res[label] = (ns, callgrind_per_sample(exe, 100_000))
    shutil.rmtree(work, ignore_errors=True)
    base_ns, base_ir = res.pop("none")
    _, filt_ir = res["filter"]
    lines = [
        "## Sequential test in the generated C (models/servo_physical.toml: 3 residuals, 6 filter states, Ts = 1 ms)",
        "",
        "Per sample, `-O2`: callgrind instructions of the loop body (difference of 2e5 and 1e5 samples, minus the",
        "same driver without calls) and ns (best of 3 over 1e6 samples, minus the driver).  The sequential test",
        f"whitens r3 with a 3-state predictor; its dead zone runs the bound's {bound.A.shape[0]} states and "
        f"{bound.C.shape[0]} terms, each whitened.",
        "",
        "| code per sample | instructions/sample | ratio to the filter | ns/sample |",
        "|---|---|---|---|",
    ]
    for label, (ns, ir) in res.items():
        irs = f"{ir - base_ir:.0f}" if ir is not None and base_ir is not None else "-"
        ratio = f"{(ir - base_ir) / (filt_ir - base_ir):.1f}" if ir is not None and base_ir is not None else "-"
        lines.append(f"| {label} | {irs} | {ratio} | {ns - base_ns:.1f} |")
    for line in lines:
        print(line, flush=True)
    return lines


if __name__ == "__main__":
    print("\n".join(run_cusum() if sys.argv[1:] == ["cusum"] else run()))
