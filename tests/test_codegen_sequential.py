"""Generated sequential tests (``emit(..., sequential=CusumTest)``, :mod:`fdi_symbolic.codegen.sequential`): the C
``<name>_cusum`` (built with ASan/UBSan) and the Python ``Cusum`` give the statistics and decisions of
``ResidualMonitor.step`` sample by sample, with and without the model-error bound as dead zone, in double and single
precision, on the servo and the three tanks; a NaN sample of z and a NaN residual included.
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.signal import lfilter

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.codegen import emit, generated_files
from fdi_symbolic.errors import CodegenError
from fdi_symbolic.modelerror import ModelErrorBound, ModelErrorEnvelope
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.numerics import tustin_tf
from fdi_symbolic.sequential import CusumTest, WhitenedBound

ROOT = Path(__file__).resolve().parent.parent
CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
#: the largest |g_generated - g_monitor| (units of h) of the single-precision three tanks' step + cusum, with margin
#: (measured 2.8e-5 with the bound, 2.9e-5 without: see test_three_tanks_single_precision)
SINGLE_TOL = 1e-4
#: the same for the servo with its bound (measured 6.0e-3): the bound's filter in float loses 1e-4 of r3's terms
#: phi_8..phi_10 (relative), which r3's whitening filter magnifies to 0.14 standard deviations of the dead zone
SERVO_SINGLE_TOL = 1e-2


def sanitized_build(main: Path, folder: Path, name: str, exe: str) -> Path:
    """The driver *main* and the generated ``<name>.c`` in *folder*, built with ASan and UBSan into *folder/exe*
    (skipped where the compiler has no sanitizer runtime)."""
    out = folder / exe
    build = subprocess.run([CC, "-O1", "-g", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsanitize=address,undefined",
                            "-fno-sanitize-recover=all", str(main), str(folder / f"{name}.c"), "-I", str(folder),
                            "-o", str(out), "-lm"], capture_output=True, text=True)
    if build.returncode and "sanitize" in build.stderr:
        pytest.skip(f"no sanitizer runtime: {build.stderr[-200:]}")
    assert build.returncode == 0, build.stderr
    return out


@pytest.fixture(scope="module")
def servo():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo_physical.toml")
    d = design_structured_residuals(m, normalize="paper")
    f = realize(d, params=m.nominal, Ts=1e-3)
    return m, d, f, ModelErrorBound(d, 1e-3, plant="tustin"), CusumTest(f, m.noise, hours=30.0)


@pytest.fixture(scope="module")
def tanks():
    m = TransferMatrixModel.from_file(ROOT / "models" / "three_tank.toml")
    d = design_structured_residuals(m)
    f = realize(d, params=m.nominal, Ts=0.5)
    return m, d, f, ModelErrorBound(d, 0.5, plant="tustin"), CusumTest(f, m.noise, hours=30.0)


def _outputs(m, u, Ts):
    """The plant's outputs at its nominal values for inputs *u* (N x nu), each entry Tustin-discretized."""
    Y = np.zeros((u.shape[0], m.ny))
    sub = {m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items()}
    for i in range(m.ny):
        for j in range(u.shape[1]):
            num, den = sp.fraction(sp.cancel(m.G[i, j].subs(sub)))
            if num == 0:
                continue
            b, a = tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                             np.array(sp.Poly(den, m.s).all_coeffs(), float), Ts)
            Y[:, i] += lfilter(b, a, u[:, j])
    return Y


def _record(m, u, Ts, seed, fault_output, size, onset):
    """``Z = [y; u]`` with the declared white noise on every output and a sensor offset *size* on output
    *fault_output* from sample *onset*; one NaN sample of z."""
    rng = np.random.default_rng(seed)
    Y = _outputs(m, u, Ts)
    for i, name in enumerate(m.outputs):
        Y[:, i] += m.noise[name] * rng.standard_normal(len(u))
    Y[onset:, fault_output] += size
    Z = np.column_stack([Y, u])
    Z[len(u) // 6, 0] = np.nan
    return Z


def _servo_record(m, n=6000, size=1.0):
    rng = np.random.default_rng(3)
    t = np.arange(n) * 1e-3
    u = 0.01 + 0.01 * (t > 1) - 0.015 * (t > 3) + 0.003 * t + 0.002 * rng.standard_normal(n)
    return _record(m, u[:, None], 1e-3, 4, 0, size, 2 * n // 3)


def _tank_record(m, n=4000):
    t = np.arange(n) * 0.5
    u = np.column_stack([0.04 + 0.01 * np.sin(2 * np.pi * t / 600), 0.03 + 0.01 * (t > 400)])
    return _record(m, u, 0.5, 5, 0, 0.03, 2 * n // 3)


def _monitor(f, test, bound, Z, mask):
    """The monitor's residuals, and its sequential statistics g = max(p, m) / h and fired flags, per sample."""
    mon = ResidualMonitor(f, thresholds=np.ones(f.nr), mask=mask, upper=bound, sequential=test)
    R, G, F = [], [], []
    for z in Z:
        st = mon.step(z[:f.nz - len(f.design.model.inputs)], z[f.nz - len(f.design.model.inputs):])
        s = mon._seq_state
        R.append(st.residuals)
        G.append(np.maximum(s.p, s.m) / test.h)
        F.append(st.flags)
    return np.array(R), np.array(G), np.array(F)


def _reference(test, bound, Z, R, active):
    """The online reference driven as ResidualMonitor.step drives it (a z holding NaN skips the sample), for
    residuals *R* that may hold NaN."""
    seq = test.online()
    zone = WhitenedBound(test, bound).online() if bound is not None else None
    G, F = np.zeros(R.shape), np.zeros(R.shape, dtype=int)
    g = np.zeros(test.nr)
    for k, (z, r) in enumerate(zip(Z, R)):
        if not np.all(np.isfinite(z)):
            G[k] = g
            continue
        jw = zone.update(z) if zone is not None else None
        F[k], g = seq.update(r, jw, active=bool(active[k]))
        G[k] = g
    return G, F


def _module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _python(mod, Z, R, active, chain):
    """The generated Python's (fired, g) per sample; *chain*: the residuals from its ResidualFilter (a NaN of R
    replaces that residual)."""
    filt, cu = mod.ResidualFilter(), mod.Cusum()
    G, F = [], []
    for z, r, a in zip(Z, R, active):
        if chain:
            rr = filt.step(z)
            r = [v if math.isfinite(x) else x for v, x in zip(rr, r)]
        fk, gk = cu.step(z, r, bool(a))
        G.append([float(v) for v in gk])
        F.append(fk)
    return np.array(G), np.array(F)


def _c(tmp_path: Path, name: str, Z, R, active, chain):
    """The generated C's (fired, g) per sample (compiled with ASan/UBSan), as :func:`_python`."""
    N = name.upper()
    main = tmp_path / f"main_{name}.c"
    main.write_text(f"""#include <stdio.h>
#include <string.h>
#include "{name}.h"
int main(int argc, char **argv) {{
    {name}_real x[{N}_NX], q[{N}_CUSUM_NQ], z[{N}_NZ], r[{N}_NR], rr[{N}_NR], g[{N}_NR];
    double zd[{N}_NZ], rd[{N}_NR];
    int fired[{N}_NR], active, i, chain = argc > 1 && strcmp(argv[1], "chain") == 0;
    {name}_reset(x);
    {name}_cusum_reset(q);
    for (i = 0; i < {N}_NR; ++i) g[i] = 0;
    for (;;) {{
        for (i = 0; i < {N}_NZ; ++i) if (scanf("%lf", &zd[i]) != 1) return 0;
        for (i = 0; i < {N}_NR; ++i) if (scanf("%lf", &rd[i]) != 1) return 1;
        if (scanf("%d", &active) != 1) return 1;
        for (i = 0; i < {N}_NZ; ++i) z[i] = ({name}_real)zd[i];
        for (i = 0; i < {N}_NR; ++i) r[i] = ({name}_real)rd[i];
        if (chain) {{
            (void){name}_step(x, z, NULL, rr);
            for (i = 0; i < {N}_NR; ++i) if (rd[i] == rd[i]) r[i] = rr[i];
        }}
        {name}_cusum(q, z, r, active, fired, g);
        for (i = 0; i < {N}_NR; ++i) printf("%.17g %d ", (double)g[i], fired[i]);
        printf("\\n");
    }}
}}
""")
    exe = sanitized_build(main, tmp_path, name, f"cu_{name}")
    text = "\n".join(" ".join("nan" if not np.isfinite(v) else repr(float(v)) for v in (*z, *r)) + f" {int(a)}"
                     for z, r, a in zip(Z, R, active)) + "\n"
    run = subprocess.run([str(exe), "chain" if chain else "given"], input=text, capture_output=True, text=True,
                         check=True)
    vals = np.array([[float(v) for v in line.split()] for line in run.stdout.splitlines()])
    assert vals.shape == (len(Z), 2 * R.shape[1])
    return vals[:, 0::2], vals[:, 1::2].astype(int)


def _case(f, test, bound, Z, mask):
    """(R with NaN residuals, active, reference g, reference flags): the monitor's run, checked equal to the
    online reference, then a NaN put into two residuals at two samples."""
    R, G_mon, F_mon = _monitor(f, test, bound, Z, mask)
    active = np.arange(len(Z)) * f.Ts >= mask
    G, F = _reference(test, bound, Z, np.nan_to_num(R, nan=0.0), active)
    ok = np.all(np.isfinite(Z), axis=1)
    assert np.array_equal(G[ok], G_mon[ok]) and np.array_equal(F[ok], F_mon[ok])
    R = R.copy()
    n = len(Z)
    R[n // 3, 1] = np.nan
    R[n // 2, 0] = np.nan
    G, F = _reference(test, bound, Z, R, active)
    return R, active, G, F


@pytest.mark.parametrize("dead_zone", [True, False], ids=["bound", "no-bound"])
def test_servo_double_equals_the_monitor(servo, tmp_path, dead_zone):
    """The servo 1 ms, 30 h between false alarms, a 1 rad offset of y1 at 4 s: the generated Python and C cusum
    (fed the monitor's residuals, and chained after the generated filter step) equal the monitor's statistics within
    1e-9 of h, with identical decisions; some residual fires after the fault, the statistics move before it."""
    m, _, f, b, test = servo
    bound = b if dead_zone else None
    Z = _servo_record(m)
    R, active, G, F = _case(f, test, bound, Z, mask=0.5)
    onset = 2 * len(Z) // 3
    assert F[onset:].any(axis=0)[2] and not F[:onset].any()       # r3 sees the y1 offset; no false alarm
    assert G[:onset].max() > 1e-3
    emit(f, tmp_path, "srvcu", envelope=bound, sequential=test)
    mod = _module(tmp_path / "srvcu.py", "srvcu_gen")
    for chain in (False, True):
        Gp, Fp = _python(mod, Z, R, active, chain)
        assert np.max(np.abs(Gp - G)) <= 1e-9 and np.array_equal(Fp, F), chain
    fired, g = mod.Cusum().run(Z, np.nan_to_num(R, nan=0.0), start=int(np.argmax(active)))
    assert g.shape == Z.shape[:1] + (3,) and fired.dtype == np.int8
    man = json.loads((tmp_path / "srvcu.manifest.json").read_text())["sequential"]
    assert man["functions"] == ["srvcu_cusum_reset", "srvcu_cusum"] and man["dead_zone"] is dead_zone
    head = " ".join((tmp_path / "srvcu.h").read_text().replace(" * ", " ").split())
    assert "false alarms 30.0 h per residual" in head and ("Plant as sampled: plant assumed Tustin" in head) is dead_zone
    if CC is None:
        pytest.skip("no C compiler")
    for chain in (False, True):
        Gc, Fc = _c(tmp_path, "srvcu", Z, R, active, chain)
        assert np.max(np.abs(Gc - G)) <= 1e-9 and np.array_equal(Fc, F), chain


@pytest.mark.parametrize("dead_zone", [True, False], ids=["bound", "no-bound"])
def test_three_tanks_single_precision(tanks, tmp_path, dead_zone):
    """The three tanks at 0.5 s in single precision (as their model file declares), a 3 cm offset of h1: the float
    C (filter step + cusum) and its float32 Python emulation agree bit for bit, and stay within SINGLE_TOL (of h) of
    the double-precision monitor, the decisions identical except where the monitor's g is within that of 1; in
    double precision within 1e-9 with identical decisions."""
    m, _, f, b, test = tanks
    bound = b if dead_zone else None
    Z = _tank_record(m)
    R, active, G, F = _case(f, test, bound, Z, mask=200.0)
    onset = 2 * len(Z) // 3
    assert F[onset:].any() and not F[:onset].any()
    assert G[:onset].max() > 1e-2
    emit(f, tmp_path, "tnk64", envelope=bound, sequential=test)
    Gp, Fp = _python(_module(tmp_path / "tnk64.py", "tnk64_gen"), Z, R, active, True)
    assert np.max(np.abs(Gp - G)) <= 1e-9 and np.array_equal(Fp, F)
    emit(f, tmp_path, "tnk32", envelope=bound, sequential=test, precision="single")
    assert "float *q, const float *z, const float *r" in (tmp_path / "tnk32.h").read_text()
    Gp, Fp = _python(_module(tmp_path / "tnk32.py", "tnk32_gen"), Z, R, active, True)
    err = float(np.max(np.abs(Gp - G)))
    print(f"three tanks, single precision, {'with' if dead_zone else 'without'} the bound: max |g - g_ref| = "
          f"{err:.2e} h over {len(Z)} samples")
    assert err <= SINGLE_TOL
    near = np.abs(G - 1.0) <= SINGLE_TOL
    assert np.array_equal(Fp[~near], F[~near])
    if CC is None:
        pytest.skip("no C compiler")
    Gc, Fc = _c(tmp_path, "tnk32", Z, R, active, True)
    assert np.array_equal(Gc, Gp) and np.array_equal(Fc, Fp)
    Gc, Fc = _c(tmp_path, "tnk64", Z, R, active, True)
    assert np.max(np.abs(Gc - G)) <= 1e-9 and np.array_equal(Fc, F)


@needs_cc
def test_servo_single_precision_with_the_bound(servo, tmp_path):
    """The servo with its bound in single precision: C and Python bit for bit, within SERVO_SINGLE_TOL of h of the
    double-precision monitor, the decisions identical except where the monitor's g is within that of 1."""
    m, _, f, b, test = servo
    Z = _servo_record(m)
    R, active, G, F = _case(f, test, b, Z, mask=0.5)
    emit(f, tmp_path, "srv32", envelope=b, sequential=test, precision="single")
    Gp, Fp = _python(_module(tmp_path / "srv32.py", "srv32_gen"), Z, R, active, True)
    err = float(np.max(np.abs(Gp - G)))
    print(f"servo, single precision, with the bound: max |g - g_ref| = {err:.2e} h over {len(Z)} samples")
    near = np.abs(G - 1.0) <= SERVO_SINGLE_TOL
    assert err <= SERVO_SINGLE_TOL and np.array_equal(Fp[~near], F[~near])
    Gc, Fc = _c(tmp_path, "srv32", Z, R, active, True)
    assert np.array_equal(Gc, Gp) and np.array_equal(Fc, Fp)


def test_nan_z_changes_nothing_and_nan_r_holds_its_residual(tanks, tmp_path):
    """A z holding NaN: no state changes, fired all 0, g unchanged; a NaN r[i]: residual i as it was, the others
    move on."""
    m, _, f, b, test = tanks
    emit(f, tmp_path, "tnkn", langs=("python",), envelope=b, sequential=test)
    cu = _module(tmp_path / "tnkn.py", "tnkn_gen").Cusum()
    z, r = [0.2, 0.3, 0.25, 0.04, 0.03], [0.01, -0.02, 0.03, 0.0, 0.01]
    for _ in range(50):
        cu.step(z, r)
    before = (json.dumps([cu.s, cu.x, cu.y, cu.p, cu.m]), list(cu.g))
    fired, g = cu.step([math.nan, *z[1:]], r)
    assert fired == [0] * 5 and g == before[1] and json.dumps([cu.s, cu.x, cu.y, cu.p, cu.m]) == before[0]
    x0, x1, p1 = list(cu.x[0]), list(cu.x[1]), cu.p[1]
    cu.step(z, [r[0], math.nan, *r[2:]])
    assert cu.x[1] == x1 and cu.p[1] == p1 and cu.x[0] != x0


def test_refused_pairs(servo, tanks):
    """A sequential test of another filter, a bound of another filter, or an envelope that is not a
    ModelErrorBound is refused before anything is generated."""
    m, d, f, b, test = servo
    _, _, ft, bt, tt = tanks
    f2 = realize(d, params=m.nominal, Ts=2e-3)
    env = ModelErrorEnvelope(d, 1e-3, points="vertices", plant="tustin")
    cases = [
        (f, dict(sequential="cusum"), "sequential must be a CusumTest of this filter, got str"),
        (f, dict(sequential=tt), r"the sequential test is for 5 residuals at Ts = 0.5 s; the filter has 3 at 0.001 s"),
        (f2, dict(sequential=test), r"the sequential test is for 3 residuals at Ts = 0.001 s; the filter has 3 at "
                                    r"0.002 s"),
        (f, dict(sequential=test, envelope=bt), r"the model-error bound is for signals \['h1'"),
        (ft, dict(sequential=tt, envelope=b), r"the model-error bound is for signals \['y1', 'y2', 'u'\]"),
        (f, dict(sequential=test, envelope=env, thresholds=[1.0, 1.0, 1.0]),
         "a sequential test takes a ModelErrorBound or none as envelope .* got ModelErrorEnvelope"),
        (f, dict(sequential=test, envelope=[1.0, 1.0, 1.0]), "takes a ModelErrorBound or none as envelope"),
        (f, dict(sequential=CusumTest(f, m.noise, hours=1.0, window=20)), "holds the CUSUM alone; this test has a "
                                                                          "GLR window of 20 samples"),
        (f, dict(sequential=CusumTest(f, m.noise, hours=1.0, nuisance=64)), "holds the CUSUM alone; this test has "
                                                                            "nuisance GLR windows of up to 64"),
    ]
    for filt, kw, match in cases:
        with pytest.raises(CodegenError, match=match):
            generated_files(filt, "x", **kw)
    b2 = ModelErrorBound(design_structured_residuals(m, normalize="paper"), 2e-3, plant="tustin")
    with pytest.raises(CodegenError, match=r"computed for Ts = 0.002 s, the filter has 0.001 s"):
        generated_files(f, "x", sequential=test, envelope=b2)
    with pytest.raises(CodegenError, match="an envelope needs the noise thresholds"):
        generated_files(f, "x", envelope=b)                     # without a sequential test: refused
    files = generated_files(f, "x", langs=("c",), sequential=test, envelope=b)   # the bound as dead zone only
    assert "x_cusum" in files["x.c"] and "x_thresholds" not in files["x.c"]


if __name__ == "__main__":      # pragma: no cover
    sys.exit(pytest.main([__file__, "-q", "-s"]))
