"""``make demo``: the six methods and the uniform floor compared on one small walker dataset.

The demo grid (``zsrl_bench/launch/grids/demo.yaml``) collects a small RND walker dataset
(URLB's RND collector with the ``cpu`` preset; cached: a second demo reuses it), trains FB,
VCFB, MCFB, SF-LAP, HILP and BREEZE with their ``demo`` presets (smaller networks and batch, and
a few thousand updates instead of the paper's 1M) plus the uniform-random floor, two seeds each,
through the local launcher, then builds the report from the run records and prints the
method-by-task tables (methods as columns, as the paper's Table 1), the aggregate IQM with 95 %
CIs, each method's margin over the floor, and the path of the one-page report.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

from zsrl_bench.cli.grid_commands import GridConfig, ReportConfig, run_grid, run_report
from zsrl_bench.core.paths import results_root
from zsrl_bench.launch.grid import load_grid

DEMO_REPS = 2000  # bootstrap replications: enough for a demo, 50,000 for real reports
FLOOR = "uniform"


def _say(message: str) -> None:
    print(f"[demo] {message}", file=sys.stderr, flush=True)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def floor_margins(tables: Path, protocol: str) -> dict[str, float]:
    """Each method's domain score minus the floor's, from the report's domain table."""
    rows = _rows(tables / f"domains_full_{protocol}.csv")
    score = {r["method"]: float(r["mean"]) for r in rows}
    if FLOOR not in score:
        return {}
    return {m: s - score[FLOOR] for m, s in score.items() if m != FLOOR}


def aggregate_lines(tables: Path) -> list[str]:
    """The aggregate IQM (normalised by the domain's max return) with 95 % CIs, per method."""
    lines = []
    for row in _rows(tables / "aggregate_iqm_full.csv"):
        lines.append(f"  {row['protocol']:<5s} {row['method']:<8s} IQM {float(row['iqm']):.3f} "
                     f"[{float(row['ci_low']):.3f}, {float(row['ci_high']):.3f}] "
                     f"({row['runs']} runs x {row['tasks']} tasks)")
    return lines


def main() -> int:
    began = time.perf_counter()
    spec = load_grid("demo")
    steps = {m: spec.method_train.get(m, {}).get("steps", spec.train["steps"])
             for m in spec.methods}
    _say(f"{len(spec.methods) - 1} methods and the {FLOOR} floor on local {spec.domains[0]}/"
         f"{spec.datasets[0]} ({spec.collect.episodes} episodes, collected here), seeds "
         f"{spec.seeds}; updates per method {steps}, preset={spec.train['preset']}: NOT the "
         f"paper's settings (1M updates at batch 512 with the paper's networks)")
    run_grid(GridConfig(grid="demo"))
    run_report(ReportConfig(grid="demo", reps=DEMO_REPS))
    out = results_root() / "reports" / "demo"
    tables = out / "tables"
    for name in ("tasks_full_best.md", "tasks_full_last.md"):
        if (tables / name).is_file():
            print((tables / name).read_text())
    print("Aggregate IQM of return / 1000 with 95 % stratified-bootstrap CIs:")
    print("\n".join(aggregate_lines(tables)))
    for protocol in ("best", "last"):
        margins = floor_margins(tables, protocol)
        text = ", ".join(f"{m} {v:+.0f}" for m, v in margins.items())
        above = sum(v > 0 for v in margins.values())
        print(f"domain score minus the {FLOOR} floor ({protocol}): {text} "
              f"({above}/{len(margins)} above the floor)")
    _say(f"done in {time.perf_counter() - began:.0f} s; one-page report: {out / 'report.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
