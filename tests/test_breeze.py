"""BREEZE: loss pieces by hand, rejection sampling, per-domain tables, attention nets, agent API,
reproducibility and checkpoints, ablation switches, toy learning check, trainer resume."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import pytest
import torch
from torch import nn

from algorithms.breeze.agent import (
    BreezeAgent,
    BreezeConfig,
    BreezeModel,
    advantage_weights,
    expectile_loss,
    freg_target,
    rejection_sample,
)
from algorithms.breeze.attention_nets import AttentionForwardNet, TransformerBackwardNet
from algorithms.breeze.diffusion import DiffusionPolicy
from algorithms.breeze.hparams import FULL, SMALL, breeze_hparams
from tests.agent_checks import interrupt_at_update
from tests.toy_mdp import TASKS, random_policy_return, toy_dataset, train, zero_shot_return
from zsrl_bench.agents.registry import _REGISTRY
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import ForwardNet, StateEmbedding
from zsrl_bench.nets.layers import sqrt_d_normalize
from zsrl_bench.training.trainer import TrainConfig, Trainer, algorithm_config

OBS_DIM, ACTION_DIM = 5, 2


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny nets run fastest on one thread (and far faster than two on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_config(**overrides) -> BreezeConfig:
    return dataclasses.replace(BreezeConfig(**BreezeConfig.PRESETS["tiny"]), **overrides)


def make_batch(n: int = 32, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(n, OBS_DIM, generator=g) * 2 + 1,
                 action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 next_obs=torch.randn(n, OBS_DIM, generator=g) * 2 + 1,
                 next_action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 index=torch.arange(n))


def make_agent(seed: int = 0, **overrides) -> BreezeAgent:
    agent = BreezeAgent(tiny_config(**overrides), OBS_DIM, ACTION_DIM, "cpu", seed=seed)
    agent.set_dataset_stats(torch.ones(OBS_DIM), torch.full((OBS_DIM,), 2.0),
                            torch.full((ACTION_DIM,), 0.1), torch.full((ACTION_DIM,), 0.5))
    return agent


def nets_of(agent: BreezeAgent) -> list[nn.Module]:
    return [agent.model, agent.online_policy, agent.value_net, agent.target_forward,
            agent.target_backward]


def params_of(agent: BreezeAgent) -> list[torch.Tensor]:
    return [p.detach().clone() for net in nets_of(agent) for p in net.parameters()]


def roundtrip(state: dict) -> dict:
    """A deep, serialised copy, as a checkpoint on disk would be."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)


# ---------------------------------------------------------------- loss pieces, by hand


def test_expectile_loss_by_hand():
    diff = torch.tensor([2.0, -1.0])  # target - V
    # tau 0.9: (0.9 * 4 + 0.1 * 1) / 2 = 1.85
    assert expectile_loss(diff, 0.9).item() == pytest.approx(1.85)
    # tau 0.5 is half the MSE: (4 + 1) / 2 / 2
    assert expectile_loss(diff, 0.5).item() == pytest.approx(1.25)
    # tau 0.99 on u = -3: 0.01 * 9
    assert expectile_loss(torch.tensor([-3.0]), 0.99).item() == pytest.approx(0.09)


def test_freg_target_by_hand():
    b = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    # Cov = B^T B / 2 = diag(0.5, 2); Cov^-1 z = (2, 0.5) for z = (1, 1): r = (2, 1)
    next_v = torch.tensor([1.0, -1.0])
    target = freg_target(b, torch.ones(2, 2), next_v, gamma=0.5)
    assert torch.allclose(target, torch.tensor([2.5, 0.5]))  # r + 0.5 V
    # B keeps its gradient (official code): the target depends on B
    b.requires_grad_(True)
    freg_target(b, torch.ones(2, 2), next_v, 0.5).sum().backward()
    assert b.grad is not None and b.grad.abs().sum() > 0


def test_advantage_weights_by_hand():
    q = torch.tensor([1.0, 21.0, 201.0], requires_grad=True)
    v = torch.ones(3)
    w = advantage_weights(q, v, alpha=0.05, clip=100.0)
    # exp(0) = 1, exp(0.05 * 20) = e, exp(10) = 22026 -> clipped to 100
    assert torch.allclose(w, torch.tensor([1.0, math.e, 100.0]))
    assert not w.requires_grad


def test_rejection_sampling_returns_the_argmax_candidate_in_one_call():
    calls = []
    obs = torch.tensor([[0.0], [1.0], [2.0]])  # N = 3
    z = torch.zeros(3, 1)

    def sample(o, zz):
        calls.append(o.shape[0])
        # candidate j of state i: i + 0.1 * j (rows of a state are adjacent)
        j = torch.arange(o.shape[0]) % 4
        return (o[:, 0] + 0.1 * j).unsqueeze(-1)

    def q_value(o, a, zz):
        return -(a[:, 0] - o[:, 0] - 0.21).abs()  # best candidate: j = 2

    best = rejection_sample(sample, q_value, obs, z, 4)
    assert calls == [12]  # one batched call of N*K rows
    assert torch.allclose(best, torch.tensor([[0.2], [1.2], [2.2]]))
    assert rejection_sample(sample, q_value, obs, z, 1).shape == (3, 1)


# ---------------------------------------------------------------- per-domain tables


@pytest.mark.parametrize("domain,dataset,regime,expected", [
    # (K_train, rho_a, K_eval, tau, omega_q, T, alpha) from the paper's tables
    ("walker", "rnd", "full", (9, 0.1, 64, 0.99, 0.001, 5, 0.05)),
    ("jaco", "aps", "full", (9, 0.1, 64, 0.99, 0.0001, 5, 0.05)),
    ("jaco", "rnd", "full", (1, 0.0, 64, 0.99, 0.001, 10, 0.05)),
    ("quadruped", "proto", "full", (1, 0.0, 64, 0.99, 0.001, 10, 0.05)),
    ("walker", "rnd", "100k", (2, 0.2, 32, 0.99, 0.0001, 10, 0.05)),
    ("walker", "diayn", "100k", (8, 0.2, 32, 0.99, 0.001, 10, 0.05)),
    ("quadruped", "diayn", "100k", (2, 0.2, 32, 0.99, 0.0001, 10, 0.05)),
    ("quadruped", "aps", "100k", (1, 0.0, 32, 0.99, 0.001, 10, 0.05)),
    ("kitchen", "kitchen-partial-v0", "full", (2, 0.2, 4, 0.7, 0.001, 5, 0.08)),
    ("kitchen", "mixed", "full", (1, 0.0, 16, 0.7, 0.001, 5, 0.1)),
])
def test_hparams_lookup_matches_paper_tables(domain, dataset, regime, expected):
    got = breeze_hparams(domain, dataset, regime)
    keys = ("k_train", "rho_a", "k_eval", "expectile", "omega_q", "diffusion_steps", "alpha")
    assert tuple(got[k] for k in keys) == expected
    assert BreezeConfig.for_run(domain, dataset, regime) == got


def test_hparams_fallbacks():
    # unlisted dataset -> the domain's RND row; unknown domain -> the config defaults
    assert breeze_hparams("walker", "random", "full") == breeze_hparams("walker", "rnd", "full")
    assert breeze_hparams("Jaco", "local", "100k") == breeze_hparams("jaco", "rnd", "100k")
    assert breeze_hparams("toy", "rnd", "full") == {}
    # Kitchen has no small-data table: any regime uses the full one
    assert breeze_hparams("kitchen", "partial", "100k") == breeze_hparams("kitchen", "partial",
                                                                        "full")
    assert len(FULL) == 14 and len(SMALL) == 12
    # the config defaults are the Walker-RND full row
    cfg = BreezeConfig()
    assert all(getattr(cfg, k) == v for k, v in breeze_hparams("walker", "rnd", "full").items())


def test_trainer_applies_for_run_before_preset_and_overrides():
    run = dict(algorithm="breeze", domain="quadruped", dataset="rnd", subsample=100_000)
    cfg = algorithm_config(TrainConfig(**run))
    assert (cfg.k_train, cfg.rho_a, cfg.k_eval, cfg.diffusion_steps) == (2, 0.2, 32, 10)
    # agent.* overrides win over the table; presets too
    cfg = algorithm_config(TrainConfig(**run, agent={"k_eval": 7, "rho_a": 0.5}))
    assert (cfg.k_eval, cfg.rho_a, cfg.k_train) == (7, 0.5, 2)
    cfg = algorithm_config(TrainConfig(**run, preset="tiny"))
    assert (cfg.k_eval, cfg.diffusion_steps, cfg.rho_a) == (4, 3, 0.2)


# ---------------------------------------------------------------- networks


def test_transformer_backward_net_equals_nn_transformer_in_eval_mode():
    torch.manual_seed(0)
    e, heads = 16, 4
    net = TransformerBackwardNet(OBS_DIM, 3, e, heads, 2, 2, 24, 0.1).eval()
    ref = nn.Transformer(e, heads, 2, 2, 24, 0.1, batch_first=True).eval()

    def copy_(dst: nn.Module, src: nn.Module) -> None:
        dst.weight.copy_(src.weight)
        dst.bias.copy_(src.bias)

    def copy_attention(mha: nn.MultiheadAttention, mine) -> None:
        mha.in_proj_weight[2 * e:].copy_(mine.value.weight)  # only the value rows matter
        mha.in_proj_bias[2 * e:].copy_(mine.value.bias)
        copy_(mha.out_proj, mine.out)

    with torch.no_grad():
        for layer, mine in zip(ref.encoder.layers, net.encoder, strict=True):
            copy_attention(layer.self_attn, mine.self_attn)
            copy_(layer.linear1, mine.ff[0]), copy_(layer.linear2, mine.ff[3])
            copy_(layer.norm1, mine.norm1), copy_(layer.norm2, mine.norm2)
        for layer, mine in zip(ref.decoder.layers, net.decoder, strict=True):
            copy_attention(layer.self_attn, mine.self_attn)
            copy_attention(layer.multihead_attn, mine.cross_attn)
            copy_(layer.linear1, mine.ff[0]), copy_(layer.linear2, mine.ff[3])
            for i in (1, 2, 3):
                copy_(getattr(layer, f"norm{i}"), getattr(mine, f"norm{i}"))
        copy_(ref.encoder.norm, net.encoder_norm), copy_(ref.decoder.norm, net.decoder_norm)
        net.query_position_bias.normal_()  # a trained-like decoder position term
        obs = torch.randn(7, OBS_DIM)
        query = net.query + nn.functional.gelu(net.query_position_bias)  # the code's pos_decoder
        out = ref(net.input_proj(obs).unsqueeze(1), query.expand(7, 1, e)).squeeze(1)
        expected = sqrt_d_normalize(net.output_proj(out))
        assert torch.allclose(net(obs), expected, atol=1e-5)
    # training mode: per-head dropout is active and drawn from the global RNG
    net.train()
    torch.manual_seed(1)
    a = net(obs)
    torch.manual_seed(1)
    assert torch.equal(a, net(obs)) and not torch.equal(a, net(obs))


def test_attention_forward_net_shapes_dropout_and_token_mixing():
    torch.manual_seed(0)
    f = AttentionForwardNet(OBS_DIM, ACTION_DIM, 4, (16, 8), blocks=2, ff_dim=12,
                            head_hidden_dim=6, n_heads=2, dropout=0.1).eval()
    obs, action, z = torch.randn(5, OBS_DIM), torch.rand(5, ACTION_DIM), torch.randn(5, 4)
    out = f(obs, action, z)
    assert out.shape == (2, 5, 4)
    # the action reaches both halves of the flattened tokens through attention
    assert not torch.allclose(f(obs, -action, z), out)
    qkv = f.blocks[0].qkv.weight
    for block in qkv.chunk(3):  # each projection orthogonal on its own
        assert torch.allclose(block @ block.T, torch.eye(8), atol=1e-5)
    f.train()
    assert not torch.equal(f(obs, action, z), f(obs, action, z))


# ---------------------------------------------------------------- agent


def test_registered_defaults_and_presets():
    spec = _REGISTRY["breeze"]
    assert spec.agent_cls is BreezeAgent and spec.config_cls is BreezeConfig
    cfg = BreezeConfig()
    assert (cfg.z_dim, cfg.gamma, cfg.batch_size, cfg.ortho_coef) == (50, 0.98, 512, 10.0)
    assert (cfg.target_tau, cfg.policy_ema, cfg.weight_clip, cfg.z_mix_ratio) == \
        (0.01, 0.001, 100.0, 0.5)
    assert (cfg.lr_f, cfg.lr_b, cfg.lr_value, cfg.lr_actor) == (1e-4, 1e-4, 3e-4, 1e-4)
    for preset in BreezeConfig.PRESETS.values():
        dataclasses.replace(cfg, **preset)  # every preset key is a field
    with pytest.raises(ValueError):
        BreezeConfig(policy="flow")


def test_optimizers_and_lr_schedule_follow_the_official_code():
    agent = make_agent()
    group = agent.fb_optimizer.param_groups[0]
    assert group["weight_decay"] == 0.03 and tuple(group["betas"]) == (0.9, 0.99)
    assert group["fused"] and agent.value_optimizer.param_groups[0]["lr"] == 3e-4
    cfg = tiny_config(lr_f=1e-4, lr_b=1e-4)
    agent = BreezeAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=0)
    lrs = [float(agent.update(make_batch())["lr_fb"]) for step in range(6)]
    # cosine warm restarts stepped every update, T_0 = 5: 1e-5 + 4.5e-5 (1 + cos(pi t / 5))
    assert lrs[0] == pytest.approx(9.1406e-5, rel=1e-4)
    assert lrs[3] == pytest.approx(1.8594e-5, rel=1e-4)
    assert lrs[4] == pytest.approx(1e-4)  # restart after 5 updates (next cycle: 10)


@pytest.mark.parametrize("overrides", [
    {},
    {"fb_enhancement": False},
    {"policy": "gaussian"},
    {"no_grad_dropout": True, "freg_detach_b": True, "clip_samples": False, "rho_a": 0.0},
    {"rho_a": 1.0, "k_train": 1, "standardize": False, "lr_schedule": False},
])
def test_update_changes_parameters_metrics_finite_and_acts(overrides):
    agent = make_agent(**overrides)
    if not overrides.get("fb_enhancement", True):
        assert isinstance(agent.model.forward_net, ForwardNet)
        assert isinstance(agent.model.backward_net, StateEmbedding)
    else:
        assert isinstance(agent.model.forward_net, AttentionForwardNet)
    assert isinstance(agent.model.policy, DiffusionPolicy) == \
        (overrides.get("policy", "diffusion") == "diffusion")
    before = params_of(agent)
    metrics = agent.update(make_batch())
    # FiLM starts at zero, so the blocks' LayerNorms get their first gradient in update 2
    metrics = agent.update(make_batch(seed=1))
    after = params_of(agent)
    assert all(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    expected = {"fb_loss", "ortho_loss", "freg_loss", "v_loss", "actor_loss", "M_diag",
                "M_offdiag", "target_M", "B_norm", "Q_mean", "V_mean", "weight_mean", "lr_fb"}
    assert expected <= set(metrics)
    for name, value in metrics.items():
        assert isinstance(value, torch.Tensor) and value.dim() == 0, name
        assert not value.requires_grad and torch.isfinite(value), name
    # every network is back in eval mode after the update
    assert not any(m.training for net in nets_of(agent) for m in net.modules())
    batch = make_batch()
    z = agent.infer_z_from_goal(batch.obs[0]).expand(len(batch), -1)
    actions = agent.act(batch.obs, z)
    assert actions.shape == (len(batch), ACTION_DIM) and actions.abs().max() <= 1


def test_model_alone_acts_from_agent_checkpoint():
    cfg = tiny_config()
    agent = make_agent(seed=2)
    agent.update(make_batch())
    model = BreezeModel(cfg, OBS_DIM, ACTION_DIM)
    model.load_state_dict(roundtrip(agent.state_dict())["model"])
    obs = make_batch().obs
    z = torch.randn(len(obs), cfg.z_dim)
    gen_state = agent.act_generator.get_state()
    expected = agent.act(obs, z)
    assert torch.equal(model.act(obs, z, torch.Generator().set_state(gen_state)), expected)


def test_compile_act_equals_eager_within_float_tolerance():
    """compile_act=true runs act's sampling loop and candidate scoring as one torch.compile
    graph: the same draws from act_generator, actions equal to eager ones within 1e-5."""
    small = {"diffusion_steps": 2, "policy_blocks": 1, "fb_enhancement": False, "k_eval": 3}
    eager, compiled = make_agent(**small), make_agent(compile_act=True, **small)
    g = torch.Generator().manual_seed(1)
    obs, z = torch.randn(9, OBS_DIM, generator=g), sqrt_d_normalize(torch.randn(9, 8, generator=g))
    # an evaluation's batch shrinks as episodes end: 9 sizes would pass dynamo's limit of 8
    # recompiles (a hard error with fullgraph); padded to 16 rows they share one graph
    for n in (9, 9, 6, 5, 4, 3, 2, 1, 7, 8):
        expected, got = eager.act(obs[:n], z[:n]), compiled.act(obs[:n], z[:n])
        assert got.shape == (n, ACTION_DIM)
        assert torch.allclose(got, expected, atol=1e-5), (got - expected).abs().max()
    assert torch.equal(compiled.act_generator.get_state(), eager.act_generator.get_state())
    assert set(compiled.model._compiled) == {"cpu"}


def test_standardisation_and_action_box():
    agent = make_agent(seed=3, clip_samples=True)
    m = agent.model
    a = torch.tensor([[0.6, -0.4]])
    assert torch.allclose(m.normalize_action(a), (a - 0.1) / (0.5 + 1e-5))
    assert torch.allclose(m.denormalize_action(m.normalize_action(a)), a, atol=1e-6)
    assert torch.equal(m.denormalize_action(torch.full((1, 2), 50.0)), torch.ones(1, 2))
    low, high = m.action_bounds()  # [-1, 1] in standardised units
    assert torch.allclose(m.denormalize_action(low[None]), -torch.ones(1, 2), atol=1e-5)
    assert torch.allclose(high, (1 - 0.1) / (0.5 + 1e-5) * torch.ones(2))
    samples = m.sample_policy(torch.randn(64, OBS_DIM), torch.randn(64, 8),
                              torch.Generator().manual_seed(0))
    assert torch.all(samples >= low - 1e-6) and torch.all(samples <= high + 1e-6)
    ignored = make_agent(seed=3, standardize=False)
    assert torch.equal(ignored.model.obs_scale, torch.ones(OBS_DIM))


def test_inference_and_diagnostics():
    agent = make_agent(seed=4, clip_samples=True)  # act's clamp to [-1, 1] changes no sample
    cfg, batch = agent.cfg, make_batch()
    z_r = agent.infer_z_from_rewards(batch.next_obs, torch.rand(len(batch)))
    one_hot = torch.zeros(len(batch))
    one_hot[5] = 1.0
    z_one = agent.infer_z_from_rewards(batch.next_obs, one_hot)
    assert torch.allclose(z_one, agent.infer_z_from_goal(batch.next_obs[5]), atol=1e-5)
    assert z_r.shape == (cfg.z_dim,)
    assert z_r.norm().item() == pytest.approx(math.sqrt(cfg.z_dim), rel=1e-5)
    diag = agent.value_diagnostics(batch.obs[:4], batch.action[:4], batch.next_obs[:6],
                                   batch.obs[:10], z_r)
    assert diag["M"].shape == (24,) and diag["Q"].shape == (10,)
    m = agent.model
    f = m.forward_net(m.normalize_obs(batch.obs[1:2]), m.normalize_action(batch.action[1:2]),
                      z_r[None])
    m_12 = (f[:, 0] @ m.backward_net(m.normalize_obs(batch.next_obs[2:3]))[0]).min()
    assert torch.allclose(diag["M"][6 + 2], m_12, atol=1e-5)
    # Q uses the action act() would choose: with the same act RNG state, the same numbers
    state = agent.act_generator.get_state()
    z_state = z_r.expand(10, -1)
    chosen = agent.act(batch.obs[:10], z_state)
    agent.act_generator.set_state(state)
    q = agent.value_diagnostics(batch.obs[:4], batch.action[:4], batch.next_obs[:6],
                                batch.obs[:10], z_r)["Q"]
    expected = m.q_value(m.normalize_obs(batch.obs[:10]), m.normalize_action(chosen), z_state)
    assert torch.allclose(q, expected, atol=1e-4)


def test_grad_clamp_and_policy_step_touches_only_the_policy():
    agent = make_agent(seed=5, grad_clamp=1e-4)
    agent.update(make_batch())
    m = agent.model
    clamped = list(m.forward_net.parameters()) + list(m.backward_net.parameters()) + \
        list(agent.online_policy.parameters())
    assert all(p.grad is not None and p.grad.abs().max() <= 1e-4 for p in clamped)
    agent.fb_optimizer.zero_grad(set_to_none=True)
    agent.value_optimizer.zero_grad(set_to_none=True)
    batch = make_batch()
    with agent._training_mode():
        agent._update_policy(m.normalize_obs(batch.obs), m.normalize_action(batch.action),
                             torch.randn(32, 8))
    assert all(p.grad is None for p in m.forward_net.parameters())  # weights under no_grad
    assert all(p.grad is None for p in agent.value_net.parameters())


def test_dropout_modes_inside_update():
    eval_passes = make_agent(seed=6, no_grad_dropout=False)
    with eval_passes._training_mode():
        assert eval_passes.model.forward_net.training and eval_passes.online_policy.training
        assert not eval_passes.target_forward.training and not eval_passes.model.policy.training
        with eval_passes._no_dropout(eval_passes.model.forward_net):
            assert not eval_passes.model.forward_net.training
        assert eval_passes.model.forward_net.training
    code_like = make_agent(seed=6)  # default: every net in train mode, as the official code
    with code_like._training_mode():
        assert code_like.target_forward.training and code_like.model.policy.training
        with code_like._no_dropout(code_like.model.forward_net):
            assert code_like.model.forward_net.training
    assert not code_like.model.training  # acting and diagnostics run without dropout


# ---------------------------------------------------------------- toy learning check


def test_breeze_zero_shot_beats_random_policy_on_toy():
    """Toy-sized BREEZE (attention F, transformer B, diffusion policy) after 120 updates.

    Toy choices: larger rates, gamma 0.9, faster targets/EMA, no dropout (with dropout 0.1 the
    transformer B loses rank within a few hundred updates at lr 1e-3). BREEZE improves its policy
    in-sample (weighted regression, best-of-K), so it learns this toy more slowly than FB: after
    120 updates it reaches the goal from at least two of the five starts (return >= 11.4 over
    seeds 0-3; random ~3.9, optimal ~27; a broken agent scores 0-6).
    """
    torch.manual_seed(0)
    data = toy_dataset(20_000, seed=0)
    cfg = tiny_config(z_dim=16, f_preprocessor_dims=(64, 32), f_ff_dim=64, f_dropout=0.0,
                      b_ff_dim=64, b_dropout=0.0, v_hidden_dims=(64, 64), time_hidden_dim=16,
                      policy_dropout=0.0, batch_size=128, diffusion_steps=5, k_train=8,
                      k_eval=32, gamma=0.9, target_tau=0.05, policy_ema=0.05, lr_f=1e-3,
                      lr_b=1e-3, lr_value=1e-3, lr_actor=1e-3, lr_schedule=False)
    agent = BreezeAgent(cfg, 3, 1, "cpu", seed=0)
    agent.set_dataset_stats(data["obs"].mean(0), data["obs"].std(0), data["action"].mean(0),
                            data["action"].std(0))
    metrics = train(agent, data, n_updates=120, batch_size=cfg.batch_size, seed=0)
    assert all(torch.isfinite(v) for v in metrics.values())
    for task in TASKS:
        breeze_return = zero_shot_return(agent, data, task, n_labels=2000)
        random_return = random_policy_return(task)
        assert breeze_return > random_return + 6.0, (task, breeze_return, random_return)


# ---------------------------------------------------------------- trainer


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_trainer_resume_matches_uninterrupted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from zsrl_bench.data.collect import collect

    collect("walker", "random", 1, tmp_path / "data", seed=0)

    def config(run: str) -> TrainConfig:
        return TrainConfig(algorithm="breeze", domain="walker", dataset="random", source="local",
                           seed=3, steps=10, eval_every=10, checkpoint_every=5, eval_episodes=1,
                           log_every=5, tasks=["stand"], preset="tiny", reward_set_size=200,
                           progress=False, run_dir=str(tmp_path / run),
                           data_root=str(tmp_path / "data"))

    Trainer(config("full")).run()
    interrupt_at_update(Trainer(config("resumed")), 8, monkeypatch)  # update 8: from step 1
    Trainer(config("resumed")).run()
    for name in ("train.csv", "eval.csv"):
        a, b = read_csv(tmp_path / "full" / name), read_csv(tmp_path / "resumed" / name)
        keys = [k for k in a[0] if k != "updates_per_s"]
        assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b], name
    assert len(read_csv(tmp_path / "full" / "eval.csv")) == 1
