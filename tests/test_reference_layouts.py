"""Every method's default networks are the code the BREEZE paper ran, layer for layer.

Parameter counts at walker dims (obs 24, action 6, z 50) and the layer order of each network at
the paper settings, against the numbers counted on the reference code itself (the side-by-side
check recorded in docs/methods/*.md):
- FB, VCFB, MCFB, SF-LAP: enjeeneer/zero-shot-rl at agents/{fb,cfb,sf}/config.yaml defaults
  (agents/fb/models.py, agents/base.py AbstractMLP / AbstractActor, agents/sf/models.py);
- HILP: seohongpark/HILP hilp_zsrl/url_benchmark/agent/{sf.py,fb_modules.py} (preprocess=True,
  add_trunk=False, phi_hidden_dim 512, feature_dim 512, hidden_dim 1024);
- BREEZE: Whiterrrrr/BREEZE agents/breeze/utils/base.py (AttentionForwardRepresentation, V_net)
  and agents/breeze/utils/diffusion_utils/ (IDQLDiffusion, hidden 1024).
Each named switch then changes what it claims and nothing else.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from algorithms.breeze.agent import BreezeAgent, BreezeConfig, BreezeModel
from algorithms.breeze.attention_nets import RMSNorm
from algorithms.fb import FBConfig, FBModel
from algorithms.hilp import HILPConfig, HILPModel
from algorithms.sf_lap import SFLAPConfig, SFLAPModel
from zsrl_bench.agents.registry import _REGISTRY, load_plugins
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import LAYOUTS, layout
from zsrl_bench.nets.layers import EnsembleLinear, mlp

OBS, ACT = 24, 6  # walker
L, R, LN, T = nn.Linear, nn.ReLU, nn.LayerNorm, nn.Tanh


def count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def types(seq: nn.Module) -> list[type]:
    return [type(m) for m in seq]


@pytest.fixture(scope="module")
def fb_model() -> FBModel:
    torch.manual_seed(0)
    return FBModel(FBConfig(), OBS, ACT)


def test_fb_family_counts_at_walker_dims(fb_model):
    # zero-shot-rl FB at its defaults: F 7,558,244, B 150,834, actor 5,358,598 (online 13,067,676)
    assert count(fb_model.forward_net) == 7_558_244
    assert count(fb_model.backward_net) == 150_834
    assert count(fb_model.actor) == 5_358_598
    assert count(fb_model) == 13_067_676
    load_plugins()
    for name in ("vcfb", "mcfb"):  # the same networks; the agent adds the Lagrange log alpha
        spec = _REGISTRY[name]
        assert dataclasses.asdict(spec.config_cls())["arch"] == "zero_shot_rl"


def test_fb_family_layer_order(fb_model):
    f, b, actor = fb_model.forward_net, fb_model.backward_net, fb_model.actor
    # preprocessors: AbstractPreprocessor, hidden_layers=2, ReLU after the output
    for pre in (f.obs_action_embed, f.obs_z_embed, actor.obs_embed, actor.obs_z_embed):
        assert types(pre) == [L, R, L, R, L, R]
        assert [m.out_features for m in pre if isinstance(m, L)] == [1024, 1024, 512]
    # F1/F2: ForwardModel, hidden_layers=2 (one batched ensemble here)
    assert types(f.heads.net) == [EnsembleLinear, R, EnsembleLinear, R, EnsembleLinear]
    assert [m.out_dim for m in f.heads.net if isinstance(m, EnsembleLinear)] == [1024, 1024, 50]
    # B: BackwardModel, hidden_layers=3, no LayerNorm / Tanh
    assert types(b.net) == [L, R, L, R, L, R, L]
    # actor: AbstractActor(layernorm=True), hidden_layers=2, then tanh in forward
    assert types(actor.policy) == [L, LN, T, L, R, L]
    # PyTorch default init: biases are not zero (orthogonal init would zero them)
    assert all(m.bias.abs().sum() > 0 for m in fb_model.modules() if isinstance(m, L))


def test_controllable_agent_layout_switch_changes_only_the_networks():
    torch.manual_seed(0)
    default, other = FBConfig(), FBConfig(arch="controllable_agent")
    diff = {k for k, v in dataclasses.asdict(default).items()
            if dataclasses.asdict(other)[k] != v}
    assert diff == {"arch"}
    model = FBModel(dataclasses.replace(other, f_preprocessor_dims=(1024, 512)), OBS, ACT)
    assert types(model.forward_net.obs_action_embed) == [L, LN, T, L, R]
    assert types(model.forward_net.heads.net) == [EnsembleLinear, R, EnsembleLinear]
    assert types(model.backward_net.net) == [L, LN, T, L, R, L]
    assert types(model.actor.policy) == [L, R, L]
    assert all(torch.count_nonzero(m.bias) == 0 for m in model.modules() if isinstance(m, L))
    w = model.backward_net.net[0].weight  # [256, 24]: orthonormal columns
    assert torch.allclose(w.T @ w, torch.eye(OBS), atol=1e-4)
    with pytest.raises(ValueError, match="arch='nope'.*zero_shot_rl, controllable_agent"):
        layout("nope")
    assert set(LAYOUTS) == {"zero_shot_rl", "controllable_agent"}


def test_sf_lap_counts_and_layers():
    torch.manual_seed(0)
    model = SFLAPModel(SFLAPConfig(), OBS, ACT)
    # zero-shot-rl SF: psi as FB's F, phi 151,346, actor as FB's (online 13,068,188)
    assert count(model.successor_net) == 7_558_244
    assert count(model.features) == 151_346
    assert count(model.actor) == 5_358_598
    assert count(model) == 13_068_188
    # LaplacianFeatures: AbstractMLP(layernorm=True, hidden_layers=3), sqrt(d)-normalised
    assert types(model.features.net) == [L, LN, T, L, R, L, R, L]
    assert types(model.actor.policy) == [L, LN, T, L, R, L]


def test_hilp_counts_and_layers():
    torch.manual_seed(0)
    model = HILPModel(HILPConfig(), OBS, ACT)
    # HILP (controllable_agent's fb_modules): psi 3,363,940, actor 2,211,846, two phi 604,260
    assert count(model.successor_net) == 3_363_940
    assert count(model.actor) == 2_211_846
    assert count(model.features) == 604_260
    assert types(model.successor_net.obs_action_embed) == [L, LN, T, L, R]
    assert types(model.successor_net.heads.net) == [EnsembleLinear, R, EnsembleLinear]
    assert types(model.actor.policy) == [L, R, L]
    assert types(model.features.phi[0]) == [L, LN, T, L, R, L]


@pytest.fixture(scope="module")
def breeze_model() -> BreezeModel:
    torch.manual_seed(0)
    return BreezeModel(BreezeConfig(), OBS, ACT)


def test_breeze_counts_and_layers(breeze_model):
    # official BREEZE: F 9,588,324; noise predictor 26,634,534; V 302,593
    assert count(breeze_model.forward_net) == 9_588_324
    assert count(breeze_model.policy) == 26_634_534
    value = mlp(OBS + 50, [512, 512], 1, layernorm_tanh_first=True)
    assert count(value) == 302_593 and types(value) == [L, LN, T, L, R, L]
    block = breeze_model.forward_net.blocks[0]
    # FF input = RMSNorm(LayerNorm(attention output)); out = LayerNorm(Dropout(A + FF))
    assert isinstance(block.ff_norm, LN) and isinstance(block.ff[0], RMSNorm)
    assert types(block.ff)[1:] == [L, nn.GELU, nn.Dropout, L, nn.Dropout]
    # the transformer B without what cannot change its output: the q/k in-projections of its 6
    # one-token attentions (2 * 256 * 256 + 2 * 256 each), the unused positional encoder
    # Linear(1, 256) and the decoder position Linear's weight (it multiplies 0); the official
    # BackwardTransformer has 5,809,202 parameters
    assert count(breeze_model.backward_net) == 5_018_930
    assert 5_018_930 + 6 * (2 * 256 * 256 + 2 * 256) + 512 + 256 == 5_809_202


def test_breeze_mlp_ablation_uses_zero_shot_rl_fb_networks():
    torch.manual_seed(0)
    model = BreezeModel(BreezeConfig(fb_enhancement=False), OBS, ACT)
    assert count(model.forward_net) == 7_558_244 and count(model.backward_net) == 150_834


# ---------------------------------------------------------------- BREEZE switches


def tiny_breeze(**overrides) -> BreezeConfig:
    return dataclasses.replace(BreezeConfig(**BreezeConfig.PRESETS["tiny"]), **overrides)


def batch(n: int = 32, obs: int = 5, act: int = 2) -> Batch:
    g = torch.Generator().manual_seed(0)
    return Batch(obs=torch.randn(n, obs, generator=g),
                 action=torch.rand(n, act, generator=g) * 2 - 1,
                 next_obs=torch.randn(n, obs, generator=g),
                 next_action=torch.rand(n, act, generator=g) * 2 - 1, index=torch.arange(n))


def updated(cfg: BreezeConfig, steps: int = 2) -> BreezeAgent:
    agent = BreezeAgent(cfg, 5, 2, "cpu", seed=0)
    # a narrow action distribution puts the box [-1, 1] close to the samples (clipping bites)
    agent.set_dataset_stats(torch.zeros(5), torch.ones(5), torch.full((2,), 0.8),
                            torch.full((2,), 0.1))
    for _step in range(steps):
        agent.update(batch())
    return agent


def same(a: nn.Module, b: nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                 b.state_dict().values(), strict=True))


def test_clip_samples_changes_only_policy_sampling():
    # rho_a = 1: the FB target uses dataset next actions, nothing is sampled inside an update
    base = dict(rho_a=1.0)
    off, on = updated(tiny_breeze(**base)), updated(tiny_breeze(**base, clip_samples=True))
    assert same(off.model, on.model) and same(off.value_net, on.value_net)
    assert same(off.online_policy, on.online_policy)
    # rho_a = 0: a' are policy samples, so clipping them changes the FB target
    off, on = updated(tiny_breeze(rho_a=0.0)), updated(tiny_breeze(rho_a=0.0, clip_samples=True))
    assert not same(off.model.forward_net, on.model.forward_net)
    low, high = on.model.action_bounds()
    g = torch.Generator().manual_seed(1)
    clipped = on.model.sample_policy(torch.randn(256, 5), torch.randn(256, 8), g)
    assert torch.all(clipped >= low - 1e-6) and torch.all(clipped <= high + 1e-6)
    free = off.model.sample_policy(torch.randn(256, 5), torch.randn(256, 8), g)
    assert torch.any((free < low) | (free > high))  # unclipped samples leave the box


def test_freg_updated_v_changes_only_the_freg_target():
    off, on = updated(tiny_breeze(), 1), updated(tiny_breeze(freg_updated_v=True), 1)
    assert same(off.value_net, on.value_net)  # V's step comes before and does not read it
    assert not same(off.model.forward_net, on.model.forward_net)
    # without the F-reg term the switch has nothing to change
    off, on = (updated(tiny_breeze(omega_q=0.0)),
               updated(tiny_breeze(omega_q=0.0, freg_updated_v=True)))
    assert same(off.model, on.model) and same(off.online_policy, on.online_policy)


def test_no_grad_dropout_changes_only_the_no_grad_passes():
    no_dropout = dict(f_dropout=0.0, b_dropout=0.0, policy_dropout=0.0)
    on, off = updated(tiny_breeze(**no_dropout)), updated(tiny_breeze(**no_dropout,
                                                                      no_grad_dropout=False))
    assert same(on.model, off.model) and same(on.online_policy, off.online_policy)
    on, off = updated(tiny_breeze()), updated(tiny_breeze(no_grad_dropout=False))
    assert not same(on.model.forward_net, off.model.forward_net)
