"""Benchmarks: ``make bench`` writes bench/results.md.

Design of structured residuals for growing models, numeric and symbolic, with the
sympy ``Matrix.nullspace`` of the same blind columns as the baseline in the same run.
"""

from __future__ import annotations

import multiprocessing
import platform
import random
import sys
import time
import warnings
from pathlib import Path

import sympy as sp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from fdi_symbolic import TransferMatrixModel, design_structured_residuals  # noqa: E402
from fdi_symbolic.files import write_file  # noqa: E402
from fdi_symbolic.polyalg import RationalAlgebra  # noqa: E402

warnings.simplefilter("ignore")
OUT = ROOT / "bench" / "results.md"
s = sp.Symbol("s")


def numeric_model(ny: int, nu: int, seed: int = 0) -> TransferMatrixModel:
    rng = random.Random(seed)
    G = [[sp.Integer(rng.randint(1, 9)) / (s + rng.randint(1, 40)) for _ in range(nu)] for _ in range(ny)]
    return TransferMatrixModel(G)


def symbolic_model(ny: int, nu: int) -> TransferMatrixModel:
    names = [f"{c}{i}{j}" for c in "KT" for i in range(1, ny + 1) for j in range(1, nu + 1)]
    G = [[f"K{i}{j}/(T{i}{j}*s + 1)" for j in range(1, nu + 1)] for i in range(1, ny + 1)]
    return TransferMatrixModel.from_strings(G, positive=names)


def _sympy_nullspace(G: sp.Matrix) -> None:
    nu = G.shape[1]
    sp.Matrix.vstack(G, sp.eye(nu)).T.nullspace()


def timed(target, args, limit_s: float = 20.0) -> float | None:
    """Wall time of ``target(*args)`` in a child process, None when it passes *limit_s*."""
    ctx = multiprocessing.get_context("fork")
    p = ctx.Process(target=target, args=args)
    t = time.perf_counter()
    p.start()
    p.join(limit_s)
    if p.is_alive():
        p.terminate()
        p.join()
        return None
    return time.perf_counter() - t


#: a whole design that takes longer is stopped and reported as such
DESIGN_LIMIT_S = 60.0


def _design_child(model, kw, repeat, conn) -> None:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        d = design_structured_residuals(model, **kw)
        d.signature  # noqa: B018
        best = min(best, time.perf_counter() - t)
    proven = None not in d.least_orders and (kw.get("normalize") == "paper" or d.orders == d.least_orders)
    conn.send((best, (len(d.residuals), max(d.orders), "yes" if proven else "no")))


def _design_timed(model, kw, repeat):
    """(best wall time of *repeat* designs, (residuals, max order)) from a child process; (None, None) when it
    passes DESIGN_LIMIT_S."""
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_design_child, args=(model, kw, repeat, send))
    p.start()
    if recv.poll(DESIGN_LIMIT_S * repeat):
        best, info = recv.recv()
        p.join()
        return best, info
    p.terminate()
    p.join()
    return None, None


def _ours_nullspace(model: TransferMatrixModel) -> None:
    """Our minimal polynomial basis of the left null space of [G; I] (DomainMatrix, exact)."""
    alg = RationalAlgebra(model.s, model.parameters)
    ny, nu = model.shape
    cols = []
    for j in range(nu):
        col = [alg.to_field(model.G[i, j]) for i in range(ny)] + [alg.one if k == j else alg.zero for k in range(nu)]
        cols.append(alg.clear_column(col))
    alg.left_minimal_basis(cols, ny + nu)


def main() -> None:
    rows = []
    servo = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    # targets in seconds (whole design, this 2-core machine)
    cases = [("paper servo (symbolic)", servo, dict(normalize="paper"), 0.03)]
    numeric_targets = {(10, 5): 2.0, (40, 1): 5.0}
    for ny, nu in [(2, 1), (3, 2), (4, 2), (6, 3), (8, 4), (10, 5), (40, 1)]:
        cases.append((f"{ny}x{nu} numeric", numeric_model(ny, nu), dict(poles=-1), numeric_targets.get((ny, nu))))
    symbolic_targets = {(3, 2): 0.5, (4, 2): 2.0, (5, 2): 5.0, (6, 3): 30.0}
    for ny, nu in [(2, 1), (3, 2), (4, 2), (5, 2), (6, 3)]:
        cases.append((f"{ny}x{nu} symbolic K,T per entry", symbolic_model(ny, nu), {}, symbolic_targets.get((ny, nu))))
    for name, model, kw, target in cases:
        # the whole design in a child process, stopped after DESIGN_LIMIT_S: a case that has grown slow must not
        # stop the other benchmarks
        t, d = _design_timed(model, kw, 3 if model.ny <= 6 and len(model.parameters) < 30 else 1)
        ours = timed(_ours_nullspace, (model,))
        base = timed(_sympy_nullspace, (sp.Matrix(model.G),))
        if ours and base:
            ratio = f"{base / ours:.1f}x"
        elif ours:
            ratio = f"> {20.0 / ours:.0f}x"
        else:
            ratio = "-"
        ok = "" if target is None else ("met" if t is not None and t <= target else "MISSED")
        stopped = "> 20000 (stopped)"
        whole = f"{t * 1e3:.1f}" if t is not None else f"> {DESIGN_LIMIT_S * 1e3:.0f} (stopped)"
        info = d if d else ("-", "-", "-")
        rows.append((name, *info, whole, f"{ours * 1e3:.0f}" if ours else stopped,
                     f"{base * 1e3:.0f}" if base else stopped, ratio,
                     f"<= {target * 1e3:.0f} ms {ok}" if target else ""))
        print(rows[-1], flush=True)
    lines = [
        "# Benchmarks",
        "",
        f"Machine: {platform.machine()}, Python {platform.python_version()}, sympy {sp.__version__}.",
        "",
        "## Design (`design_structured_residuals`: minimal basis, properness, signature)",
        "",
        "Whole design: best of 3 runs (1 for 8x4 and larger and for 6x3 symbolic), in a child process stopped after",
        "60 s per run.  Least order: every residual of the proven least order (`least_orders`, the filter built has",
        "it; the paper's rows keep their own orders).",
        "Null space alone: the left null space of [G; I]",
        "(every residual generator), ours = minimal polynomial basis with DomainMatrix, baseline = sympy",
        "`Matrix.nullspace` in the same run, each in a child process (stopped after 20 s, wall time including",
        "the fork); ratio = baseline / ours.",
        "",
        "| model | residuals | max filter order | least order | whole design [ms] | null space, ours [ms] | null "
        "space, Matrix.nullspace [ms] | ratio | target (whole design) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    import families_bench  # bench/families_bench.py: the design on families it was not tuned on

    lines += [""] + families_bench.run()
    import filters  # bench/filters.py: the residual-filter speed table

    lines += [""] + filters.run()
    lines += [""] + filters.run_cusum()
    import runtime_bench  # bench/runtime_bench.py: simulator and monitor speed

    lines += [""] + runtime_bench.run()
    import structures_bench  # bench/structures_bench.py: achievable structures against one design per pattern

    lines += [""] + structures_bench.run()
    import campaign_bench  # bench/campaign_bench.py: 1000-run campaign on all cores

    lines += [""] + campaign_bench.run()
    write_file(OUT, "\n".join(lines) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
