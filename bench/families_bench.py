"""The whole design on plant families it was not tuned on, each as a ratio to the paper's servo design in the same
run (``make bench``; a table in bench/results.md).

Families (symbolic parameters declared positive):

* row x column: ``K_ij / ((a_i s + 1)(b_j s + 1))``, a time constant per output and per input;
* shared gains: ``c_i k_j / (T_j s + 1)``;
* second order: ``K_ij / (s^2 + 2 z_i w_i s + w_i^2)``, a mode per output;
* non-monic numeric: ``k / (a s + b)`` with ``k``, ``a``, ``b`` from 1 to 9 (one root in several forms).
"""

from __future__ import annotations

import multiprocessing
import random
import time
import warnings
from pathlib import Path

import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals

ROOT = Path(__file__).resolve().parent.parent
s = sp.Symbol("s")
#: a design that takes longer is stopped and reported as such
LIMIT_S = 90.0
#: the targets of the whole design [s]: every symbolic family, and the numeric non-monic plants
TARGETS = {(3, 2): 0.5, (4, 2): 2.0, (6, 3): 30.0}
NUMERIC_TARGETS = {(10, 5): 2.0}


def _p(name: str) -> sp.Symbol:
    return sp.Symbol(name, positive=True)


def row_column(ny: int, nu: int) -> TransferMatrixModel:
    G = sp.Matrix(ny, nu, lambda i, j: _p(f"K{i + 1}{j + 1}") / ((_p(f"a{i + 1}") * s + 1) * (_p(f"b{j + 1}") * s + 1)))
    return TransferMatrixModel(G, name="row_column")


def shared_gains(ny: int, nu: int) -> TransferMatrixModel:
    G = sp.Matrix(ny, nu, lambda i, j: _p(f"c{i + 1}") * _p(f"k{j + 1}") / (_p(f"T{j + 1}") * s + 1))
    return TransferMatrixModel(G, name="shared_gains")


def second_order(ny: int, nu: int) -> TransferMatrixModel:
    G = sp.Matrix(ny, nu, lambda i, j: _p(f"K{i + 1}{j + 1}")
                  / (s**2 + 2 * _p(f"z{i + 1}") * _p(f"w{i + 1}") * s + _p(f"w{i + 1}") ** 2))
    return TransferMatrixModel(G, name="second_order")


def nonmonic_numeric(ny: int, nu: int, seed: int = 0) -> TransferMatrixModel:
    """``k / (a s + b)`` with ``k``, ``a``, ``b`` from 1 to 9: non-monic, and roots met in several forms (``s + 1``
    beside ``2 s + 2``), the plants that crashed the design."""
    rng = random.Random(seed)
    G = sp.Matrix(ny, nu, lambda i, j: sp.Integer(rng.randint(1, 9)) / (rng.randint(1, 9) * s + rng.randint(1, 9)))
    return TransferMatrixModel(G, name="nonmonic")


def servo() -> TransferMatrixModel:
    return TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")


def _child(build, args, repeat, conn) -> None:
    warnings.simplefilter("ignore")
    model = build(*args)
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        d = design_structured_residuals(model, progress=False)
        d.signature  # noqa: B018
        best = min(best, time.perf_counter() - t)
    proven = None not in d.least_orders and d.orders == d.least_orders
    conn.send((best, len(d.residuals), max(d.orders), "yes" if proven else "no"))


def timed_design(build, args=(), repeat: int = 3):
    """(best wall time, residuals, max order, least order proven) of the default design in a child process; None
    when it passes LIMIT_S."""
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(build, args, repeat, send))
    p.start()
    if recv.poll(LIMIT_S * repeat):
        out = recv.recv()
        p.join()
        return out
    p.terminate()
    p.join()
    return None


def run() -> list[str]:
    """The table's lines."""
    base = timed_design(servo, (), 5)
    base_t = base[0] if base else float("nan")
    rows = []
    cases = [("row x column K_ij/((a_i s+1)(b_j s+1))", row_column, TARGETS),
             ("shared gains c_i k_j/(T_j s+1)", shared_gains, TARGETS),
             ("second order K_ij/(s^2+2 z_i w_i s+w_i^2)", second_order, TARGETS),
             ("non-monic numeric k/(a s+b)", nonmonic_numeric, NUMERIC_TARGETS)]
    for name, build, targets in cases:
        sizes = [(3, 2), (4, 2), (6, 3)] + ([(10, 5)] if build is nonmonic_numeric else [])
        for ny, nu in sizes:
            r = timed_design(build, (ny, nu), 3 if ny * nu <= 8 else 1)
            target = targets.get((ny, nu))
            if r is None:
                rows.append((name, f"{ny}x{nu}", "-", "-", "-", f"> {LIMIT_S:.0f} s (stopped)", "-",
                             f"<= {target:g} s MISSED" if target else ""))
            else:
                t, nres, order, proven = r
                ok = "" if target is None else f"<= {target:g} s {'met' if t <= target else 'MISSED'}"
                rows.append((name, f"{ny}x{nu}", nres, order, proven, f"{t:.3f}", f"{t / base_t:.0f}x", ok))
            print(rows[-1], flush=True)
    lines = [
        "## Design on families it was not tuned on (`bench/families_bench.py`)",
        "",
        f"The default design (`design_structured_residuals(model)`), best of 3 runs (1 for 6x3 and larger) in a child "
        f"process stopped after {LIMIT_S:.0f} s; ratio = its time / the paper's servo design in the same run "
        f"({base_t * 1e3:.1f} ms, default options, best of 5).  Least order: every residual of the proven least order.",
        "",
        "| family | size | residuals | max filter order | least order | whole design [s] | ratio to the servo | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return lines


if __name__ == "__main__":
    print("\n".join(run()))
