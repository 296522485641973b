"""Campaign speed: 1,000 runs of 30 s at Ts = 1 ms (3e7 samples) on all cores, every scheme.

Targets: the three schemes (hardware+model with its fixed thresholds, the model bank, triplex voting) in
under 15 s; with hardware+model's robust evaluations as well, under 120 s."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fdi_symbolic.servo.campaign import run_campaign  # noqa: E402


def run(runs: int = 1000) -> list[str]:
    lines = ["## Comparison campaign (`run_campaign`, default scenarios, 3 schemes per run)", "",
             "| evaluations of hardware+model | runs | cores | wall [s] | runs/s | simulated samples/s | ratio | target |",
             "|---|---|---|---|---|---|---|---|"]
    base = None
    for evaluations in (("fixed",), ("fixed", "fixed-robust", "adaptive")):
        t = time.perf_counter()
        res = run_campaign(runs=runs, progress=False, evaluations=evaluations)
        wall = time.perf_counter() - t
        n = len(res.runs[["scenario", "run"]].drop_duplicates())
        samples = n * 30_000
        base = base or wall
        limit = 15 if evaluations == ("fixed",) else 120
        ok = "met" if (runs < 1000 or wall < limit) else "MISSED"
        lines.append(f"| {', '.join(evaluations)} | {n} | {os.cpu_count()} | {wall:.1f} | {n / wall:.1f} | "
                     f"{samples / wall:,.0f} | {wall / base:.2f} | 1000 runs < {limit} s: {ok} |")
        print(lines[-1], flush=True)
    return lines


if __name__ == "__main__":
    print("\n".join(run(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)))
