"""End-to-end learning check on the toy segment MDP: a zero-shot FB policy beats random."""

from __future__ import annotations

import torch

from algorithms.fb import FBAgent, FBConfig
from tests.toy_mdp import (
    ACTION_DIM,
    OBS_DIM,
    TASKS,
    random_policy_return,
    sample_batch,
    toy_dataset,
    toy_reward,
    train,
    zero_shot_return,
)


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
