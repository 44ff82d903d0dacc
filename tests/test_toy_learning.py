"""End-to-end learning check on the toy segment MDP: zero-shot policies beat random.

FB, VCFB, MCFB, SF-LAP and HILP each train on the same offline data for a few hundred updates
with small nets and fast rates, infer z from 2,000 labelled transitions per task and must beat a
uniform random policy by 10 (of about 27 reachable) on both tasks.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch

from algorithms.fb import FBAgent, FBConfig
from tests.agent_checks import one_thread  # noqa: F401 (fixture)
from tests.toy_mdp import (
    ACTION_DIM,
    OBS_DIM,
    TASKS,
    random_policy_return,
    sample_batch,
    toy_dataset,
    toy_goal_rows,
    toy_reward,
    train,
    zero_shot_return,
)
from zsrl_bench.agents import registry

_FB_NETS = dict(f_preprocessor_dims=(64, 32), f_hidden_dim=64, b_hidden_dim=64, lr_f=1e-3,
                lr_b=1e-3)
_SF_NETS = dict(psi_preprocessor_dims=(64, 32), psi_hidden_dim=64, phi_hidden_dim=64,
                lr_psi=1e-3)
_COMMON = dict(z_dim=32, actor_preprocessor_dims=(64, 32), actor_hidden_dim=64, batch_size=256,
               lr_actor=1e-3, gamma=0.9, tau=0.05)
# per method: (updates, settings on top of _COMMON). VCFB/MCFB: a smaller batch, as each update
# evaluates F at 12 actions per state; HILP: z_dim 8, faster phi, a shorter value horizon and
# more updates (its features are learned first). Checked on agent seeds 0-4 (0-2 for VCFB/MCFB)
# with one thread: the worst return is 22 for HILP (11.6 at 300 updates) and 26.8 for the others.
TOY_SETTINGS: dict[str, tuple[int, dict[str, Any]]] = {
    "vcfb": (200, {**_FB_NETS, "batch_size": 128}),
    "mcfb": (200, {**_FB_NETS, "batch_size": 128}),
    "sf_lap": (300, _SF_NETS),
    "hilp": (400, {**_SF_NETS, "z_dim": 8, "lr_features": 1e-3, "hilp_gamma": 0.9}),
}


def test_toy_dataset_is_deterministic_and_consistent():
    a, b = toy_dataset(500, seed=3), toy_dataset(500, seed=3)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert a["obs"].shape == (500, OBS_DIM) and a["action"].shape == (500, ACTION_DIM)
    # within an episode, s'_t is s_{t+1} and a'_t is a_{t+1}
    assert torch.equal(a["next_obs"][:49], a["obs"][1:50])
    assert torch.equal(a["next_action"][:49], a["action"][1:50])
    batch = sample_batch(a, 16, torch.Generator().manual_seed(0))
    assert torch.equal(batch.obs, a["obs"][batch.index])
    for task in TASKS:
        r = toy_reward(a["next_obs"], task)
        assert 0.05 < r.mean().item() < 0.5  # each task is rewarded somewhere in the data


def test_fb_zero_shot_beats_random_policy():
    torch.manual_seed(0)
    data = toy_dataset(20_000, seed=0)
    cfg = FBConfig(z_dim=32, f_preprocessor_dims=(64, 32), f_hidden_dim=64, b_hidden_dim=64,
                   actor_preprocessor_dims=(64, 32), actor_hidden_dim=64, batch_size=256,
                   lr_f=1e-3, lr_b=1e-3, lr_actor=1e-3, gamma=0.9, tau=0.05)
    agent = FBAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=0)
    metrics = train(agent, data, n_updates=300, batch_size=cfg.batch_size, seed=0)
    assert all(torch.isfinite(v) for v in metrics.values())
    for task in TASKS:
        fb_return = zero_shot_return(agent, data, task, n_labels=2000)
        random_return = random_policy_return(task)
        # HORIZON is 30; the optimal mean return from the starts is about 27, random about 3-5
        assert fb_return > random_return + 10.0, (task, fb_return, random_return)


@pytest.mark.usefixtures("one_thread")
@pytest.mark.parametrize("name", sorted(TOY_SETTINGS))
def test_zero_shot_beats_random_policy(name):
    torch.manual_seed(0)
    data = toy_dataset(20_000, seed=0)
    spec = registry.get(name)
    n_updates, settings = TOY_SETTINGS[name]
    cfg = spec.config_cls(**{**_COMMON, **settings})
    agent = spec.agent_cls(cfg, OBS_DIM, ACTION_DIM, "cpu", 0)
    agent.prepare(toy_goal_rows(data))  # HILP's future-state goals; a no-op for the others
    metrics = train(agent, data, n_updates=n_updates, batch_size=cfg.batch_size, seed=0)
    assert all(torch.isfinite(v) for v in metrics.values())
    for task in TASKS:
        agent_return = zero_shot_return(agent, data, task, n_labels=2000)
        random_return = random_policy_return(task)
        assert agent_return > random_return + 10.0, (name, task, agent_return, random_return)
