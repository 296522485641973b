"""Campaign speed (issue 5): 1,000 runs of 30 s at Ts = 1 ms (3e7 samples) on all cores, every scheme."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fdi_symbolic.evaluate import run_campaign  # noqa: E402


def run(runs: int = 1000) -> list[str]:
    t = time.perf_counter()
    res = run_campaign(runs=runs, progress=False)
    wall = time.perf_counter() - t
    n = int(res.summary["runs"].sum()) // len(res.meta["schemes"])
    samples = n * 30_000
    ok = "met" if (runs < 1000 or wall < 120) else "MISSED"
    lines = ["## Comparison campaign (`run_campaign`, default scenarios, 3 schemes per run)", "",
             "| runs | cores | wall [s] | runs/s | simulated samples/s | target |", "|---|---|---|---|---|---|",
             f"| {n} | {os.cpu_count()} | {wall:.1f} | {n / wall:.1f} | {samples / wall:,.0f} | "
             f"1000 runs < 120 s: {ok} |"]
    print(lines[-1], flush=True)
    return lines


if __name__ == "__main__":
    print("\n".join(run(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)))
