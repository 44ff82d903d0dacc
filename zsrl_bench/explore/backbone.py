"""The off-policy backbone every exploration collector shares: URLB's DDPG and an in-memory replay.

- :class:`DDPGConfig`: URLB's DDPG hyperparameters (``agent/ddpg.yaml``, ``pretrain.yaml``); each
  collector's config extends it. Sources and deviations: ``docs/collectors.md``.
- :class:`Actor`, :class:`Critic`: URLB's state-based networks (a Linear-LayerNorm-Tanh trunk of
  width ``hidden_dim``, then one hidden ReLU layer); the two Q heads are one batched ensemble.
- :class:`EpisodeReplay`: episodes stored as ExORL rows, n-step samples drawn uniformly over the
  transitions of every stored episode (the running one included).
- :class:`ExplorationAgent`: the collection policy (``__call__``/``observe``/``begin_episode``),
  the DDPG update on an intrinsic reward that a subclass computes, per-row meta (skills), and
  ``state_dict``/``load_state_dict`` for checkpoints.

Shape letters: N = batch, o = observation dim, a = action dim, m = meta (skill/task) dim,
c = critic output dim (1, or APS's successor-feature dim), L = rows of one episode (T + 1).
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from zsrl_bench.data.policies import CollectionPolicy
from zsrl_bench.envs import DomainSpec
from zsrl_bench.nets.layers import (
    EnsembleMLP,
    clipped_gaussian_sample,
    orthogonal_init_,
    polyak_update_,
)


@dataclass
class DDPGConfig:
    """URLB's DDPG backbone; every default is URLB's (agent/ddpg.yaml, pretrain.yaml)."""

    lr: float = 1e-4  # Adam learning rate of every network
    critic_target_tau: float = 0.01  # Polyak rate of the critic target, every update
    update_every_steps: int = 2  # one update per this many env steps
    hidden_dim: int = 1024  # width of every hidden layer (actor, critic, intrinsic modules)
    # URLB's feature_dim: the trunk width for pixels only; for states the trunk is hidden_dim wide
    feature_dim: int = 50
    stddev: float = 0.2  # Gaussian exploration noise (URLB stddev_schedule, constant)
    stddev_clip: float = 0.3  # clip of the target-policy / actor-update noise
    nstep: int = 3  # n-step returns
    batch_size: int = 1024  # transitions per update
    discount: float = 0.99  # gamma
    num_seed_frames: int = 4000  # first env steps: uniform random actions and no updates
    replay_buffer_size: int = 1_000_000  # transitions kept (oldest whole episodes dropped)
    device: str = "cpu"  # torch device of the networks

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}


#: ``preset=cpu``: URLB's network sizes with a smaller batch and fewer updates per env step, so
#: that a 2-core CPU collects >= 100 walker steps/s with learning on (measured in
#: benchmarks/collect.py; choice and numbers in docs/collectors.md).
CPU_PRESETS: dict[str, dict[str, Any]] = {
    name: {"batch_size": 256, "update_every_steps": 20}
    for name in ("rnd", "aps", "proto", "diayn")}


#: Small nets, few seed frames: for tests and smoke runs only.
TINY: dict[str, Any] = {"hidden_dim": 32, "batch_size": 32, "num_seed_frames": 64,
                        "update_every_steps": 4,
                        "replay_buffer_size": 20_000}


class Actor(nn.Module):
    """Deterministic actor: Linear(o+m, h)-LayerNorm-Tanh-Linear(h, h)-ReLU-Linear(h, a)-tanh.

    forward: [N, o+m] -> mean action [N, a] in (-1, 1).
    """

    def __init__(self, in_dim: int, action_dim: int, hidden_dim: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden_dim), nn.LayerNorm(hidden_dim), nn.Tanh(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, action_dim))
        orthogonal_init_(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs))


class Critic(nn.Module):
    """Double critic: trunk Linear(o+m+a, h)-LayerNorm-Tanh; heads Linear(h, h)-ReLU-Linear(h, c).

    forward: obs [N, o+m], action [N, a] -> [2, N, c].
    """

    def __init__(self, in_dim: int, action_dim: int, hidden_dim: int, out_dim: int = 1):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(in_dim + action_dim, hidden_dim),
                                   nn.LayerNorm(hidden_dim), nn.Tanh())
        self.heads = EnsembleMLP(hidden_dim, [hidden_dim], out_dim, n=2)
        orthogonal_init_(self)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.heads(self.trunk(torch.cat([obs, action], dim=-1)))


@dataclass
class ReplayBatch:
    """n-step samples: obs [N, o], action [N, a], next_obs [N, o] (n steps later), discount
    [N, 1] (gamma^n: DMC episodes never terminate), meta [N, m] (the meta that chose ``action``;
    [N, 0] without one)."""

    obs: torch.Tensor
    action: torch.Tensor
    next_obs: torch.Tensor
    discount: torch.Tensor
    meta: torch.Tensor


class EpisodeReplay:
    """Episodes as ExORL rows (row 0: reset observation, zero action), one slot per episode.

    Slots are allocated as needed up to ``capacity // (L - 1)`` episodes; then the oldest
    episode's slot is reused (URLB also drops whole episodes, oldest first). Row t of a slot holds
    observation[t], action[t] and the meta that chose action[t] (row 0: the first action's meta).
    """

    def __init__(self, obs_dim: int, action_dim: int, meta_dim: int, rows_per_episode: int,
                 capacity: int, nstep: int):
        self.rows_per_episode = rows_per_episode
        self.max_slots = max(1, capacity // max(rows_per_episode - 1, 1))
        self.nstep = nstep
        self._dims = {"obs": obs_dim, "action": action_dim, "meta": meta_dim}
        self._arrays = {k: np.zeros((0, rows_per_episode, d), np.float32)
                        for k, d in self._dims.items()}
        self.lengths = np.zeros(0, np.int64)  # rows stored per slot
        self.episodes = 0  # episodes started so far (slot of episode e: e % max_slots)
        self._slot = -1

    def __len__(self) -> int:
        """Stored transitions."""
        return int(np.maximum(self.lengths - 1, 0).sum())

    def _grow(self, slots: int) -> None:
        for key, array in self._arrays.items():
            grown = np.zeros((slots, self.rows_per_episode, self._dims[key]), np.float32)
            grown[:len(array)] = array
            self._arrays[key] = grown
        self.lengths = np.concatenate([self.lengths, np.zeros(slots - len(self.lengths),
                                                              np.int64)])

    def start_episode(self, index: int | None = None) -> None:
        """Begin episode ``index`` (default: the next one) in slot ``index % max_slots``."""
        if index is not None:
            self.episodes = index
        self._slot = self.episodes % self.max_slots
        if self._slot >= len(self.lengths):
            self._grow(min(self.max_slots, max(4, 2 * len(self.lengths), self._slot + 1)))
        self.lengths[self._slot] = 0  # drops the oldest episode once every slot is in use
        self.episodes += 1

    def add_row(self, obs: np.ndarray, action: np.ndarray, meta: np.ndarray | None) -> None:
        row = self.lengths[self._slot]
        if row >= self.rows_per_episode:
            raise ValueError(f"episode longer than {self.rows_per_episode - 1} steps")
        self._arrays["obs"][self._slot, row] = obs
        self._arrays["action"][self._slot, row] = action
        if meta is not None:
            self._arrays["meta"][self._slot, row] = meta
        self.lengths[self._slot] = row + 1

    def add_episode(self, index: int, obs: np.ndarray, action: np.ndarray,
                    meta: np.ndarray | None) -> None:
        """Stored episode ``index``: obs [L, o], action [L, a], meta [L, m] or None."""
        self.start_episode(index)
        rows = len(obs)
        if rows > self.rows_per_episode:
            raise ValueError(f"episode of {rows} rows; slots hold {self.rows_per_episode}")
        self._arrays["obs"][self._slot, :rows] = obs
        self._arrays["action"][self._slot, :rows] = action
        if meta is not None:
            self._arrays["meta"][self._slot, :rows] = meta
        self.lengths[self._slot] = rows

    def can_sample(self) -> bool:
        return bool(np.any(self.lengths > self.nstep))

    def sample(self, batch_size: int, rng: np.random.Generator, discount: float,
               device: torch.device) -> ReplayBatch:
        """Uniform over every stored n-step window (start rows 1..len-n of each slot)."""
        counts = np.maximum(self.lengths - self.nstep, 0)
        ends = np.cumsum(counts)
        u = rng.integers(0, ends[-1], size=batch_size)
        slot = np.searchsorted(ends, u, side="right")
        idx = u - (ends[slot] - counts[slot]) + 1  # B start rows, each in 1..len-n
        obs, action, meta = self._arrays["obs"], self._arrays["action"], self._arrays["meta"]

        def tensor(x: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(x).to(device)

        return ReplayBatch(
            obs=tensor(obs[slot, idx - 1]), action=tensor(action[slot, idx]),
            next_obs=tensor(obs[slot, idx + self.nstep - 1]),
            discount=torch.full((batch_size, 1), discount ** self.nstep, device=device),
            meta=tensor(meta[slot, idx]))


class ExplorationAgent(CollectionPolicy):
    """URLB's DDPG collecting with an intrinsic reward; subclasses supply the reward.

    Per env step (URLB's loop): resample the meta when due, act (uniform during the first
    ``num_seed_frames`` steps, else actor mean + N(0, stddev) clipped to [-1, 1]), store the
    transition, and every ``update_every_steps`` steps after the seed frames run one update:
    the subclass trains its own module and returns the batch's intrinsic reward, then the double
    critic takes an n-step TD step and the actor a step on -min(Q1, Q2).

    Subclass hooks: ``meta_key``/``meta_dim``/``meta_every``/``sample_meta`` (skills),
    ``critic_out_dim``/``q_value`` (APS's successor features), ``intrinsic_reward``,
    ``after_update`` (extra target nets), ``extra_state``/``load_extra_state``.
    """

    config_cls: ClassVar[type] = DDPGConfig
    stateful: ClassVar[bool] = True
    meta_key: ClassVar[str | None] = None  # name of the per-row meta key (skill, task)
    critic_out_dim: ClassVar[int] = 1

    def __init__(self, spec: DomainSpec, seed: int, cfg: DDPGConfig):
        super().__init__(spec, seed)
        # One stream per (seed, policy): datasets of two policies share no random actions.
        numpy_seed, init_seed, noise_seed = np.random.SeedSequence(
            [seed, zlib.crc32(self.policy_name.encode())]).generate_state(3)
        self.rng = np.random.default_rng(numpy_seed)
        self.cfg = cfg
        self.device = torch.device(cfg.device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(noise_seed))
        self.step = 0  # env steps taken (URLB's global_step)
        self.updates = 0
        self._meta: np.ndarray | None = None
        self._episode_started = False
        self._episode_index: int | None = None
        self._reward_sum = torch.zeros((), device=self.device)  # intrinsic reward since stats()
        self._reward_count = 0
        self.modules: dict[str, nn.Module] = {}
        self.optimizers: dict[str, torch.optim.Optimizer] = {}
        in_dim = spec.obs_dim + self.meta_dim
        with torch.random.fork_rng(devices=[]):
            # network init depends on (seed, policy) only; the CPU generator alone is seeded
            torch.default_generator.manual_seed(int(init_seed))
            self.actor = self.add_module("actor", Actor(in_dim, spec.action_dim, cfg.hidden_dim))
            self.critic = self.add_module(
                "critic", Critic(in_dim, spec.action_dim, cfg.hidden_dim, self.critic_out_dim))
            self.critic_target = self.add_module(
                "critic_target", Critic(in_dim, spec.action_dim, cfg.hidden_dim,
                                        self.critic_out_dim), optimize=False)
            self.critic_target.load_state_dict(self.critic.state_dict())
            self.build(spec, cfg)
        self.replay = EpisodeReplay(spec.obs_dim, spec.action_dim, self.meta_dim,
                                    spec.episode_length + 1, cfg.replay_buffer_size, cfg.nstep)

    # ----- subclass hooks -----
    @property
    def meta_dim(self) -> int:
        return 0

    @property
    def meta_every(self) -> int | None:
        """Resample the meta when ``step % meta_every == 0`` (and at every episode start)."""
        return None

    def sample_meta(self) -> np.ndarray:
        raise NotImplementedError

    def build(self, spec: DomainSpec, cfg: Any) -> None:
        """Create the intrinsic-reward modules (``add_module``); runs under the init seed."""

    def intrinsic_reward(self, batch: ReplayBatch) -> torch.Tensor:
        """Train the intrinsic module on ``batch`` and return its reward [N, 1] (no grad)."""
        raise NotImplementedError

    def q_value(self, critic_out: torch.Tensor, meta: torch.Tensor) -> torch.Tensor:
        """[2, N, c] critic outputs -> [2, N, 1] Q values."""
        return critic_out

    def after_update(self) -> None:
        """Extra target-network updates, after the critic target's."""

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    # ----- plumbing -----
    def add_module(self, name: str, module: nn.Module, optimize: bool = True,
                   params: list[nn.Parameter] | None = None) -> Any:
        """Register a module for checkpoints (and an Adam optimizer unless ``optimize=False``)."""
        module = module.to(self.device)
        self.modules[name] = module
        if optimize:
            trainable = [p for p in (params if params is not None else module.parameters())
                         if p.requires_grad]
            # The fused kernel: the same Adam, several times faster on CPU for 1024-wide nets.
            self.optimizers[name] = torch.optim.Adam(trainable, lr=self.cfg.lr, fused=True)
        return module

    def hyperparameters(self) -> dict[str, Any]:
        return dataclasses.asdict(self.cfg)

    def extra_keys(self) -> dict[str, int]:
        return {self.meta_key: self.meta_dim} if self.meta_key else {}

    def row_extras(self) -> dict[str, np.ndarray]:
        if not self.meta_key:
            return {}
        return {self.meta_key: self._current_meta().copy()}

    def replay_episodes(self) -> int:
        return self.replay.max_slots

    def _current_meta(self) -> np.ndarray:
        if self._meta is None:
            self._meta = self.sample_meta()
        return self._meta

    def _with_meta(self, obs: torch.Tensor, meta: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs, meta], dim=-1) if self.meta_dim else obs

    def begin_episode(self, episode_index: int) -> None:
        self._meta = None  # URLB draws a fresh meta at every reset
        self._episode_started = False
        self._episode_index = episode_index

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        every = self.meta_every
        if self.meta_key and (self._meta is None or (every and self.step % every == 0)):
            self._meta = self.sample_meta()
        if self.step < self.cfg.num_seed_frames:
            return self.rng.uniform(-1.0, 1.0, self.spec.action_dim).astype(np.float32)
        with torch.no_grad():
            x = torch.as_tensor(obs, device=self.device).unsqueeze(0)
            if self.meta_key:
                x = self._with_meta(x, torch.as_tensor(self._meta, device=self.device)[None])
            mean = self.actor(x)[0].cpu().numpy()
        noise = self.rng.normal(0.0, self.cfg.stddev, self.spec.action_dim)
        return np.clip(mean + noise, -1.0, 1.0).astype(np.float32)

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        meta = self._current_meta() if self.meta_key else None
        if not self._episode_started:
            self.replay.start_episode(self._episode_index)
            self.replay.add_row(obs, np.zeros(self.spec.action_dim, np.float32), meta)
            self._episode_started = True
        self.replay.add_row(next_obs, action, meta)
        if (self.step >= self.cfg.num_seed_frames and self.step % self.cfg.update_every_steps == 0
                and self.replay.can_sample()):
            self.update()
        self.step += 1

    def absorb_episode(self, index: int, episode: dict[str, np.ndarray],
                       count_steps: bool) -> None:
        """Put stored episode ``index`` back into the replay (on resume); no learning.

        ``count_steps`` also advances the env-step counter (episodes the checkpoint never saw).
        """
        meta = episode.get(self.meta_key) if self.meta_key else None
        self.replay.add_episode(index, episode["observation"], episode["action"], meta)
        if count_steps:
            self.step += len(episode["observation"]) - 1

    def update(self) -> None:
        cfg = self.cfg
        batch = self.replay.sample(cfg.batch_size, self.rng, cfg.discount, self.device)
        reward = self.intrinsic_reward(batch)  # N x 1
        obs = self._with_meta(batch.obs, batch.meta)
        next_obs = self._with_meta(batch.next_obs, batch.meta)
        with torch.no_grad():
            next_action = clipped_gaussian_sample(self.actor(next_obs), cfg.stddev,
                                                  cfg.stddev_clip, self.generator)
            target_q = self.q_value(self.critic_target(next_obs, next_action), batch.meta)
            target = reward + batch.discount * target_q.min(dim=0).values  # N x 1
        q = self.q_value(self.critic(obs, batch.action), batch.meta)  # 2 x N x 1
        critic_loss = (q - target).square().mean(dim=(1, 2)).sum()  # mse(Q1) + mse(Q2)
        self.optimizers["critic"].zero_grad(set_to_none=True)
        critic_loss.backward()
        self.optimizers["critic"].step()

        action = clipped_gaussian_sample(self.actor(obs), cfg.stddev, cfg.stddev_clip,
                                         self.generator)
        actor_loss = -self.q_value(self.critic(obs, action), batch.meta).min(dim=0).values.mean()
        actor_params = list(self.actor.parameters())
        # Gradients for the actor only: the critic's weight gradients would be discarded anyway.
        grads = torch.autograd.grad(actor_loss, actor_params)
        for param, grad in zip(actor_params, grads, strict=True):
            param.grad = grad
        self.optimizers["actor"].step()

        polyak_update_(self.critic_target, self.critic, cfg.critic_target_tau)
        self.after_update()
        self.updates += 1
        self._reward_sum += reward.mean().detach()
        self._reward_count += 1

    def stats(self) -> dict[str, Any]:
        """Since the last call: mean intrinsic reward of the update batches; and counters."""
        mean = (float(self._reward_sum) / self._reward_count) if self._reward_count else None
        self._reward_sum.zero_()
        self._reward_count = 0
        return {"intrinsic_reward": mean, "updates": self.updates, "env_steps": self.step,
                "replay_transitions": len(self.replay)}

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimizers, counters, RNGs, the current meta and the subclass's state.

        The replay is not included: the collector rebuilds it from the dataset's episode files.
        """
        return {
            "step": self.step, "updates": self.updates,
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "numpy_rng": self.rng.bit_generator.state,
            "torch_generator": self.generator.get_state(),
            "meta": None if self._meta is None else torch.from_numpy(self._meta.copy()),
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.step, self.updates = int(state["step"]), int(state["updates"])
        for key, module in self.modules.items():
            module.load_state_dict(state["modules"][key])
        for key, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][key])
        self.rng.bit_generator.state = state["numpy_rng"]
        self.generator.set_state(state["torch_generator"])
        self._meta = None if state["meta"] is None else state["meta"].numpy().copy()
        self.load_extra_state(state["extra"])
