"""Fake but schema-correct run directories (docs/run_records.md) for the analysis tests and the
report benchmark: config.yaml, meta.json, train.csv, eval.csv, final.json, diagnostics/step_N.npz.

    write_run(root, "fb", "walker", "rnd", seed=0, eval_steps=[10, 20], returns=array)
    write_grid(root, methods, domains, datasets, seeds, eval_steps)   # the default curves

``returns`` is an array [eval steps, tasks, episodes] (tasks in the domain's order, or ``tasks=``)
or a callable ``(step_index, step, task) -> [episodes]``; None draws a noisy rising curve whose
level depends on the method's position in ``METHOD_LEVELS``.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from zsrl_bench.core.config import to_dict
from zsrl_bench.records.runs import RunRecord
from zsrl_bench.training.summary import summarize
from zsrl_bench.training.trainer import TrainConfig

DOMAIN_TASKS = {"walker": ("stand", "walk", "run", "flip"),
                "quadruped": ("stand", "walk", "run", "jump"),
                "jaco": ("reach_top_left", "reach_top_right", "reach_bottom_left",
                         "reach_bottom_right")}
MAX_RETURN = {"walker": 1000.0, "quadruped": 1000.0, "jaco": 250.0}
METHOD_LEVELS = {"sf_lap": 0.35, "fb": 0.55, "vcfb": 0.5, "mcfb": 0.58, "hilp": 0.6,
                 "breeze": 0.68}
FB_FAMILY = {"fb", "vcfb", "mcfb", "breeze"}  # the methods that write M/Q diagnostics
ReturnsSpec = np.ndarray | Callable[[int, int, str], Sequence[float]] | None


def subsample_of(regime: str) -> int | None:
    """``full`` -> None, ``100k`` -> 100000 (the inverse of zsrl_bench.records.runs.regime_name)."""
    return None if regime == "full" else int(regime.rstrip("k")) * 1000


def run_dir(root: Path, method: str, domain: str, dataset: str, regime: str, seed: int,
            source: str = "exorl") -> Path:
    """The trainer's default run directory of this cell and seed."""
    return (Path(root) / "runs" / domain / f"{source}-{dataset}" / regime / method
            / f"seed_{seed}")


def _rng(*key: Any) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(repr(key).encode()))


def default_returns(method: str, domain: str, dataset: str, regime: str, seed: int,
                    eval_steps: Sequence[int], tasks: Sequence[str], episodes: int
                    ) -> np.ndarray:
    """A noisy rising learning curve [steps, tasks, episodes] in [0, max return]."""
    rng = _rng(method, domain, dataset, regime, seed)
    top = MAX_RETURN.get(domain, 1000.0)
    level = METHOD_LEVELS.get(method, 0.4) * (0.6 if regime != "full" else 1.0)
    progress = 1 - np.exp(-4 * np.asarray(eval_steps, float) / max(eval_steps))
    task_level = level * rng.uniform(0.6, 1.4, len(tasks))
    mean = top * progress[:, None, None] * task_level[None, :, None]
    noise = rng.normal(0, 0.08 * top, (len(eval_steps), len(tasks), episodes))
    return np.clip(mean + noise, 0, top)


def default_values(method: str, task: str, kind: str, size: int, rng: np.random.Generator
                   ) -> np.ndarray:
    """M or Q samples: BREEZE-like methods positive and small, FB-like ones wide with negatives."""
    scale = {"breeze": 0.3, "mcfb": 1.0, "vcfb": 1.5}.get(method, 3.0)
    center = 3.0 if kind == "M" else 30.0
    return (center * np.exp(scale * rng.standard_normal(size))
            - (scale > 0.5) * center * rng.exponential(scale, size)).astype(np.float32)


def write_run(root: str | Path, method: str, domain: str, dataset: str, seed: int,
              eval_steps: Sequence[int], returns: ReturnsSpec = None, *, regime: str = "full",
              source: str = "exorl", tasks: Sequence[str] | None = None, episodes: int = 10,
              steps: int | None = None, status: str = "finished", diagnostics: str = "last",
              config_overrides: dict[str, Any] | None = None, final: bool = True,
              path: Path | None = None) -> Path:
    """Write one run directory; returns its path.

    eval_steps: evaluation steps present in eval.csv (a running run: fewer than ``steps``).
    diagnostics: "last" (one npz at the last evaluation), "all", or "none" (not FB-family).
    config_overrides: {"train.x" | "algorithm.y": value} applied to config.yaml.
    """
    tasks = list(tasks or DOMAIN_TASKS[domain])
    eval_steps = [int(s) for s in eval_steps]
    steps = int(steps if steps is not None else (eval_steps[-1] if eval_steps else 1000))
    path = Path(path) if path else run_dir(Path(root), method, domain, dataset, regime, seed,
                                           source)
    path.mkdir(parents=True, exist_ok=True)
    cfg = TrainConfig(algorithm=method, domain=domain, dataset=dataset, source=source, seed=seed,
                      steps=steps, eval_every=eval_steps[0] if eval_steps else steps,
                      eval_episodes=episodes, subsample=subsample_of(regime),
                      results_root=str(root))
    train = to_dict(cfg)
    train.pop("progress")
    config = {"train": train, "algorithm": {"z_dim": 50, "batch_size": 512, "lr": 1e-4}}
    for key, value in (config_overrides or {}).items():
        section, name = key.split(".", 1)
        config[section][name] = value
    (path / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))

    if returns is None:
        values = default_returns(method, domain, dataset, regime, seed, eval_steps, tasks,
                                 episodes)
    elif callable(returns):
        values = np.array([[np.asarray(returns(i, s, t), float) for t in tasks]
                           for i, s in enumerate(eval_steps)])
    else:
        values = np.asarray(returns, float)
    values = values.reshape(len(eval_steps), len(tasks), -1)
    n_episodes = values.shape[2]
    frame = pd.DataFrame({
        "step": np.repeat(eval_steps, len(tasks) * n_episodes),
        "task": np.tile(np.repeat(tasks, n_episodes), len(eval_steps)),
        "episode": np.tile(np.arange(n_episodes), len(eval_steps) * len(tasks)),
        "return": values.ravel()})
    frame.to_csv(path / "eval.csv", index=False, lineterminator="\n")
    pd.DataFrame({"step": eval_steps, "fb_loss": 1.0, "updates_per_s": 100.0}).to_csv(
        path / "train.csv", index=False, lineterminator="\n")

    diag_steps = {"last": eval_steps[-1:], "all": eval_steps, "none": []}[diagnostics]
    rng = _rng(method, domain, dataset, regime, seed, "values")
    for step in diag_steps:
        samples = {f"{t}/{k}": default_values(method, t, k, 1000, rng)
                   for t in tasks for k in ("M", "Q")}
        (path / "diagnostics").mkdir(exist_ok=True)
        np.savez_compressed(path / "diagnostics" / f"step_{step}.npz", **samples)

    last = eval_steps[-1] if eval_steps else 0
    meta = {"status": status, "step": last if status != "failed" else last + 1,
            "error": "FloatingPointError: non-finite fb_loss" if status == "failed" else None,
            "algorithm": method, "domain": domain, "dataset": dataset, "source": source,
            "regime": regime, "seed": seed, "preset": None, "dataset_id": "synthetic",
            "dataset_path": f"datasets/{source}/{domain}/{dataset}",
            "dataset_size": {"episodes": 10, "rows": 10010, "transitions": 10000},
            "git_commit": "synthetic", "packages": {"python": "3.11"}, "device": "cpu",
            "started": "2025-01-01T00:00:00+00:00",
            "ended": "2025-01-01T01:00:00+00:00" if status != "running" else None,
            "resumed_at": None}
    (path / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
    if final and status == "finished" and eval_steps:
        (path / "final.json").write_text(json.dumps(summarize(RunRecord(path)), indent=2))
    return path


def write_grid(root: str | Path, methods: Sequence[str], domains: Sequence[str],
               datasets: Sequence[str], seeds: Sequence[int], eval_steps: Sequence[int], *,
               regime: str = "full", episodes: int = 10, diagnostics: str = "last",
               final: bool = True) -> list[Path]:
    """Write every method x domain x dataset x seed run with the default curves (diagnostics
    only for the FB family, as the real methods)."""
    return [write_run(root, m, d, ds, s, eval_steps, regime=regime, episodes=episodes,
                      diagnostics=diagnostics if m in FB_FAMILY else "none", final=final)
            for m in methods for d in domains for ds in datasets for s in seeds]
