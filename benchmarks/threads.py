"""Two training processes at once: torch's default threads against ``threads=1``; prints JSON.

    python benchmarks/threads.py [processes=2] [steps=600] [preset=demo] [algorithm=fb]

Each case starts ``processes`` ``zsrl train`` runs together (FB on a small random walker
dataset collected into a temporary folder; evaluation only at the end, which is not timed) and
reads each run's updates/s from its train.csv: one process alone (torch's default threads: all
cores), ``processes`` at once with the default (each sizes its threads to every core, so they
oversubscribe the machine and OpenMP's spinning threads wait on each other), and ``processes``
at once with ``threads=1`` (what ``zsrl grid`` gives each of its workers on a machine with as
many cores). Every run records its thread count (``meta.json`` ``torch_threads``), printed
beside its speed.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import run_script  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.core.config import parse  # noqa: E402


@dataclass
class ThreadsConfig:
    processes: int = 2  # training processes started together
    steps: int = 600  # updates per run (rows every steps/4)
    preset: str = "demo"  # the method preset of the runs
    algorithm: str = "fb"


def _train(root: Path, cfg: ThreadsConfig, seed: int, threads: int | None) -> subprocess.Popen:
    args = [sys.executable, "-m", "zsrl_bench.cli", "train", f"algorithm={cfg.algorithm}",
            "domain=walker", "dataset=random", "source=local", f"seed={seed}",
            f"steps={cfg.steps}", f"eval_every={cfg.steps}", "eval_episodes=1", "tasks=[stand]",
            f"log_every={max(cfg.steps // 4, 1)}", f"preset={cfg.preset}", "progress=false",
            "reward_set_size=2000",
            f"data_root={root / 'data'}", f"run_dir={root / 'runs' / f'{seed}-{threads}'}"]
    if threads:
        args.append(f"threads={threads}")
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _speed(run_dir: Path) -> dict[str, Any]:
    """Updates/s of a run (the mean of its train.csv rows but the first, which holds start-up)
    and its recorded thread count."""
    with (run_dir / "train.csv").open() as f:
        rows = [float(r["updates_per_s"]) for r in csv.DictReader(f)]
    timed = rows[1:] or rows
    meta = json.loads((run_dir / "meta.json").read_text())
    return {"updates_per_s": round(sum(timed) / len(timed), 2),
            "torch_threads": meta["torch_threads"]}


def case(root: Path, cfg: ThreadsConfig, processes: int, threads: int | None,
         first_seed: int) -> list[dict[str, Any]]:
    seeds = list(range(first_seed, first_seed + processes))
    running = [_train(root, cfg, seed, threads) for seed in seeds]
    for process in running:
        _, err = process.communicate()
        if process.returncode != 0:
            raise SystemExit(f"threads benchmark: a run failed: {err.strip()[-300:]}")
    return [_speed(root / "runs" / f"{seed}-{threads}") for seed in seeds]


def main(argv: list[str]) -> int:
    cfg = parse(ThreadsConfig, argv)
    from zsrl_bench.data.collect import collect

    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        collect("walker", "random", 5, root / "data", seed=0, log=lambda _: None)
        out = {"cores": os.cpu_count(), "algorithm": cfg.algorithm, "preset": cfg.preset,
               "steps": cfg.steps,
               "alone_default_threads": case(root, cfg, 1, None, 0),
               "together_default_threads": case(root, cfg, cfg.processes, None, 10),
               "together_threads_1": case(root, cfg, cfg.processes, 1, 20)}
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main, ThreadsConfig, __doc__))
