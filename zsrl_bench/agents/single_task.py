"""What the single-task references (CQL, TD3, TD3+BC) share: one learner per task in one run.

A zero-shot method infers z from a task's rewards after reward-free training; a single-task
reference trains on the task's rewards instead, as the anchors' normalisers do (zero-shot-rl's
CQL, ExORL's TD3+BC). To keep one run record per (method, domain, dataset, seed), as for every
other method, a run trains one independent learner per evaluation task on the same batches, each
on its own task's reward column (``Batch.reward`` [N, T]); z is the task's one-hot [T], so the
evaluator's ``act(obs, z)`` runs the learner of each environment's task. The reference codes
train one task per run on its own batches: the learners here see one shared stream of batches,
which changes which transitions each sees, not its update.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench.agents.protocol import Agent, ContextKind, TaskContext
from zsrl_bench.core.errors import UserError
from zsrl_bench.data.batch import Batch


class TaskPolicies(nn.Module):
    """T per-task policies; ``act(obs [E, o], z [E, T] one-hot) -> [E, a]`` runs each row's own.

    ``policies[t](obs [n, o]) -> [n, a]`` in [-1, 1], the evaluation action of task t.
    """

    def __init__(self, policies: Sequence[nn.Module]):
        super().__init__()
        self.policies = nn.ModuleList(policies)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        owner = z.argmax(-1)  # [E]: which task each row acts for
        actions = torch.stack([policy(obs) for policy in self.policies])  # [T, E, a]
        return actions[owner, torch.arange(obs.shape[0], device=obs.device)]


class SingleTaskAgent(Agent):
    """Base of a single-task reference, the second kind of learner: it takes the ``task``
    context only (:attr:`Agent.contexts`), so the trainer builds it with the run's ``tasks``,
    ``Agent(cfg, obs_dim, action_dim, device, seed, tasks=[...])``, trains it on batches that
    carry those tasks' rewards (``Batch.reward`` [N, T], the tasks' order) and draws no reward
    set for it. Subclasses build their per-task networks and implement ``update`` on
    ``batch.reward[:, t]`` for each task t; z is the task's one-hot (:meth:`z_for_task`)."""

    contexts: ClassVar[tuple[ContextKind, ...]] = ("task",)

    def __init__(self, cfg: Any, obs_dim: int, action_dim: int, device: str | torch.device,
                 seed: int, tasks: Sequence[str] = ("task",)) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed, z_dim=len(tasks))
        self.tasks = list(tasks)

    def z_for_task(self, task: str) -> torch.Tensor:
        """The one-hot [T] of ``task`` among the run's tasks (which learner acts)."""
        if task not in self.tasks:
            raise ValueError(f"task {task!r} was not trained; this run trained "
                             f"{', '.join(self.tasks)}")
        return torch.eye(len(self.tasks), device=self.device)[self.tasks.index(task)]

    def infer_z(self, context: TaskContext) -> torch.Tensor:
        """The one-hot [T] of the context's task (``task`` contexts only)."""
        if context.kind != "task":
            return super().infer_z(context)  # the one-line refusal
        return self.z_for_task(context.task)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        raise UserError(f"{type(self).__name__} is a single-task reference: it acts for the "
                        f"tasks it trained on ({', '.join(self.tasks)}), named by z_for_task; "
                        f"it infers no z from rewards")

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        raise UserError(f"{type(self).__name__} is a single-task reference: it trains on task "
                        f"rewards and has no z for a goal")

    @staticmethod
    def task_rewards(batch: Batch) -> torch.Tensor:
        """The batch's reward columns [N, T]; a batch without them is a one-line error."""
        if batch.reward is None:
            raise ValueError("a single-task reference needs batches with rewards (Batch.reward "
                             "[N, T]): the trainer attaches them to its dataset")
        return batch.reward
