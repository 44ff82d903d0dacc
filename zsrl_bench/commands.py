"""Data commands of the ``zsrl`` CLI: collect, relabel, dataset-summary."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from zsrl_bench.data.collect import collect
from zsrl_bench.data.dataset import load_raw
from zsrl_bench.data.relabel import relabel
from zsrl_bench.envs import check_tasks, get_domain
from zsrl_bench.paths import data_root, dataset_dir


@dataclass
class CollectConfig:
    domain: str = "walker"  # walker | quadruped | jaco
    policy: str = "random"  # collection policy (see zsrl_bench.data.policies)
    episodes: int = 20  # total episodes the dataset should hold (rerun continues)
    seed: int = 0  # collection seed; episode i uses (seed, i)
    dataset: str | None = None  # dataset name; default: the policy's name
    data_root: str | None = None  # default: $ZSRL_DATA or <repo>/datasets


def run_collect(cfg: CollectConfig) -> None:
    get_domain(cfg.domain)
    root = data_root(cfg.data_root)
    began = time.perf_counter()

    def progress(done: int, total: int, steps_per_second: float, episode_return: float) -> None:
        print(f"\rcollect {cfg.domain}/{cfg.policy}: episode {done}/{total} "
              f"({steps_per_second:,.0f} steps/s, return {episode_return:.1f})",
              end="", file=sys.stderr, flush=True)

    path = collect(cfg.domain, cfg.policy, cfg.episodes, root, cfg.seed, cfg.dataset, progress)
    print(file=sys.stderr)
    raw = load_raw(path, get_domain(cfg.domain).spec, use_cache=False)
    print(f"dataset {path}: {raw.num_episodes} episodes, {len(raw.observations)} rows, "
          f"{raw.observations.shape[1]}-d observations, {raw.actions.shape[1]}-d actions "
          f"({time.perf_counter() - began:.1f} s)")


@dataclass
class RelabelConfig:
    domain: str = "walker"
    dataset: str = "random"  # dataset name (folder under <source>/<domain>/)
    source: str = "local"  # local | exorl
    tasks: list[str] = field(default_factory=list)  # default: all tasks of the domain
    workers: int = 1  # processes
    data_root: str | None = None


def run_relabel(cfg: RelabelConfig) -> None:
    tasks = check_tasks(cfg.domain, cfg.tasks or get_domain(cfg.domain).spec.tasks)
    path = dataset_dir(data_root(cfg.data_root), cfg.source, cfg.domain, cfg.dataset)
    began = time.perf_counter()
    means = relabel(path, cfg.domain, tasks, cfg.workers)
    elapsed = time.perf_counter() - began
    print(f"relabeled {path} for {', '.join(tasks)} in {elapsed:.1f} s "
          f"(rewards/<task>/<episode>.npy)")
    for task, mean in means.items():
        print(f"  {task:<20s} mean reward {mean:.4f}")
