"""The data layer at the paper's dataset sizes; prints one JSON object.

    python benchmarks/scale.py [sizes=[1000000,10000000]] [domains=[walker,quadruped]]
        [keep=false] [root=<folder>] [batches=200]

For each domain and size, writes a synthetic ExORL-format dataset (random arrays of the right
shapes and dtypes, episodes of 1001 rows, no physics simulation; uncompressed npz to keep the
writing short), then measures, each in a fresh process:
- ``first_load``: the cache build (time, peak RSS) -- it streams episodes into memory-mapped
  files, so its peak should stay near the final arrays' size;
- ``cached_load``: loading through the cache (time, peak RSS);
- ``sample_512_ms``: one batch of 512 transitions from :class:`OfflineDataset` (mean over
  ``batches``);
- ``one_worker`` / ``two_workers``: resident memory of processes that load the dataset as the
  trainer does (``OfflineDataset`` plus its statistics) and touch every row, alone and two at
  once, split into private and shared pages (``/proc/<pid>/smaps_rollup``); ``dataset_*`` is
  the growth from loading (the interpreter's and torch's own pages left out), and peaks are
  also given over the process's memory after its imports.
Targets (checked in the JSON): cached load of 10M walker transitions <= 10 s; a batch of 512 <=
1 ms; the second worker's private memory <= 20 % of the dataset's size; the cache build's peak
<= 1.5 x the final arrays. Deletes what it wrote unless ``keep=true``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import run_script  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.core.config import parse  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402

EPISODE_ROWS = 1001
GIB = 2**30


@dataclass
class ScaleConfig:
    sizes: list[int] = field(default_factory=lambda: [1_000_000, 10_000_000])  # transitions
    domains: list[str] = field(default_factory=lambda: ["walker", "quadruped"])
    keep: bool = False  # keep the synthetic datasets (and their caches)
    root: str | None = None  # where to write them; default: a temp folder
    batches: int = 200  # batches of 512 timed


def write_dataset(path: Path, domain: str, transitions: int, seed: int = 0) -> dict[str, Any]:
    """Episodes of 1001 rows until ``transitions`` transitions, as ExORL names and lays them."""
    spec = get_domain(domain).spec
    episodes = -(-transitions // (EPISODE_ROWS - 1))
    buffer = path / "buffer"
    buffer.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    began = time.perf_counter()
    for e in range(episodes):
        np.savez(buffer / f"20260101T000000_{e}_{EPISODE_ROWS - 1}.npz",
                 observation=rng.standard_normal((EPISODE_ROWS, spec.obs_dim), np.float32),
                 action=rng.uniform(-1, 1, (EPISODE_ROWS, spec.action_dim)).astype(np.float32),
                 reward=np.zeros((EPISODE_ROWS, 1), np.float32),
                 discount=np.ones((EPISODE_ROWS, 1), np.float32),
                 physics=rng.standard_normal((EPISODE_ROWS, spec.physics_dim)))
    rows = episodes * EPISODE_ROWS
    final_bytes = rows * (4 * (spec.obs_dim + spec.action_dim) + 8 * spec.physics_dim)
    return {"episodes": episodes, "rows": rows, "write_s": time.perf_counter() - began,
            "arrays_gib": final_bytes / GIB,
            "loaded_gib": rows * 4 * (spec.obs_dim + spec.action_dim) / GIB}


def _peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB  # KiB on Linux


def _memory_gib() -> dict[str, float]:
    """Resident memory of this process by kind, from smaps_rollup (kB)."""
    values: dict[str, float] = {}
    for line in Path("/proc/self/smaps_rollup").read_text().splitlines()[1:]:
        name, amount, *_ = line.split()
        values[name.rstrip(":")] = int(amount) * 1024 / GIB
    private = values.get("Private_Clean", 0) + values.get("Private_Dirty", 0)
    shared = values.get("Shared_Clean", 0) + values.get("Shared_Dirty", 0)
    return {"rss_gib": values.get("Rss", 0.0), "private_gib": private, "shared_gib": shared}


def _load(path: str, domain: str, queue: Any) -> None:
    from zsrl_bench.data.dataset import load_raw

    before = _memory_gib()["rss_gib"]  # the interpreter and its imports
    began = time.perf_counter()
    raw = load_raw(Path(path), get_domain(domain).spec)
    seconds = time.perf_counter() - began
    queue.put({"s": seconds, "peak_rss_gib": _peak_gib(),
               "peak_over_imports_gib": _peak_gib() - before,
               "rows": int(raw.observations.shape[0])})


def _worker(path: str, domain: str, batches: int, ready: Any, go: Any, queue: Any) -> None:
    """Load as the trainer does, touch every row, time batches, report memory while the other
    worker (if any) holds the same dataset."""
    import torch

    from zsrl_bench.data.dataset import OfflineDataset, load_raw

    torch.set_num_threads(1)
    before = _memory_gib()
    dataset = OfflineDataset(load_raw(Path(path), get_domain(domain).spec))
    dataset.statistics()  # reads every usable row, as the trainer does once
    generator = torch.Generator().manual_seed(0)
    for _ in range(10):
        dataset.sample(512, generator)
    began = time.perf_counter()
    for _ in range(batches):
        dataset.sample(512, generator)
    sample_ms = (time.perf_counter() - began) / batches * 1e3
    ready.set()
    go.wait()  # every worker is loaded: now the shared pages are mapped by all of them
    now = _memory_gib()
    queue.put({"sample_512_ms": sample_ms, **now, "peak_rss_gib": _peak_gib(),
               "dataset_private_gib": now["private_gib"] - before["private_gib"],
               "dataset_shared_gib": now["shared_gib"] - before["shared_gib"]})


def _run(target: Any, *args: Any) -> dict[str, Any]:
    context = mp.get_context("spawn")  # a fresh interpreter: its peak RSS is its own
    queue = context.Queue()
    process = context.Process(target=target, args=(*args, queue))
    process.start()
    result = queue.get()
    process.join()
    return result


def _workers(path: str, domain: str, batches: int, count: int) -> list[dict[str, Any]]:
    context = mp.get_context("spawn")
    queue, go = context.Queue(), context.Event()
    readies, processes = [], []
    for _ in range(count):
        ready = context.Event()
        process = context.Process(target=_worker, args=(path, domain, batches, ready, go, queue))
        process.start()
        readies.append(ready)
        processes.append(process)
    for ready in readies:
        ready.wait()
    go.set()
    results = [queue.get() for _ in processes]
    for process in processes:
        process.join()
    return results


def measure(root: Path, domain: str, size: int, batches: int) -> dict[str, Any]:
    path = root / f"{domain}_{size}"
    out: dict[str, Any] = {"domain": domain, "transitions": size,
                           **write_dataset(path, domain, size)}
    out["first_load"] = _run(_load, str(path), domain)
    out["cached_load"] = _run(_load, str(path), domain)
    one = _workers(str(path), domain, batches, 1)[0]
    two = _workers(str(path), domain, batches, 2)
    out["sample_512_ms"] = one["sample_512_ms"]
    out["one_worker"] = one
    out["two_workers"] = two
    second_private = max(w["dataset_private_gib"] for w in two)
    out["targets"] = {
        "cache_build_peak_le_1.5x_arrays": out["first_load"]["peak_over_imports_gib"]
        <= 1.5 * out["arrays_gib"],
        "sample_512_le_1ms": out["sample_512_ms"] <= 1.0,
        "second_worker_private_le_20pct": second_private <= 0.2 * out["loaded_gib"],
    }
    if domain == "walker" and size >= 10_000_000:
        out["targets"]["cached_load_10M_walker_le_10s"] = out["cached_load"]["s"] <= 10.0
    return out


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 3)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def main(argv: list[str]) -> None:
    cfg = parse(ScaleConfig, argv)
    root = Path(cfg.root) if cfg.root else Path(tempfile.mkdtemp(prefix="zsrl_scale_"))
    results = []
    try:
        for domain in cfg.domains:
            for size in cfg.sizes:
                results.append(measure(root, domain, size, cfg.batches))
                if not cfg.keep:
                    shutil.rmtree(root / f"{domain}_{size}", ignore_errors=True)
    finally:
        if not cfg.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(json.dumps({"root": str(root) if cfg.keep else None, "results": _rounded(results)}))


if __name__ == "__main__":
    sys.exit(run_script(main, ScaleConfig, __doc__))
