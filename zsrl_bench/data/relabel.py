"""Rewards of any task from stored physics states, as ExORL relabels.

For each physics row: set the state, recompute derived quantities (``mj_forward``), and evaluate
the domain's reward function, which returns every task's reward at once. ExORL also fills row 0
with r(physics[0]). Observations are never recomputed from physics (quadruped's IMU depends on
ctrl).

Reward files: ``<dataset>/rewards/<task>/<episode stem>.npy`` with T+1 float32 values.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.data.exorl import DatasetError, episode_files, read_episode
from zsrl_bench.data.workers import worker_pool
from zsrl_bench.envs import check_tasks, get_domain


def restored(physics: Any, states: np.ndarray) -> Iterator[Any]:
    """``physics`` at each stored state [n, p] in turn, derived quantities recomputed.

    Equivalent to ExORL's reset_context + set_state: the state restores qpos/qvel/act and
    mj_forward recomputes every derived quantity from them; the control stays as it is (zero in
    a fresh physics, as ExORL relabels)."""
    for state in np.asarray(states, np.float64):
        physics.set_state(state)
        physics.forward()
        yield physics


class PhysicsRewarder:
    """Evaluates a domain's task rewards on physics states [n, p] -> {task: [n] float32}."""

    def __init__(self, domain: str):
        self._domain = get_domain(domain)
        self.spec = self._domain.spec
        self._physics = self._domain.make_physics()

    def __call__(self, states: np.ndarray, tasks: Sequence[str],
                 actions: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``actions`` [n, a]: each state's own action (the one that led to it, ExORL's row
        layout), the control of the tasks whose reference relabels so
        (``Domain.action_control_tasks``); needed when ``tasks`` has one."""
        inputs = [self._domain.reward_inputs(p) for p in restored(self._physics, states)]
        if not inputs:
            return {task: np.zeros(0, np.float32) for task in tasks}
        # Same formulas as task_rewards(physics), evaluated once over all states.
        stacked = np.stack(inputs)
        values = self._domain.rewards_from_inputs(stacked)
        by_action = [t for t in tasks if t in self._domain.action_control_tasks]
        if by_action:
            if actions is None or self._domain.with_control is None:
                raise ValueError(f"{', '.join(by_action)} relabel with each row's action as the "
                                 f"control: pass the rows' actions")
            controlled = self._domain.rewards_from_inputs(
                self._domain.with_control(stacked, np.asarray(actions, np.float64)))
            values = {**values, **{t: controlled[t] for t in by_action}}
        return {task: np.asarray(values[task], np.float32) for task in tasks}


def reward_path(dataset_path: Path, task: str, episode_file: Path) -> Path:
    return dataset_path / "rewards" / task / f"{episode_file.stem}.npy"


def _save_rewards(path: Path, rewards: np.ndarray) -> None:
    with atomic_open(path, "wb", durable=False) as handle:
        np.save(handle, rewards.astype(np.float32))


_WORKER: PhysicsRewarder | None = None


def _init_worker(domain: str) -> None:
    global _WORKER
    _WORKER = PhysicsRewarder(domain)


def _relabel_file(dataset_path: Path, path: Path, tasks: Sequence[str]
                  ) -> dict[str, tuple[float, int]]:
    """Write one episode's reward files; returns {task: (reward sum, rows)}."""
    assert _WORKER is not None
    episode = read_episode(path, keys=("physics", "action"))
    physics = episode["physics"]
    spec = _WORKER.spec
    if physics.ndim != 2 or physics.shape[1] != spec.physics_dim:
        width = physics.shape[1] if physics.ndim == 2 else physics.shape
        raise DatasetError(f"{path}: physics width {width} does not match domain "
                           f"{spec.name} ({spec.physics_dim}); is this the right domain's data?")
    rewards = _WORKER(physics, tasks, episode["action"])
    for task, values in rewards.items():
        _save_rewards(reward_path(dataset_path, task, path), values)
    return {task: (float(values.sum()), len(values)) for task, values in rewards.items()}


def relabel(dataset_path: Path, domain: str, tasks: Sequence[str], workers: int = 1,
            progress: Any = None) -> dict[str, float]:
    """Write reward files of ``tasks`` for every episode; returns the per-task mean reward.

    ``workers`` > 1 splits the episode files over that many processes.
    """
    tasks = check_tasks(domain, list(tasks))
    files = episode_files(dataset_path)
    totals = {task: [0.0, 0] for task in tasks}

    def add(result: dict[str, tuple[float, int]]) -> None:
        for task, (total, count) in result.items():
            totals[task][0] += total
            totals[task][1] += count
        if progress is not None:
            progress()

    if workers <= 1:
        _init_worker(domain)
        for path in files:
            add(_relabel_file(dataset_path, path, tasks))
    else:
        with worker_pool(workers, _init_worker, (domain,)) as pool:
            futures = [pool.submit(_relabel_file, dataset_path, p, tasks) for p in files]
            for future in futures:
                add(future.result())
    return {task: total / max(count, 1) for task, (total, count) in totals.items()}


def load_rewards(dataset_path: Path, files: Sequence[Path], task: str) -> np.ndarray | None:
    """Concatenated reward files of ``task`` for ``files``: [R] float32, None if one is missing."""
    paths = [reward_path(dataset_path, task, f) for f in files]
    if not all(p.is_file() for p in paths):
        return None
    return np.concatenate([np.load(p) for p in paths])


def row_rewards(physics: np.ndarray, files: Sequence[Path], dataset_path: Path, domain: str,
                sources: Sequence[str], actions: np.ndarray | None = None) -> np.ndarray:
    """Every row's reward of each task in ``sources`` [R, T] (a single-task method's training
    rewards): the task's reward files when ``zsrl relabel`` wrote them, else computed from the
    stored physics ``physics`` [R, p] as relabelling does (state restored, control zero, or the
    row's action [R, a] for a task whose reference relabels so)."""
    columns: dict[str, np.ndarray] = {}
    missing = []
    for source in dict.fromkeys(sources):
        stored = load_rewards(dataset_path, files, source)
        if stored is None:
            missing.append(source)
        else:
            columns[source] = stored
    if missing:
        columns.update(PhysicsRewarder(domain)(np.asarray(physics), missing,
                                               None if actions is None else np.asarray(actions)))
    return np.stack([columns[source] for source in sources], axis=1).astype(np.float32)
