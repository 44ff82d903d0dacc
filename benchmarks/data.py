"""Data-layer throughput: collection, relabeling, loading, batch sampling; prints one JSON.

    python benchmarks/data.py [--data-dir DIR] [--load-episodes 200] [--relabel-episodes 40]

Datasets are collected under ``DIR`` (default: a temporary folder, removed afterwards) and reused
when ``DIR`` already holds them, so a second run skips the ~35 s collection of the load dataset.
Targets (checked in ``targets``): relabel >= 15k walker states/s with 2 processes, cached load of
200k transitions < 1 s, sampling a batch of 512 < 1 ms.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import OneLineParser  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.data.collect import collect  # noqa: E402
from zsrl_bench.data.dataset import OfflineDataset, load_raw  # noqa: E402
from zsrl_bench.data.exorl import buffer_dir, episode_files  # noqa: E402
from zsrl_bench.data.relabel import relabel  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402

DOMAINS = ("walker", "quadruped", "jaco")
COLLECT_EPISODES = {"walker": 2, "quadruped": 2, "jaco": 4}
RELABEL_TARGET = 15_000  # walker states/s with 2 processes
CACHED_LOAD_TARGET_S = 1.0
SAMPLE_TARGET_US = 1000.0


def bench_collect(domain: str, scratch: Path) -> dict[str, float]:
    """Env steps/s of a fresh random-policy collection (env construction included)."""
    root = scratch / f"collect_{domain}"
    shutil.rmtree(root, ignore_errors=True)
    episodes = COLLECT_EPISODES[domain]
    began = time.perf_counter()
    collect(domain, "random", episodes, root, seed=123)
    elapsed = time.perf_counter() - began
    steps = episodes * get_domain(domain).spec.episode_length
    shutil.rmtree(root, ignore_errors=True)
    return {"episodes": episodes, "env_steps": steps, "seconds": round(elapsed, 3),
            "env_steps_per_s": round(steps / elapsed, 1)}


def ensure_dataset(root: Path, domain: str, name: str, episodes: int) -> Path:
    """Collect (or complete) ``<root>/local/<domain>/<name>`` with ``episodes`` episodes."""
    return collect(domain, "random", episodes, root, seed=0, dataset=name)


def linked_subset(source: Path, target: Path, episodes: int) -> Path:
    """A dataset of the first ``episodes`` files of ``source``, as hard links (copies if needed)."""
    shutil.rmtree(target, ignore_errors=True)
    buffer = buffer_dir(target)
    buffer.mkdir(parents=True)
    for path in episode_files(source)[:episodes]:
        try:
            os.link(path, buffer / path.name)
        except OSError:
            shutil.copy2(path, buffer / path.name)
    return target


def bench_relabel(dataset: Path, domain: str) -> dict[str, object]:
    files = episode_files(dataset)
    spec = get_domain(domain).spec
    states = len(files) * (spec.episode_length + 1)
    out: dict[str, object] = {"episodes": len(files), "states": states, "tasks": len(spec.tasks)}
    for workers in (1, 2):
        shutil.rmtree(dataset / "rewards", ignore_errors=True)
        began = time.perf_counter()
        relabel(dataset, domain, spec.tasks, workers=workers)
        elapsed = time.perf_counter() - began
        out[f"states_per_s_{workers}proc"] = round(states / elapsed, 1)
        out[f"seconds_{workers}proc"] = round(elapsed, 3)
    return out


def bench_load(dataset: Path, spec) -> tuple[dict[str, object], OfflineDataset]:
    shutil.rmtree(dataset / ".cache", ignore_errors=True)
    began = time.perf_counter()
    first = load_raw(dataset, spec)
    first_s = time.perf_counter() - began
    began = time.perf_counter()
    cached = load_raw(dataset, spec)
    cached_s = time.perf_counter() - began
    assert isinstance(cached.observations, np.memmap), "second load did not use the cache"
    began = time.perf_counter()
    offline = OfflineDataset(cached)
    dataset_s = time.perf_counter() - began
    del first
    return {"episodes": cached.num_episodes, "transitions": len(offline),
            "first_load_s": round(first_s, 3), "cached_load_s": round(cached_s, 4),
            "offline_dataset_from_cache_s": round(dataset_s, 4),
            "cached_total_s": round(cached_s + dataset_s, 4)}, offline


def bench_sample(dataset: OfflineDataset, batch_size: int = 512, repeats: int = 1000
                 ) -> dict[str, float]:
    generator = torch.Generator().manual_seed(0)
    for _ in range(20):  # warm up
        dataset.sample(batch_size, generator)
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        dataset.sample(batch_size, generator)
        times.append(time.perf_counter() - began)
    times_us = np.asarray(times) * 1e6
    return {"batch_size": batch_size, "repeats": repeats,
            "median_us": round(statistics.median(times_us.tolist()), 1),
            "p90_us": round(float(np.percentile(times_us, 90)), 1)}


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="where to collect/reuse the benchmark datasets (default: temp dir)")
    parser.add_argument("--load-episodes", type=int, default=200)
    parser.add_argument("--relabel-episodes", type=int, default=40,
                        help="walker and quadruped episodes to relabel (jaco: 4x, 250 steps)")
    args = parser.parse_args(argv)
    temporary = args.data_dir is None
    root = Path(tempfile.mkdtemp(prefix="zsrl_bench_data_")) if temporary else args.data_dir
    root.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    result: dict[str, object] = {
        "host": {"cpus": os.cpu_count(), "python": platform.python_version(),
                 "numpy": np.__version__, "torch": torch.__version__,
                 "mujoco": mujoco.__version__, "torch_threads": torch.get_num_threads()},
    }
    try:
        result["collect"] = {d: bench_collect(d, root / "scratch") for d in DOMAINS}

        walker_full = ensure_dataset(root, "walker", "bench_load", args.load_episodes)
        relabel_sets = {
            "walker": linked_subset(walker_full, root / "local" / "walker" / "bench_relabel",
                                    min(args.relabel_episodes, args.load_episodes)),
            "quadruped": ensure_dataset(root, "quadruped", "bench_relabel",
                                        args.relabel_episodes // 2),
            "jaco": ensure_dataset(root, "jaco", "bench_relabel", args.relabel_episodes),
        }
        result["relabel"] = {d: bench_relabel(relabel_sets[d], d) for d in DOMAINS}

        load, offline = bench_load(walker_full, get_domain("walker").spec)
        result["load_walker"] = load
        result["sample"] = bench_sample(offline)

        relabel_2 = result["relabel"]["walker"]["states_per_s_2proc"]  # type: ignore[index]
        result["targets"] = {
            "relabel_walker_2proc_ge_15k_states_per_s": relabel_2 >= RELABEL_TARGET,
            "cached_load_lt_1s": load["cached_total_s"] < CACHED_LOAD_TARGET_S,
            "sample_batch_lt_1ms": result["sample"]["median_us"] < SAMPLE_TARGET_US,
        }
    finally:
        if temporary:
            shutil.rmtree(root, ignore_errors=True)
        else:
            shutil.rmtree(root / "scratch", ignore_errors=True)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
