"""The trainer's options (``zsrl train``, ``zsrl eval``) and run naming, without heavy imports.

Kept apart from the trainer so that the CLI, the grid launcher and ``--help`` can read them
without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from zsrl_bench.core.config import check_counts
from zsrl_bench.core.paths import results_root
from zsrl_bench.data import REWARD_SET_SIZE
from zsrl_bench.records.runs import regime_name


@dataclass
class TrainConfig:
    algorithm: str = "fb"  # a registered algorithm (`zsrl algorithms`)
    domain: str = "walker"  # walker | quadruped | jaco | kitchen
    dataset: str = "rnd"  # dataset name: rnd, aps, proto, diayn, random, ...
    # exorl (official files) | local (`zsrl collect`) | minari, d4rl (Kitchen HDF5 files)
    source: str = "exorl"
    seed: int = 0  # run seed: network init, batch sampling, evaluation episodes
    steps: int = 1_000_000  # gradient updates
    eval_every: int = 10_000  # updates between evaluations (and at the last step)
    eval_episodes: int = 10  # episodes per task per evaluation
    checkpoint_every: int | None = None  # updates between checkpoints; None: at every evaluation
    log_every: int = 1000  # updates between train.csv rows (and the NaN check)
    subsample: int | None = None  # e.g. 100000: the paper's uniform transition subsample
    max_episodes: int | None = None  # keep only the first N sorted episodes
    tasks: list[str] = field(default_factory=list)  # evaluation tasks; default: the domain's four
    reward_set_size: int = REWARD_SET_SIZE  # labelled samples for z inference per task
    preset: str | None = None  # named algorithm preset, e.g. demo (smaller nets); None: paper's
    agent: dict[str, Any] = field(default_factory=dict)  # algorithm overrides: agent.lr=3e-4
    device: str = "cpu"  # cpu | cuda | cuda:N
    run_dir: str | None = None  # default: <results_root>/runs/<domain>/<dataset>/<regime>/...
    data_root: str | None = None  # default: $ZSRL_DATA or <repo>/datasets
    results_root: str | None = None  # default: $ZSRL_RESULTS or <repo>/results
    progress: bool = True  # show a progress bar on stderr


def regime(cfg: TrainConfig) -> str:
    """``full`` or the subsample size in thousands (``100k``)."""
    return regime_name(cfg.subsample)


def default_run_dir(cfg: TrainConfig) -> Path:
    return (results_root(cfg.results_root) / "runs" / cfg.domain / f"{cfg.source}-{cfg.dataset}"
            / regime(cfg) / cfg.algorithm / f"seed_{cfg.seed}")


@dataclass
class EvalConfig:
    run_dir: str = ""  # a run directory with checkpoints/latest.pt
    eval_episodes: int | None = None  # default: the run's setting
    tasks: list[str] = field(default_factory=list)  # default: the run's tasks
    device: str | None = None  # default: the run's device
    data_root: str | None = None  # default: the run's


# options that count something: each must be >= 1 (None allowed where the field is optional)
COUNTS = ("steps", "eval_every", "eval_episodes", "log_every", "reward_set_size",
          "checkpoint_every", "subsample", "max_episodes")


def check_train_config(cfg: TrainConfig) -> None:
    """One line naming the option, its value and the allowed range for an out-of-range count."""
    check_counts(cfg, COUNTS)
