"""Report at paper scale: writes a synthetic full grid, times ``build_report``; prints one JSON.

    python benchmarks/report_scale.py [--dir DIR] [--reps 50000] [--seeds 5] [--evals 100]

The grid is the paper's Table 1: 6 methods x 3 domains x 4 datasets x 5 seeds = 360 runs, each
with 4 tasks x 100 evaluations x 10 episodes (1.44M returns), written by tests/synthetic_runs.py
(diagnostics at the last evaluation only, for the FB family). The bootstrap uses ``--reps``
(default 50000, a real report's; profiles and probability of improvement min(reps, 2000)).
``bootstrap_s`` is the time inside ``analysis.scores``' three CI functions (aggregate IQM,
profiles, probability of improvement: the vectorised stratified bootstrap and their point
estimates), ``rest_s`` the report's other seconds. Target: the report in under a minute."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import OneLineParser  # noqa: E402 (benchmarks/ is the script's folder)

from analysis import scores  # noqa: E402
from analysis.report import build_report  # noqa: E402
from tests.synthetic_runs import write_grid  # noqa: E402

METHODS = ("sf_lap", "fb", "vcfb", "mcfb", "hilp", "breeze")
DOMAINS = ("walker", "quadruped", "jaco")
DATASETS = ("rnd", "aps", "proto", "diayn")
TARGET_S = 60.0
TIMED = ("aggregate_iqm", "performance_profiles", "probability_of_improvement")


@contextlib.contextmanager
def timed_bootstrap() -> Iterator[dict[str, float]]:
    """Time every call of ``scores``' CI functions (build_report calls them through the module):
    yields {name: seconds}, filled as the report runs."""
    spent = dict.fromkeys(TIMED, 0.0)
    originals = {name: getattr(scores, name) for name in TIMED}

    def wrap(name: str, func: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            tick = time.perf_counter()
            try:
                return func(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - tick
        return timed

    for name, func in originals.items():
        setattr(scores, name, wrap(name, func))
    try:
        yield spent
    finally:
        for name, func in originals.items():
            setattr(scores, name, func)


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default=None, help="results root (default: a temp dir, removed)")
    parser.add_argument("--reps", type=int, default=50_000, help="bootstrap reps")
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
        load_before = os.getloadavg()[0]
        tick, cpu = time.perf_counter(), time.process_time()
        with timed_bootstrap() as spent:
            result = build_report(root, "paper_scale", reps=args.reps, progress=True)
        report_s, report_cpu_s = time.perf_counter() - tick, time.process_time() - cpu
        bootstrap_s = sum(spent.values())
        runs = result["runs"]
        print(json.dumps({
            "runs": len(runs), "returns": int((runs["evals"] * 4 * 10).sum()),
            "reps": args.reps, "curve_reps": min(args.reps, 2000),
            "write_grid_s": round(write_s, 2), "report_s": round(report_s, 2),
            "report_cpu_s": round(report_cpu_s, 2),
            "bootstrap_s": round(bootstrap_s, 2), "rest_s": round(report_s - bootstrap_s, 2),
            "bootstrap_by_function_s": {k: round(v, 2) for k, v in spent.items()},
            "report_stages_s": {k: round(v, 2) for k, v in result["timings"].items()},
            "files": len(result["files"]), "target_s": TARGET_S, "ok": report_s < TARGET_S,
            "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "load_1m_before": round(load_before, 2),
            "load_1m_after": round(os.getloadavg()[0], 2),
            "python": platform.python_version()}, indent=2))
    finally:
        if not args.dir:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
