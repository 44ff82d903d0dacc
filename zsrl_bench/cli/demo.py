"""``make demo``: the demo grid end to end on this machine, then its report.

The demo grid (``zsrl_bench/launch/grids/demo.yaml``) collects a small random-policy walker
dataset, trains FB with the ``demo`` preset (smaller networks and batch than the paper; the
output says so) for two seeds through the local launcher, and builds the report (tables and
figures) from the run records. Paper settings are the defaults of ``zsrl train`` and the paper
grids.
"""

from __future__ import annotations

import sys
import time

from zsrl_bench.cli.grid_commands import GridConfig, ReportConfig, run_grid, run_report
from zsrl_bench.core.paths import results_root
from zsrl_bench.launch.grid import load_grid

DEMO_REPS = 2000  # bootstrap replications: enough for a demo, 50,000 for real reports


def main() -> int:
    began = time.perf_counter()
    spec = load_grid("demo")
    print(f"[demo] grid demo: {spec.methods} on {spec.domains} x {spec.datasets}, seeds "
          f"{spec.seeds}, {spec.train['steps']} updates each with preset={spec.train['preset']} "
          "(smaller nets and batch than the paper's 1M updates at batch 512)", file=sys.stderr)
    run_grid(GridConfig(grid="demo"))
    run_report(ReportConfig(grid="demo", reps=DEMO_REPS))
    tables = results_root() / "reports" / "demo" / "tables"
    for name in ("tasks_full_best.md", "tasks_full_last.md"):
        if (tables / name).is_file():
            print((tables / name).read_text())
    print(f"[demo] done in {time.perf_counter() - began:.0f} s; report: "
          f"{results_root() / 'reports' / 'demo'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
