"""Zero-shot evaluation against the physics floor; prints one JSON object.

    python benchmarks/eval_speed.py [algorithm=fb] [domain=walker] [episodes=10] [device=cpu]
        [preset=<name>] [one_at_a_time=true] [threads=<n>] [compile_act=false]

For E = tasks x episodes environments of one evaluation (paper settings: 4 tasks x 10), times:
- ``physics_s``: MuJoCo alone, the same substeps per env step, precomputed actions;
- ``floor_s``: the lean stepping path with precomputed actions (physics + observations + rewards,
  no policy): the floor an evaluation can reach;
- ``policy_s``: ``act`` alone on [E, o] batches, one call per env step;
- ``eval_s``: the project's evaluation (``evaluate`` with environments built once and reused;
  ``build_envs_s`` is that one-off cost);
- ``dm_control_batched_s``: the same batched evaluation stepping dm_control environments (the
  project's evaluation before the lean path), built fresh as it did;
- ``one_at_a_time_s``: one dm_control environment at a time, one ``act`` per step (the
  references' way; ``one_at_a_time=false`` skips it).
The split: physics, observation/reward building (floor - physics), network (policy), Python
overhead (eval - floor - policy); the ratios check eval <= 1.5 x (floor + policy).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import run_script  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.agents import registry  # noqa: E402
from zsrl_bench.core.config import parse  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402
from zsrl_bench.envs.batch import EnvBatch  # noqa: E402
from zsrl_bench.nets.layers import sqrt_d_normalize  # noqa: E402
from zsrl_bench.training.evaluate import (  # noqa: E402
    eval_layout,
    eval_seeds,
    evaluate,
    make_eval_envs,
    rollout,
)
from zsrl_bench.training.trainer import TrainConfig, algorithm_config  # noqa: E402


@dataclass
class EvalSpeedConfig:
    algorithm: str = "fb"  # a registered method (paper settings unless preset=)
    domain: str = "walker"  # walker | quadruped | jaco
    episodes: int = 10  # episodes per task
    device: str = "cpu"
    preset: str | None = None  # e.g. tiny for a smoke run
    one_at_a_time: bool = True  # also time the references' one-env-at-a-time evaluation
    threads: int | None = None  # torch.set_num_threads
    compile_act: bool = False  # BREEZE: act's sampling loop as one compiled graph
    seed: int = 0


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timed(fn: Any, device: torch.device) -> float:
    _sync(device)  # earlier queued GPU work is not charged to fn
    began = time.perf_counter()
    fn()
    _sync(device)
    return time.perf_counter() - began


def physics_only(envs: EnvBatch, actions: np.ndarray, seeds: list[int]) -> None:
    """MuJoCo's substeps with precomputed actions: no observations, rewards or policy."""
    envs.reset(seeds)
    pairs = [(model, data, n) for (model, data), n in zip(envs.mujoco_pairs, envs.substeps,
                                                           strict=True)]
    for t in range(actions.shape[0]):
        for (model, data, n), action in zip(pairs, actions[t], strict=True):
            data.ctrl[:] = action
            mujoco.mj_step(model, data, n)


def floor(envs: EnvBatch, actions: np.ndarray, seeds: list[int]) -> None:
    """The lean step path with precomputed actions (no policy)."""
    envs.reset(seeds)
    index = np.arange(len(envs))
    for t in range(actions.shape[0]):
        envs.step(actions[t], index)


def one_env_at_a_time(agent: Any, domain: str, tasks: list[str], episodes: int, seed: int,
                      z_by_task: dict[str, torch.Tensor], device: torch.device) -> None:
    """The references' evaluation: one dm_control environment, one ``act`` call per step, the
    same episodes (seeds) as the batched evaluation at step 0."""
    owners = eval_layout(tasks, episodes)
    for owner, seed_ in zip(owners, eval_seeds(tasks, episodes, seed, 0), strict=True):
        single = EnvBatch(domain, [tasks[owner]], lean=False)
        rollout(agent, single, [seed_], z_by_task[tasks[owner]][None], device)


def policy_only(agent: Any, obs: torch.Tensor, z: torch.Tensor, steps: int) -> None:
    for _ in range(steps):
        agent.act(obs, z)


def bench(cfg: EvalSpeedConfig) -> dict[str, Any]:
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = torch.device(cfg.device)
    domain = get_domain(cfg.domain)
    spec = domain.spec
    if spec.goal_conditioned:
        raise SystemExit(f"domain {cfg.domain}: pick a reward-task domain (walker, quadruped, "
                         f"jaco)")
    tasks = list(spec.tasks)
    train = TrainConfig(algorithm=cfg.algorithm, domain=cfg.domain, preset=cfg.preset)
    agent_cfg = algorithm_config(train)
    if cfg.compile_act:
        if not hasattr(agent_cfg, "compile_act"):
            raise SystemExit(f"compile_act=true: {cfg.algorithm} has no compile_act option")
        agent_cfg.compile_act = True
    agent = registry.get(cfg.algorithm).agent_cls(agent_cfg, spec.obs_dim, spec.action_dim,
                                                  device, cfg.seed)
    g = torch.Generator().manual_seed(cfg.seed)
    z_by_task = {t: sqrt_d_normalize(torch.randn(agent.z_dim, generator=g)).to(device)
                 for t in tasks}
    seeds = eval_seeds(tasks, cfg.episodes, cfg.seed, 0)
    steps = spec.episode_length
    rng = np.random.default_rng(cfg.seed)
    n_envs = len(tasks) * cfg.episodes
    actions = rng.uniform(-1, 1, (steps, n_envs, spec.action_dim))

    out: dict[str, Any] = {"algorithm": cfg.algorithm, "domain": cfg.domain,
                           "device": str(device), "tasks": tasks,
                           "episodes_per_task": cfg.episodes, "envs": n_envs,
                           "env_steps": n_envs * steps, "preset": cfg.preset,
                           "compile_act": cfg.compile_act,
                           "torch_threads": torch.get_num_threads(),
                           "machine": platform.processor() or platform.machine()}
    began = time.perf_counter()
    envs = make_eval_envs(cfg.domain, tasks, cfg.episodes)
    out["build_envs_s"] = time.perf_counter() - began
    out["lean_path"] = envs.lean
    low, high = envs.envs[0]._low, envs.envs[0]._high
    out["physics_s"] = _timed(lambda: physics_only(envs, low + (actions + 1) * 0.5 * (high - low),
                                                   seeds), device)
    out["floor_s"] = _timed(lambda: floor(envs, actions, seeds), device)
    owners = eval_layout(tasks, cfg.episodes)
    z = torch.stack([z_by_task[tasks[t]] for t in owners]).to(device)
    obs = torch.as_tensor(envs.reset(seeds), device=device)
    began = time.perf_counter()
    policy_only(agent, obs, z, 3)  # warm-up: allocator, lazy init, compile_act's compilation
    _sync(device)
    out["policy_warmup_s"] = time.perf_counter() - began
    out["policy_s"] = _timed(lambda: policy_only(agent, obs, z, steps), device)
    results: list[Any] = []
    # stochastic policies (BREEZE's candidates, the floor) draw from the agent's generator: both
    # evaluations start from the same state so that their returns can be compared
    generators = [g for g in vars(agent).values() if isinstance(g, torch.Generator)]
    start = [g.get_state() for g in generators]
    out["eval_s"] = _timed(lambda: results.append(evaluate(
        agent, cfg.domain, z_by_task, cfg.episodes, cfg.seed, 0, device, envs=envs)), device)

    def dm_control_batched() -> None:
        fresh = make_eval_envs(cfg.domain, tasks, cfg.episodes, lean=False)
        for g, state in zip(generators, start, strict=True):
            g.set_state(state)
        results.append(evaluate(agent, cfg.domain, z_by_task, cfg.episodes, cfg.seed, 0, device,
                                envs=fresh))

    out["dm_control_batched_s"] = _timed(dm_control_batched, device)
    lean_returns = np.array([r.returns for r in results[0]])
    dm_returns = np.array([r.returns for r in results[1]])
    out["returns_equal_to_dm_control"] = bool((lean_returns == dm_returns).all())
    out["returns_max_abs_diff_vs_dm_control"] = float(np.abs(lean_returns - dm_returns).max())
    if cfg.one_at_a_time:
        out["one_at_a_time_s"] = _timed(lambda: one_env_at_a_time(
            agent, cfg.domain, tasks, cfg.episodes, cfg.seed, z_by_task, device), device)
    physics, floor_s, policy = out["physics_s"], out["floor_s"], out["policy_s"]
    out["split_s"] = {"physics": physics, "observation_reward": floor_s - physics,
                      "network": policy, "python_overhead": out["eval_s"] - floor_s - policy}
    out["eval_over_floor_plus_policy"] = out["eval_s"] / (floor_s + policy)
    out["speedup_vs_dm_control_batched"] = out["dm_control_batched_s"] / out["eval_s"]
    if "one_at_a_time_s" in out:
        out["speedup_vs_one_at_a_time"] = out["one_at_a_time_s"] / out["eval_s"]
    out["targets"] = {"eval_within_1.5x_floor_plus_policy":
                      out["eval_over_floor_plus_policy"] <= 1.5,
                      "at_least_3x_faster_than_dm_control_batched":
                      out["speedup_vs_dm_control_batched"] >= 3.0}
    return {k: round(v, 3) if isinstance(v, float) and not k.endswith("_diff_vs_dm_control")
            else v for k, v in out.items()}


def main(argv: list[str]) -> None:
    cfg = parse(EvalSpeedConfig, argv)
    result = bench(cfg)
    result["split_s"] = {k: round(v, 3) for k, v in result["split_s"].items()}
    print(json.dumps(result))


if __name__ == "__main__":
    sys.exit(run_script(main, EvalSpeedConfig, __doc__))
