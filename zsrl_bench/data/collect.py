"""Collect episodes with a policy and write them in the exact ExORL format.

``collect(domain, policy, episodes, root, seed)`` fills ``<root>/local/<domain>/<policy>/buffer/``
up to ``episodes`` episodes: rerunning continues after the episodes already on disk. Episode i
uses env seed (seed, i), so the data does not depend on where a collection was interrupted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from zsrl_bench.data.exorl import buffer_dir, episode_index, episode_name, write_episode
from zsrl_bench.data.policies import CollectionPolicy, make_policy
from zsrl_bench.envs import DomainEnv, get_domain


def run_episode(env: DomainEnv, policy: CollectionPolicy) -> dict[str, np.ndarray]:
    """One episode as ExORL stores it: T+1 rows of the five keys."""
    obs = env.reset()
    spec = env.spec
    observations, physics = [obs], [env.physics_state()]
    actions = [np.zeros(spec.action_dim, np.float32)]
    rewards = [0.0]
    done = False
    while not done:
        action = np.asarray(policy(obs), dtype=np.float32)
        next_obs, reward, done = env.step(action)
        policy.observe(obs, action, next_obs)
        observations.append(next_obs)
        actions.append(action)
        rewards.append(reward)
        physics.append(env.physics_state())
        obs = next_obs
    rows = len(observations)
    return {
        "observation": np.stack(observations).astype(np.float32),
        "action": np.stack(actions).astype(np.float32),
        "reward": np.asarray(rewards, np.float32).reshape(rows, 1),
        "discount": np.ones((rows, 1), np.float32),
        "physics": np.stack(physics).astype(np.float64),
    }


def existing_episodes(buffer: Path) -> int:
    """How many ExORL-named episodes a buffer already holds."""
    return sum(1 for p in buffer.glob("*.npz") if episode_index(p) is not None)


def collect(domain: str, policy_name: str, episodes: int, root: Path, seed: int = 0,
            dataset: str | None = None,
            progress: Callable[[int, int, float, float], None] | None = None) -> Path:
    """Collect until the dataset holds ``episodes`` episodes; returns the dataset folder.

    ``progress(done, total, steps_per_second, episode_return)`` is called after each episode.
    """
    spec = get_domain(domain).spec
    policy = make_policy(policy_name, spec, seed)
    dataset_path = root / "local" / domain / (dataset or policy_name)
    buffer = buffer_dir(dataset_path)
    buffer.mkdir(parents=True, exist_ok=True)
    start = existing_episodes(buffer)
    env = None
    for index in range(start, episodes):
        policy.begin_episode(index)
        # A fresh env per episode keeps episode i's initial state a function of (seed, i).
        env = get_domain(domain).make_env(spec.tasks[0], int(np.random.SeedSequence(
            [seed, index]).generate_state(1)[0]))
        began = time.perf_counter()
        episode = run_episode(env, policy)
        elapsed = time.perf_counter() - began
        length = len(episode["observation"]) - 1
        write_episode(buffer / episode_name(index, length), episode)
        if progress is not None:
            progress(index + 1, episodes, length / max(elapsed, 1e-9),
                     float(episode["reward"].sum()))
    return dataset_path
