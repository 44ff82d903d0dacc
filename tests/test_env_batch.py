"""The evaluation environments: the lean step path equals dm_control's, environments reused
across evaluations equal fresh ones, and stepping threads do not change a number."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from zsrl_bench.envs import get_domain, make_env
from zsrl_bench.envs.batch import LEAN_DOMAINS, EnvBatch
from zsrl_bench.training.evaluate import evaluate, make_eval_envs

# steps compared per task: the DMC episodes are 1000 steps, jaco's 250
STEPS = {"walker": 300, "quadruped": 150, "jaco": 250,  # jaco: to its time limit
         "point_mass_maze": 200, "cheetah": 150, "cartpole": 200}
ALL_TASKS = [(d, t) for d in STEPS for t in get_domain(d).spec.all_tasks]  # the field's too


def test_every_lean_domain_task_is_covered() -> None:
    assert len(ALL_TASKS) == 35 and set(LEAN_DOMAINS) == set(STEPS)  # 24 of ExORL, 11 more


@pytest.mark.parametrize("task", get_domain("point_mass_maze").spec.tasks)
def test_maze_rewards_at_the_target_equal_dm_control(task: str) -> None:
    """Random actions seldom reach a maze target: start both paths beside it, where the reward
    (and its control term) is large, and compare a short stretch of steps."""
    from zsrl_bench.envs.point_mass_maze import TARGETS

    batch = EnvBatch("point_mass_maze", [task])
    reference = make_env("point_mass_maze", task, 5)
    batch.reset([5])
    reference.reset()
    state = np.array([*TARGETS[task][:2], 0.01, -0.01])
    for physics in (batch.envs[0].physics, reference.physics):
        physics.set_state(state)
        physics.forward()
    rng = np.random.default_rng(1)
    rewards = []
    for _ in range(20):
        action = rng.uniform(-1, 1, (1, 2)).astype(np.float32)
        obs, reward, _ = batch.step(action, np.array([0]))
        ref_obs, ref_reward, _ = reference.step(action[0])
        np.testing.assert_allclose(obs[0], ref_obs, atol=1e-6)
        assert abs(reward[0] - ref_reward) <= 1e-9
        rewards.append(ref_reward)
    assert max(rewards) > 0.5  # the comparison was made where the reward is large


@pytest.mark.parametrize(("domain", "task"), ALL_TASKS)
def test_batch_equals_dm_control(domain: str, task: str) -> None:
    """Observations, rewards and done flags of two seeded episodes, on the same random actions,
    equal those of the dm_control environment (the lean path: MuJoCo stepped directly)."""
    seeds = [3, 4]
    batch = EnvBatch(domain, [task, task])
    references = [make_env(domain, task, s) for s in seeds]
    obs = batch.reset(seeds)
    expected = np.stack([env.reset() for env in references])
    np.testing.assert_array_equal(obs, expected)
    rng = np.random.default_rng(0)
    action_dim = get_domain(domain).spec.action_dim
    worst_obs = worst_reward = 0.0
    for _ in range(STEPS[domain]):
        actions = rng.uniform(-1.2, 1.2, (2, action_dim)).astype(np.float32)  # some clipped
        obs, rewards, done = batch.step(actions, np.arange(2))
        steps = [env.step(a) for env, a in zip(references, actions, strict=True)]
        worst_obs = max(worst_obs, float(np.abs(obs - np.stack([s[0] for s in steps])).max()))
        worst_reward = max(worst_reward, float(np.abs(rewards - [s[1] for s in steps]).max()))
        assert done.tolist() == [s[2] for s in steps]
        assert obs.dtype == np.float32 and obs.shape == (2, get_domain(domain).spec.obs_dim)
    assert worst_obs <= 1e-6 and worst_reward <= 1e-6, (worst_obs, worst_reward)


def test_lean_episode_ends_at_the_episode_length() -> None:
    batch = EnvBatch("walker", ["walk"])
    batch.reset([0])
    zero = np.zeros((1, 6), dtype=np.float32)
    for step in range(1, 1001):
        _, _, done = batch.step(zero, np.array([0]))
        assert bool(done[0]) == (step == 1000)


class _LinearAgent:
    """A deterministic stand-in policy: a = tanh(W [obs, z]) (the evaluation's only contract)."""

    goal_z_per_step = False

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int = 4) -> None:
        g = torch.Generator().manual_seed(0)
        self.weight = torch.randn(obs_dim + z_dim, action_dim, generator=g) * 0.3

    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return torch.tanh(torch.cat([obs, z], -1) @ self.weight)


def _z(tasks: list[str]) -> dict[str, torch.Tensor]:
    return {t: torch.full((4,), float(i) - 1.5) for i, t in enumerate(tasks)}


@pytest.mark.parametrize("domain", ["walker", "jaco"])
def test_reused_environments_equal_fresh_ones(domain: str) -> None:
    spec = get_domain(domain).spec
    agent = _LinearAgent(spec.obs_dim, spec.action_dim)
    tasks = list(spec.tasks[:2])
    envs = make_eval_envs(domain, tasks, 2)
    for step in (0, 500):  # two evaluations on the same environments
        reused = evaluate(agent, domain, _z(tasks), 2, seed=1, step=step, envs=envs)
        fresh = evaluate(agent, domain, _z(tasks), 2, seed=1, step=step,
                         envs=make_eval_envs(domain, tasks, 2))
        assert [r.returns for r in reused] == [r.returns for r in fresh]  # bit for bit
        # and dm_control's own stepping: equal but for the last bits of the vectorised rewards
        # (numpy's array exp vs its scalar one)
        dm = evaluate(agent, domain, _z(tasks), 2, seed=1, step=step,
                      envs=make_eval_envs(domain, tasks, 2, lean=False))
        np.testing.assert_allclose([r.returns for r in reused], [r.returns for r in dm],
                                   rtol=1e-12, atol=1e-12)
    assert reused[0].returns != evaluate(agent, domain, _z(tasks), 2, seed=1, step=0,
                                         envs=envs)[0].returns  # another step, other episodes


def test_one_or_two_stepping_threads_give_identical_returns() -> None:
    spec = get_domain("quadruped").spec
    agent = _LinearAgent(spec.obs_dim, spec.action_dim)
    tasks = list(spec.tasks)
    one = evaluate(agent, "quadruped", _z(tasks), 1, seed=2, step=0,
                   envs=make_eval_envs("quadruped", tasks, 1, workers=1))
    two = evaluate(agent, "quadruped", _z(tasks), 1, seed=2, step=0,
                   envs=make_eval_envs("quadruped", tasks, 1, workers=2))
    assert [r.returns for r in one] == [r.returns for r in two]


def test_envs_for_other_tasks_are_refused() -> None:
    spec = get_domain("walker").spec
    agent = _LinearAgent(spec.obs_dim, spec.action_dim)
    envs = make_eval_envs("walker", ["stand"], 1)
    with pytest.raises(ValueError, match="other tasks or episodes"):
        evaluate(agent, "walker", _z(["stand", "walk"]), 1, seed=0, step=0, envs=envs)
