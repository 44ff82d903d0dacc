"""Exploration collectors: intrinsic rewards on tiny inputs, ExORL-format output, resume."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from zsrl_bench.cli.app import main
from zsrl_bench.core.errors import UserError
from zsrl_bench.data import collect as collect_module
from zsrl_bench.data.collect import checkpoint_path, collect
from zsrl_bench.data.dataset import load_raw
from zsrl_bench.data.exorl import KEYS, episode_files, episode_index, read_episode
from zsrl_bench.data.policies import make_policy
from zsrl_bench.envs import get_domain
from zsrl_bench.explore.backbone import EpisodeReplay
from zsrl_bench.explore.diayn import Discriminator, diayn_reward, discriminator_loss
from zsrl_bench.explore.particle import (
    RunningMeanStd,
    knn_distances,
    particle_entropy_reward,
)
from zsrl_bench.explore.proto import sinkhorn_knopp
from zsrl_bench.explore.rnd import RNDModule

WALKER = get_domain("walker").spec
LEARNING = ("rnd", "aps", "proto", "diayn")
EXTRA_KEY = {"aps": ("task", 4), "diayn": ("skill", 4)}  # the tiny presets' widths


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Tiny networks on a busy 2-core machine: one torch thread avoids spin-waiting."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    """One tiny-preset walker episode per learning policy (treat as read-only)."""
    root = tmp_path_factory.mktemp("explore")
    for policy in LEARNING:
        collect("walker", policy, 1, root, seed=0, preset="tiny", log=lambda _: None)
    return root


# ----- intrinsic rewards -----
def test_rnd_error_falls_on_trained_states_and_stays_high_on_unseen():
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    rnd = RNDModule(obs_dim=4, hidden_dim=32, rep_dim=16)
    optimizer = torch.optim.Adam(rnd.predictor.parameters(), lr=3e-3)
    seen = torch.randn(512, 4, generator=generator)
    unseen = 0.5 * torch.randn(512, 4, generator=generator) + 4.0
    before = rnd.error(seen).mean()
    for _ in range(120):
        batch = seen[torch.randint(0, 512, (64,), generator=generator)]
        loss = rnd(batch).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after_seen, after_unseen = rnd.error(seen).mean(), rnd.error(unseen).mean()
    assert after_seen < before / 20
    assert after_unseen > 10 * after_seen
    assert all(not p.requires_grad for p in rnd.target.parameters())  # the target stays fixed


def test_diayn_discriminator_separates_skills_on_a_toy_problem():
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    centres = torch.tensor([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    disc = Discriminator(obs_dim=2, skill_dim=4, hidden_dim=32)
    optimizer = torch.optim.Adam(disc.parameters(), lr=1e-2)

    def states(skills):
        return centres[skills] + 0.2 * torch.randn(len(skills), 2, generator=generator)

    for _ in range(100):
        skills = torch.randint(0, 4, (128,), generator=generator)
        loss = discriminator_loss(disc(states(skills)), F.one_hot(skills, 4).float())
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    skills = torch.arange(4).repeat(50)
    with torch.no_grad():
        logits = disc(states(skills))
        right = diayn_reward(logits, F.one_hot(skills, 4).float())
        wrong = diayn_reward(logits, F.one_hot((skills + 1) % 4, 4).float())
    assert (logits.argmax(dim=1) == skills).float().mean() > 0.95
    # log q(z|s) - log p(z) <= log 4, reached when the discriminator is sure.
    assert right.shape == (200, 1) and torch.all(right <= math.log(4) + 1e-6)
    assert right.mean() > 0.9 * math.log(4) and wrong.mean() < 0


def test_knn_distances_match_brute_force():
    rng = np.random.default_rng(0)
    source, bank = rng.normal(size=(7, 3)), rng.normal(size=(11, 3))
    expected = np.sort(np.linalg.norm(source[:, None] - bank[None], axis=-1), axis=1)[:, :4]
    got = knn_distances(torch.tensor(source), torch.tensor(bank), 4)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)


def test_particle_entropy_reward_grows_with_kth_neighbour_distance():
    points = torch.tensor([[0.0], [1.0], [3.0], [7.0]])
    # k = 2 with the point itself first: the 2nd neighbour is at 1, 1, 2, 4.
    kth = particle_entropy_reward(points, k=2, average=False)
    np.testing.assert_allclose(kth[:, 0].numpy(), np.log1p([1.0, 1.0, 2.0, 4.0]), rtol=1e-6)
    # Averaged over (0, d): 0.5, 0.5, 1, 2.
    avg = particle_entropy_reward(points, k=2, average=True)
    np.testing.assert_allclose(avg[:, 0].numpy(), np.log1p([0.5, 0.5, 1.0, 2.0]), rtol=1e-6)
    # Scaled by the running mean of the distances (first batch: mean 1 of 0,1,0,1,0,2,0,4, shrunk
    # by the initial pseudo-count 1e-4), less the clip.
    rms = RunningMeanStd()
    scaled = particle_entropy_reward(points, k=2, rms=rms, average=True, clip=0.1)
    mean = 1.0 * 8 / (8 + 1e-4)
    d = np.array([[0, 1], [0, 1], [0, 2], [0, 4]]) / mean
    expected = np.log1p(np.maximum(d - 0.1, 0.0).mean(axis=1))
    np.testing.assert_allclose(scaled[:, 0].numpy(), expected, rtol=1e-5)
    assert torch.all(scaled[1:] >= scaled[:-1])


def test_running_mean_std_merges_batches():
    rms = RunningMeanStd(epsilon=1e-12)
    rms.update(torch.tensor([[1.0], [2.0], [3.0]]))
    mean, var = rms.update(torch.tensor([[4.0], [5.0]]))
    assert mean.item() == pytest.approx(3.0, rel=1e-6)
    # Unbiased batch variances (URLB's torch.var: 1 and 0.5) merged with the between-batch term.
    expected = (3 * 1.0 + 2 * 0.5 + (4.5 - 2.0) ** 2 * 3 * 2 / 5) / 5
    assert var.item() == pytest.approx(expected, rel=1e-6)


def test_sinkhorn_knopp_balances_prototypes():
    scores = torch.randn(64, 8, generator=torch.Generator().manual_seed(0)) * 3
    q = sinkhorn_knopp(scores, iterations=50)
    assert q.shape == (64, 8) and torch.all(q >= 0)
    np.testing.assert_allclose(q.sum(dim=1).numpy(), 1.0, rtol=1e-5)
    np.testing.assert_allclose(q.sum(dim=0).numpy(), 64 / 8, rtol=1e-3)  # balanced columns


def _filled_agent(name: str):
    """A tiny agent whose replay holds one random walker episode."""
    agent = make_policy(name, WALKER, seed=0, preset="tiny")
    rng = np.random.default_rng(0)
    rows = WALKER.episode_length + 1
    meta = None
    if agent.meta_dim:
        meta = np.stack([agent.sample_meta() for _ in range(rows)])
    agent.replay.add_episode(0, rng.normal(size=(rows, WALKER.obs_dim)).astype(np.float32),
                             rng.uniform(-1, 1, (rows, WALKER.action_dim)).astype(np.float32),
                             meta)
    return agent


@pytest.mark.parametrize("name", ["aps", "proto", "rnd", "diayn"])
def test_intrinsic_rewards_have_batch_shape_and_are_finite(name):
    agent = _filled_agent(name)
    batch = agent.replay.sample(32, agent.rng, 0.99, agent.device)
    assert batch.obs.shape == (32, WALKER.obs_dim) and batch.meta.shape == (32, agent.meta_dim)
    np.testing.assert_allclose(batch.discount.numpy(), 0.99 ** 3)
    reward = agent.intrinsic_reward(batch)
    assert reward.shape == (32, 1) and torch.isfinite(reward).all() and not reward.requires_grad
    if name == "proto":
        assert agent.queue_ptr == 8 and (agent.queue.norm(dim=1)[:8] > 0.99).all()
        assert torch.all(reward >= 0)
    if name == "aps":
        entropy, successor = agent.reward_terms(batch.next_obs, batch.meta)
        assert entropy.shape == successor.shape == (32, 1)
        assert torch.all(entropy >= 0) and torch.all(successor.abs() <= 1 + 1e-5)
        q = agent.q_value(agent.critic(torch.cat([batch.obs, batch.meta], 1), batch.action),
                          batch.meta)
        assert q.shape == (2, 32, 1)
    agent.update()  # one full DDPG update runs
    assert agent.updates == 1


def test_replay_samples_only_windows_inside_an_episode():
    replay = EpisodeReplay(obs_dim=1, action_dim=1, meta_dim=0, rows_per_episode=6, capacity=10,
                           nstep=3)
    assert replay.max_slots == 2
    for episode in range(3):  # the third episode evicts the first
        replay.start_episode(episode)
        for row in range(6):
            replay.add_row(np.array([100 * episode + row]), np.array([row]), None)
    assert len(replay) == 10
    batch = replay.sample(500, np.random.default_rng(0), 0.5, torch.device("cpu"))
    obs, next_obs = batch.obs[:, 0].numpy(), batch.next_obs[:, 0].numpy()
    assert set(np.unique(obs // 100)) == {1, 2}  # episode 0 is gone
    np.testing.assert_array_equal(next_obs - obs, 3)  # n steps later, same episode
    np.testing.assert_array_equal(batch.action[:, 0].numpy(), obs % 100 + 1)
    assert set(np.unique(obs % 100)) == {0, 1, 2}  # every start row 1..len-n, uniformly


# ----- collection -----
@pytest.mark.parametrize("policy", LEARNING)
def test_short_collect_writes_exorl_episodes(tiny_root, policy):
    dataset = tiny_root / "local" / "walker" / policy
    [path] = episode_files(dataset)
    assert episode_index(path) == 0 and path.name.endswith("_0_1000.npz")
    with np.load(path) as npz:
        extra = {k for k in npz.files if k not in KEYS}
        assert extra == ({EXTRA_KEY[policy][0]} if policy in EXTRA_KEY else set())
    keys = KEYS + tuple(extra)
    episode = read_episode(path, keys)
    rows = WALKER.episode_length + 1
    assert episode["observation"].shape == (rows, WALKER.obs_dim)
    assert episode["action"].shape == (rows, WALKER.action_dim)
    assert episode["physics"].shape == (rows, WALKER.physics_dim)
    assert episode["physics"].dtype == np.float64
    for key in ("observation", "action", "reward", "discount"):
        assert episode[key].dtype == np.float32, key
    assert not episode["action"][0].any() and episode["reward"][0, 0] == 0
    assert np.all(episode["discount"] == 1) and np.all(np.abs(episode["action"]) <= 1)
    # Learned actions after the seed frames are not uniform noise: the agent acted.
    assert np.ptp(episode["action"][1:]) > 0
    if policy in EXTRA_KEY:
        key, width = EXTRA_KEY[policy]
        values = episode[key]
        assert values.shape == (rows, width) and values.dtype == np.float32
        if policy == "diayn":  # one-hot, redrawn every 20 steps (tiny preset) and at reset
            assert np.all(values.sum(axis=1) == 1) and np.all(values.max(axis=1) == 1)
            changes = np.flatnonzero(np.any(values[2:] != values[1:-1], axis=1)) + 2
            assert np.all((changes - 1) % 20 == 0)
        else:  # APS: unit-norm task vectors, redrawn every 5 steps
            np.testing.assert_allclose(np.linalg.norm(values, axis=1), 1.0, rtol=1e-5)
            assert len(np.unique(values[1:], axis=0)) == 200
    raw = load_raw(dataset, WALKER, use_cache=False)  # the loader ignores the extra key
    assert raw.num_episodes == 1 and len(raw.observations) == rows
    meta = json.loads((dataset / "meta.json").read_text())
    assert meta["policy"] == policy and meta["preset"] == "tiny" and meta["seed"] == 0
    assert meta["episodes"] == 1 and meta["env_steps"] == 1000 and meta["status"] == "complete"
    assert meta["hyperparameters"]["hidden_dim"] == 32 and "torch" in meta["package_versions"]
    assert meta["last_stats"]["updates"] == (1000 - 64) // 4 and meta["wall_time_s"] > 0
    assert math.isfinite(meta["last_stats"]["intrinsic_reward"])
    assert checkpoint_path(dataset).is_file()


def test_random_collect_writes_meta_and_no_checkpoint(collected):
    meta = json.loads((collected["walker"] / "meta.json").read_text())
    assert meta["policy"] == "random" and meta["episodes"] == 2 and meta["checkpoint"] is None
    assert not checkpoint_path(collected["walker"]).exists()


def test_interrupted_collection_resumes_with_the_agent_state(tmp_path, monkeypatch):
    # Uninterrupted reference: 2 episodes in one go.
    fresh = collect("walker", "diayn", 2, tmp_path / "fresh", preset="tiny", log=lambda _: None)
    # Interrupted after the first episode, then rerun with the same command.
    real_run_episode, calls = collect_module.run_episode, []

    class Stop(Exception):
        pass

    def stop_on_second(env, policy):
        calls.append(1)
        if len(calls) == 2:
            raise Stop  # e.g. Ctrl-C or a killed job during the second episode
        return real_run_episode(env, policy)

    monkeypatch.setattr(collect_module, "run_episode", stop_on_second)
    root = tmp_path / "resumed"
    with pytest.raises(Stop):
        collect("walker", "diayn", 2, root, preset="tiny", log=lambda _: None)
    dataset = root / "local" / "walker" / "diayn"
    assert len(episode_files(dataset)) == 1
    first = torch.load(checkpoint_path(dataset), weights_only=True)
    assert first["episodes"] == 1 and first["agent"]["step"] == 1000
    monkeypatch.setattr(collect_module, "run_episode", real_run_episode)
    messages = []
    assert collect("walker", "diayn", 2, root, preset="tiny", log=messages.append) == dataset
    assert messages == []  # checkpoint and buffer agreed: nothing to warn about
    resumed = torch.load(checkpoint_path(dataset), weights_only=True)
    reference = torch.load(checkpoint_path(fresh), weights_only=True)
    assert resumed["agent"]["step"] == 2000 and resumed["episodes"] == 2
    assert resumed["agent"]["updates"] == reference["agent"]["updates"] > first["agent"]["updates"]
    # Networks, optimizers, RNGs and the rebuilt replay were restored exactly: same data.
    for got, want in zip(episode_files(dataset), episode_files(fresh), strict=True):
        a, b = read_episode(got, KEYS + ("skill",)), read_episode(want, KEYS + ("skill",))
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    meta = json.loads((dataset / "meta.json").read_text())
    assert meta["sessions"] == 2 and meta["episodes"] == 2 and meta["env_steps"] == 2000


def test_resume_refuses_other_hyperparameters(tiny_root, tmp_path):
    dataset = tiny_root / "local" / "walker" / "rnd"
    copy = tmp_path / "local" / "walker" / "rnd"
    copy.mkdir(parents=True)
    for part in ("buffer", "collector", "meta.json"):
        src, dst = dataset / part, copy / part
        if src.is_dir():
            dst.mkdir()
            for f in src.iterdir():
                (dst / f.name).write_bytes(f.read_bytes())
        else:
            dst.write_bytes(src.read_bytes())
    with pytest.raises(UserError, match="batch_size=32 \\(now 64\\)"):
        collect("walker", "rnd", 2, tmp_path, preset="tiny", overrides={"batch_size": 64})
    with pytest.raises(UserError, match="seed=0"):
        collect("walker", "rnd", 2, tmp_path, seed=1, preset="tiny")
    assert len(episode_files(copy)) == 1  # nothing was collected


def test_unknown_preset_and_override_are_one_line_errors(capsys, tmp_path):
    for args, words in ((["policy=rnd", "preset=huge"], ["'huge'", "cpu", "tiny"]),
                        (["policy=rnd", "agent.bogus=1"], ["bogus", "rnd_rep_dim"]),
                        (["policy=random", "preset=tiny"], ["random", "no preset"])):
        capsys.readouterr()
        assert main(["collect", *args, f"data_root={tmp_path}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), err


def test_dataset_summary_compares_datasets(tiny_root, collected, tmp_path, capsys):
    random_dst = tiny_root / "local" / "walker" / "random"
    if not random_dst.exists():
        random_dst.mkdir()
        (random_dst / "buffer").mkdir()
        for f in episode_files(collected["walker"])[:1]:
            (random_dst / "buffer" / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "summary.png"
    assert main(["dataset-summary", "domain=walker", "dataset=rnd", "compare=[random,rnd,diayn]",
                 f"data_root={tiny_root}", f"out={out}", "grid=10"]) == 0
    printed = capsys.readouterr().out
    assert "rnd" in printed and "random" in printed and "diayn" in printed and "cells" in printed
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    written = json.loads(out.with_suffix(".json").read_text())
    stats = written["datasets"]
    assert written["order"] == ["rnd", "random", "diayn"]
    assert sorted(stats) == sorted(written["order"])
    for s in stats.values():
        assert s["episodes"] == 1 and s["rows"] == 1001 and 1 <= s["occupied_cells"] <= 100
        assert len(s["obs_min"]) == WALKER.obs_dim
