"""Shared fixtures: small collected datasets (session-scoped, treat as read-only) and helpers.

Tests that write into a dataset (caches, reward files, extra episodes) copy it first with
``copy_dataset``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from zsrl_bench.data.collect import collect
from zsrl_bench.data.exorl import episode_files, read_episode

WALKER_EPISODES = 2
COLLECT_SEED = 0


@pytest.fixture(scope="session")
def collected_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data root holding random-policy datasets: walker (2 episodes), quadruped, jaco (1 each)."""
    root = tmp_path_factory.mktemp("data_root")
    collect("walker", "random", WALKER_EPISODES, root, seed=COLLECT_SEED)
    collect("quadruped", "random", 1, root, seed=COLLECT_SEED)
    collect("jaco", "random", 1, root, seed=COLLECT_SEED)
    return root


@pytest.fixture(scope="session")
def collected(collected_root: Path) -> dict[str, Path]:
    """{domain: dataset folder} of the session's collected datasets (do not write into them)."""
    return {d: collected_root / "local" / d / "random" for d in ("walker", "quadruped", "jaco")}


@pytest.fixture(scope="session")
def collected_episodes(collected: dict[str, Path]) -> dict[str, list[dict[str, np.ndarray]]]:
    """{domain: [episode dict]} read from the collected datasets, in sorted file order."""
    return {d: [read_episode(f) for f in episode_files(p)] for d, p in collected.items()}


@pytest.fixture(scope="session")
def collect_seed() -> int:
    """The seed the session's datasets were collected with."""
    return COLLECT_SEED


def _copy_dataset(src: Path, dst: Path) -> Path:
    shutil.copytree(src / "buffer", dst / "buffer")
    return dst


@pytest.fixture
def copy_dataset():
    """``copy_dataset(src, dst)``: copy a dataset's buffer (no cache, no rewards); returns dst."""
    return _copy_dataset


@pytest.fixture
def walker_copy(collected: dict[str, Path], tmp_path: Path) -> Path:
    """A private, writable copy of the walker dataset (under <tmp>/local/walker/random)."""
    return _copy_dataset(collected["walker"], tmp_path / "local" / "walker" / "random")


# The fast tier (`make test-fast`): tests a measured run found slow (tests/slow_tests.txt,
# written by scripts/slow_tests.py) and the real-cluster tests are marked `slow`.
SLOW_LIST = Path(__file__).with_name("slow_tests.txt")
SLOW_MODULES = ("tests/test_slurm_cluster.py",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    slow = {line.strip() for line in SLOW_LIST.read_text().splitlines()
            if line.strip() and not line.startswith("#")} if SLOW_LIST.is_file() else set()
    for item in items:
        if item.nodeid in slow or item.nodeid.startswith(SLOW_MODULES):
            item.add_marker(pytest.mark.slow)
