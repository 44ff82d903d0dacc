"""The trainer's options (``zsrl train``, ``zsrl eval``) and run naming, without heavy imports.

Kept apart from the trainer so that the CLI, the grid launcher and ``--help`` can read them
without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zsrl_bench.core.config import check_counts, option
from zsrl_bench.core.paths import data_root_option, results_root, results_root_option
from zsrl_bench.data import REWARD_SET_SIZE
from zsrl_bench.records.runs import regime_name


@dataclass
class TrainConfig:
    algorithm: str = option("fb", "a registered algorithm (`zsrl algorithms`)")
    domain: str = option("walker", "walker | quadruped | jaco | kitchen")
    dataset: str = option("rnd", "dataset name: rnd, aps, proto, diayn, random, ...")
    source: str = option("exorl", "exorl (official files) | local (`zsrl collect`) | minari, d4rl "
                                  "(Kitchen HDF5 files)")
    seed: int = option(0, "run seed: network init, batch sampling, evaluation episodes")
    steps: int = option(1_000_000, "gradient updates")
    eval_every: int = option(10_000, "updates between evaluations (and at the last step)")
    eval_episodes: int = option(10, "episodes per task per evaluation")
    checkpoint_every: int | None = option(None, "updates between checkpoints; None: at every "
                                                "evaluation")
    log_every: int = option(1000, "updates between train.csv rows (and the NaN check)")
    subsample: int | None = option(None, "e.g. 100000: the paper's uniform transition subsample")
    max_episodes: int | None = option(None, "keep only the first N sorted episodes")
    tasks: list[str] = option(help="evaluation tasks; default: the domain's four", factory=list)
    reward_set_size: int = option(REWARD_SET_SIZE, "labelled samples for z inference per task")
    preset: str | None = option(None, "named algorithm preset: demo (smaller nets), tiny (smoke "
                                      "tests); None: the paper's")
    agent: dict[str, Any] = option(help="the algorithm's options, e.g. agent.lr=3e-4 (`--cfg job` "
                                        "lists them)", factory=dict)
    device: str = option("cpu", "cpu | cuda | cuda:N")
    run_dir: str | None = option(None, "the run's folder; default: <results_root>/runs/<domain>/"
                                       "<source>-<dataset>/<regime>/<algorithm>/seed_<seed>")
    data_root: str | None = data_root_option()
    results_root: str | None = results_root_option()
    progress: bool = option(True, "show a progress bar on stderr")
    eval_workers: int | None = option(None, "threads stepping the evaluation's environments "
                                            "(same returns for any N); default: torch's CPU "
                                            "threads")


# where a run's files live, not what it computes: moving data or results keeps a run resumable
LOCATION_FIELDS = frozenset({"data_root", "results_root", "run_dir"})


def regime(cfg: TrainConfig) -> str:
    """``full`` or the subsample size in thousands (``100k``)."""
    return regime_name(cfg.subsample)


def default_run_dir(cfg: TrainConfig) -> Path:
    return (results_root(cfg.results_root) / "runs" / cfg.domain / f"{cfg.source}-{cfg.dataset}"
            / regime(cfg) / cfg.algorithm / f"seed_{cfg.seed}")


@dataclass
class EvalConfig:
    run_dir: str = option("", "a run directory with checkpoints/latest.pt")
    eval_episodes: int | None = option(None, "episodes per task; default: the run's")
    tasks: list[str] = option(help="evaluation tasks; default: the run's", factory=list)
    device: str | None = option(None, "cpu | cuda | cuda:N; default: the run's")
    data_root: str | None = option(None, "datasets folder; default: the run's")
    eval_workers: int | None = option(None, "threads stepping the environments; default: "
                                            "torch's CPU threads")


# options that count something: each must be >= 1 (None allowed where the field is optional)
COUNTS = ("steps", "eval_every", "eval_episodes", "log_every", "reward_set_size",
          "checkpoint_every", "subsample", "max_episodes", "eval_workers")


def check_train_config(cfg: TrainConfig) -> None:
    """One line naming the option, its value and the allowed range for an out-of-range count."""
    check_counts(cfg, COUNTS)
