"""Batched zero-shot evaluation: every task's episodes step together.

At each env step one network call ``agent.act(obs [E, o], z [E, d])`` serves all E = tasks x
episodes environments. Per-task score as the paper: IQM over episodes (trimmed mean, 25 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.stats import trim_mean

from zsrl_bench.agents.protocol import Agent
from zsrl_bench.envs import make_env


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy's trim_mean with 0.25)."""
    return float(trim_mean(np.asarray(values, dtype=np.float64), 0.25))


def episode_seed(run_seed: int, step: int, task_index: int, episode: int) -> int:
    """Env seed of one evaluation episode: fixed by (run seed, step, task, episode)."""
    return int(np.random.SeedSequence([run_seed, step, task_index, episode]).generate_state(1)[0])


@dataclass
class TaskResult:
    task: str
    returns: list[float]

    @property
    def iqm(self) -> float:
        return iqm(self.returns)

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))


def make_eval_envs(domain: str, tasks: list[str], episodes: int, seed: int, step: int
                   ) -> tuple[list, list[int]]:
    """The E = tasks x episodes environments of one evaluation and each one's task index."""
    envs, owners = [], []
    for t, task in enumerate(tasks):
        for e in range(episodes):
            envs.append(make_env(domain, task, episode_seed(seed, step, t, e)))
            owners.append(t)
    return envs, owners


def evaluate(agent: Agent, domain: str, z_by_task: dict[str, torch.Tensor], episodes: int,
             seed: int, step: int, device: torch.device | str = "cpu",
             goal_by_task: dict[str, torch.Tensor] | None = None) -> list[TaskResult]:
    """Roll out ``episodes`` episodes of each task with the policy pi(., z_task), all at once.

    z_by_task: {task: z [d]}. goal_by_task: {task: goal observation [o]} of a goal domain; an
    agent whose ``goal_z_per_step`` is set (SF family: phi(g) - phi(s)) then gets z at every step.
    """
    tasks = list(z_by_task)
    envs, owners = make_eval_envs(domain, tasks, episodes, seed, step)
    z = torch.stack([z_by_task[tasks[t]] for t in owners]).to(device)  # [E, d]
    goals = None
    if goal_by_task and agent.goal_z_per_step:
        goals = torch.stack([goal_by_task[tasks[t]] for t in owners]).to(device)  # [E, o]
    returns = rollout(agent, envs, z, device, goals)
    return [TaskResult(task, [float(r) for r, o in zip(returns, owners, strict=True) if o == t])
            for t, task in enumerate(tasks)]


def rollout(agent: Agent, envs: list, z: torch.Tensor, device: torch.device | str,
            goals: torch.Tensor | None = None) -> np.ndarray:
    """Step ``envs`` together until all are done, one ``agent.act`` call per step for every
    active env; returns each env's return [E]. z [E, d]; with ``goals`` [E, o], z is recomputed
    at each step by ``agent.infer_z_from_goal_at``.
    """
    returns = np.zeros(len(envs))
    obs = np.stack([env.reset() for env in envs])
    active = np.ones(len(envs), dtype=bool)
    while active.any():
        idx = np.flatnonzero(active)
        obs_now = torch.as_tensor(obs[idx], device=device)
        z_now = z[idx] if goals is None else agent.infer_z_from_goal_at(obs_now, goals[idx])
        actions = agent.act(obs_now, z_now).cpu().numpy()
        for j, i in enumerate(idx):
            next_obs, reward, done = envs[i].step(actions[j])
            returns[i] += reward
            obs[i] = next_obs
            active[i] = not done
    return returns
