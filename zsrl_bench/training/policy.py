"""A trained run as a zero-shot policy, from Python: load it, infer z for any task, act.

    policy = ZeroShotPolicy.load("results/runs/walker/local-random/full/fb/seed_0")
    z = policy.infer_z(reward=my_reward)                  # f(physics) or f(obs, action, next_obs)
    z = policy.infer_z(observations=next_obs, rewards=r)  # labelled samples [n, o], [n]
    z = policy.infer_z(goal=goal_obs)                     # a goal observation [o]
    action = policy.act(obs, z)                           # obs [o] or [E, o] -> [a] or [E, a]
    returns = policy.evaluate(z, reward=my_reward)        # episodes in the run's domain

The same run, checkpoint and inference the trainer and ``zsrl eval`` use (the run's dataset is
loaded, for the reward-labelled samples).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from zsrl_bench.envs.custom_reward import CustomReward, as_reward
from zsrl_bench.training.evaluate import evaluate
from zsrl_bench.training.reevaluate import saved_train_config
from zsrl_bench.training.trainer import Trainer

RewardLike = str | Callable[..., Any] | CustomReward


class ZeroShotPolicy:
    """A run's latest checkpoint with its dataset: ``infer_z`` for a new task, ``act``."""

    def __init__(self, trainer: Trainer, step: int):
        self.trainer = trainer
        self.agent = trainer.agent
        self.step = step  # the updates the checkpoint holds
        self.domain = trainer.cfg.domain
        self.device = trainer.device

    @classmethod
    def load(cls, run_dir: str | os.PathLike, device: str | None = None,
             data_root: str | None = None) -> ZeroShotPolicy:
        """The run in ``run_dir`` at its latest checkpoint (on ``device``; its dataset from
        ``data_root``, default: where it was trained from)."""
        cfg = saved_train_config(run_dir)
        cfg.progress = False
        if device is not None:
            cfg.device = device
        if data_root is not None:
            cfg.data_root = data_root
        trainer = Trainer(cfg)
        trainer.setup()
        return cls(trainer, trainer.restore())

    def infer_z(self, reward: RewardLike | None = None, *, observations: Any = None,
                rewards: Any = None, goal: Any = None) -> torch.Tensor:
        """z [d] from exactly one of: a reward function (labels the run's reward-inference
        rows, as ``zsrl eval reward=``), labelled samples (``observations`` [n, o] of the
        rewarded states with ``rewards`` [n]), or a ``goal`` observation [o]."""
        given = [reward is not None, observations is not None or rewards is not None,
                 goal is not None]
        if sum(given) != 1:
            raise ValueError("give one of reward=, observations= with rewards=, or goal=")
        if reward is not None:
            return self.agent.infer_z(self.trainer.contexts.for_reward(as_reward(reward)))
        if goal is not None:
            return self.agent.infer_z_from_goal(self._tensor(goal))
        if observations is None or rewards is None:
            raise ValueError("observations= and rewards= go together")
        obs, values = self._tensor(observations), self._tensor(rewards).reshape(-1)
        if obs.ndim != 2 or obs.shape[0] != values.shape[0] or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observations {tuple(obs.shape)} and rewards "
                             f"{tuple(values.shape)}: expected [n, {self.obs_dim}] and [n] "
                             f"({self.domain}'s observations)")
        return self.agent.infer_z_from_rewards(obs, values)

    @property
    def obs_dim(self) -> int:
        """The width o of the observations the run trained on."""
        return int(self.trainer.dataset.observations.shape[1])

    @property
    def z_dim(self) -> int:
        """The width d of this run's z."""
        return int(self.agent.z_dim)

    def _check_act(self, batch: torch.Tensor, z: torch.Tensor) -> None:
        if batch.ndim != 2 or batch.shape[1] != self.obs_dim:
            raise ValueError(f"obs {tuple(batch.shape)}: expected [{self.obs_dim}] or "
                             f"[E, {self.obs_dim}] ({self.domain}'s observations)")
        if z.ndim != 1 or z.shape[0] != self.z_dim:
            raise ValueError(f"z {tuple(z.shape)}: expected [{self.z_dim}], as infer_z returns "
                             f"it for this run")

    def act(self, obs: Any, z: torch.Tensor) -> np.ndarray:
        """The policy's action for ``obs`` [o] (or a batch [E, o]) and z [d]: [a] (or [E, a])."""
        batch = self._tensor(obs)
        single = batch.ndim == 1
        batch = batch.reshape(1, -1) if single else batch
        z = torch.as_tensor(z, dtype=torch.float32, device=self.device)
        self._check_act(batch, z)
        actions = self.agent.act(batch, z.expand(batch.shape[0], -1))
        out = actions.cpu().numpy()
        return out[0] if single else out

    def evaluate(self, z: torch.Tensor, episodes: int = 10, reward: RewardLike | None = None,
                 task: str | None = None, seed: int = 0) -> list[float]:
        """Returns of ``episodes`` episodes acting with z, in the environment of ``task``
        (default: the run's first task), scored by ``reward`` (default: that task's reward)."""
        task = task or self.trainer.tasks[0]
        results = evaluate(self.agent, self.domain, {task: z.to(self.device)}, episodes, seed,
                           self.step, self.device,
                           reward=as_reward(reward) if reward is not None else None)
        return results[0].returns

    def _tensor(self, values: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(values, np.float32), device=self.device)
