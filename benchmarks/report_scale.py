"""Report at paper scale: writes a synthetic full grid, times ``build_report``; prints one JSON.

    python benchmarks/report_scale.py [--dir DIR] [--reps 2000] [--seeds 5] [--evals 100]

The grid is the paper's Table 1: 6 methods x 3 domains x 4 datasets x 5 seeds = 360 runs, each
with 4 tasks x 100 evaluations x 10 episodes (1.44M returns), written by tests/synthetic_runs.py
(diagnostics at the last evaluation only, for the FB family). The bootstrap uses ``--reps``
(default 2000, not the 50000 of a real report: the aggregate-IQM CIs cost ~140 us per rep and
method and protocol with rliable 1.2.0). Target: the report in under a minute.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import OneLineParser  # noqa: E402 (benchmarks/ is the script's folder)

from analysis.report import build_report  # noqa: E402
from tests.synthetic_runs import write_grid  # noqa: E402

METHODS = ("sf_lap", "fb", "vcfb", "mcfb", "hilp", "breeze")
DOMAINS = ("walker", "quadruped", "jaco")
DATASETS = ("rnd", "aps", "proto", "diayn")
TARGET_S = 60.0


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default=None, help="results root (default: a temp dir, removed)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap reps")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--evals", type=int, default=100, help="evaluations per run")
    args = parser.parse_args()
    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="zsrl_report_"))
    try:
        eval_steps = [10_000 * (i + 1) for i in range(args.evals)]
        tick = time.perf_counter()
        if not (root / "runs").is_dir():
            write_grid(root, METHODS, DOMAINS, DATASETS, range(args.seeds), eval_steps,
                       final=False)
        write_s = time.perf_counter() - tick
        tick, cpu = time.perf_counter(), time.process_time()
        result = build_report(root, "paper_scale", reps=args.reps, progress=True)
        report_s, report_cpu_s = time.perf_counter() - tick, time.process_time() - cpu
        runs = result["runs"]
        print(json.dumps({
            "runs": len(runs), "returns": int((runs["evals"] * 4 * 10).sum()),
            "reps": args.reps, "curve_reps": min(args.reps, 2000),
            "write_grid_s": round(write_s, 2), "report_s": round(report_s, 2),
            "report_cpu_s": round(report_cpu_s, 2),
            "report_stages_s": {k: round(v, 2) for k, v in result["timings"].items()},
            "files": len(result["files"]), "target_s": TARGET_S, "ok": report_s < TARGET_S,
            "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "load_1m_after": round(os.getloadavg()[0], 2),
            "python": platform.python_version()}, indent=2))
    finally:
        if not args.dir:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
