"""Achievable structures: all patterns of an 8-fault, 4-output model with process faults, by ranks,
against the baseline of one design call per candidate pattern (255 of them) in the same run."""

from __future__ import annotations

import itertools
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fdi_symbolic import TransferMatrixModel, design_structured_residuals  # noqa: E402
from fdi_symbolic.errors import DesignError  # noqa: E402
from fdi_symbolic.structures import achievable_structures  # noqa: E402


def _model():
    G = [["1/(s+1)", "1/(s+2)"], ["2/(s+3)", "1/(s+1)"], ["1/(s+2)", "3/(s+4)"], ["1/(s+5)", "1/(s+3)"]]
    m = TransferMatrixModel.from_strings(G)
    s = m.s
    faults = {f: f for f in ("f_y1", "f_y2", "f_y3", "f_y4", "f_u1", "f_u2")}
    faults.update({"leak": [1 / (s + 1), 1, 0, 0], "clog": [0, 0, 1 / (s + 2), 1]})
    return m, faults


def run() -> list[str]:
    m, faults = _model()
    t = time.perf_counter()
    table = achievable_structures(m, faults=faults)
    ours = time.perf_counter() - t
    names = list(faults)
    t = time.perf_counter()
    ok = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for p in itertools.product((0, 1), repeat=len(names)):
            if not any(p):
                continue
            try:
                design_structured_residuals(m, faults=faults, structure=[list(p)], poles=-2)
                ok += 1
            except DesignError:
                pass
    base = time.perf_counter() - t
    lines = ["## Achievable structures (8 faults incl. 2 process faults, 4 outputs, 2 inputs: 255 patterns)", "",
             "| method | achievable rows | wall [s] | ratio | target |", "|---|---|---|---|---|",
             f"| achievable_structures (ranks, then least orders) | {len(table.rows)} | {ours:.2f} | 1.00 | "
             f"<= 1 s: {'met' if ours <= 1 else 'MISSED'} |",
             f"| baseline: one design call per pattern | {ok} | {base:.2f} | {base / ours:.1f} | |"]
    for line in lines[-2:]:
        print(line, flush=True)
    return lines


if __name__ == "__main__":
    print("\n".join(run()))
