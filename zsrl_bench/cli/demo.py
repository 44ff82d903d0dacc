"""``make demo``: the six methods and the uniform floor compared on one small cartpole dataset.

The demo grid (``zsrl_bench/launch/grids/demo.yaml``) collects a small random-policy cartpole
dataset (seconds; cached: a second demo reuses it), trains FB, VCFB, MCFB, SF-LAP, HILP and
BREEZE with small presets (smaller networks and batch, and 450 to 1500 updates instead of
the paper's 1M) plus the uniform-random floor, two seeds each, through the local
launcher, then builds the report from the run records and prints the method-by-task tables
(methods as columns, as the paper's Table 1), the aggregate IQM with 95 % CIs, each method's
IQM margin over the floor and whether their CIs are apart, and the path of the one-page report.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

from zsrl_bench.cli.grid_commands import GridConfig, ReportConfig, run_grid, run_report
from zsrl_bench.core.domains import best_return
from zsrl_bench.core.paths import results_root
from zsrl_bench.launch.grid import load_grid

DEMO_REPS = 50_000  # bootstrap replications: the report's default (seconds, vectorised)


def floor_of(methods: list[str]) -> str:
    """The demo grid's floor: its method registered with ``floor=True`` (learns nothing)."""
    from zsrl_bench.agents import registry  # the methods: the demo trains them anyway

    floors = [m for m in methods if registry.get(m).floor]
    if len(floors) != 1:
        raise ValueError(f"the demo grid needs exactly one floor method, has {floors}")
    return floors[0]


def _say(message: str) -> None:
    print(f"[demo] {message}", file=sys.stderr, flush=True)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def floor_margins(tables: Path, protocol: str, floor_method: str
                  ) -> dict[str, tuple[float, bool]]:
    """Each method's aggregate IQM minus the floor's, and whether the method's 95 % CI lies
    above the floor's (clear of it beyond the seed and task spread the bootstrap resamples),
    from the report's aggregate table: {method: (margin, clear)}."""
    rows = [r for r in _rows(tables / "aggregate_iqm_full.csv") if r["protocol"] == protocol]
    by_method = {r["method"]: r for r in rows}
    floor = by_method.get(floor_method)
    if floor is None:
        return {}
    return {m: (float(r["iqm"]) - float(floor["iqm"]),
                float(r["ci_low"]) > float(floor["ci_high"]))
            for m, r in by_method.items() if m != floor_method}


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
    floor = floor_of(list(spec.methods))
    _say(f"{len(spec.methods) - 1} methods and the {floor} floor on local {spec.domains[0]}/"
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
    print(f"Aggregate IQM of return / {best_return(spec.domains[0]):g} with 95 % "
          f"stratified-bootstrap CIs:")
    print("\n".join(aggregate_lines(tables)))
    for protocol in ("best", "last"):
        margins = floor_margins(tables, protocol, floor)
        text = ", ".join(f"{m} {v:+.3f}{'' if clear else ' (CIs overlap)'}"
                         for m, (v, clear) in margins.items())
        clear = sum(c for _, c in margins.values())
        print(f"aggregate IQM minus the {floor} floor ({protocol}): {text} "
              f"({clear}/{len(margins)} with 95 % CIs above the floor's)")
    _say(f"done in {time.perf_counter() - began:.0f} s; one-page report: {out / 'report.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
