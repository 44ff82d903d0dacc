"""The task-conditioned diffusion policy: schedule, FiLM init, loss, sampler, weighted
regression."""

from __future__ import annotations

import math

import pytest
import torch

from algorithms.breeze.diffusion import DiffusionPolicy, NoisePredictor, vp_beta_schedule


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny nets run fastest on one thread (and far faster than two on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def small_policy(steps: int = 5, obs_dim: int = 3, action_dim: int = 2, z_dim: int = 4,
                 dropout: float = 0.0, hidden: int = 16) -> DiffusionPolicy:
    return DiffusionPolicy(obs_dim, action_dim, z_dim, steps, hidden_dim=hidden, blocks=2,
                           mult=2, dropout=dropout, time_dim=8, time_hidden_dim=8)


# ---------------------------------------------------------------- schedule, by hand


def test_vp_schedule_matches_formula_by_hand():
    # beta_t = 1 - exp(-0.1/T - 4.95 (2t - 1) / T^2)
    b5 = vp_beta_schedule(5)
    # T=5, t=1: 1 - exp(-0.02 - 0.198) = 1 - exp(-0.218) = 0.195875
    # T=5, t=2: 1 - exp(-0.02 - 0.594) = 1 - exp(-0.614) = 0.458818
    # T=5, t=5: 1 - exp(-0.02 - 1.782) = 1 - exp(-1.802) = 0.835031
    assert b5.shape == (5,) and b5.dtype == torch.float32
    assert b5[0].item() == pytest.approx(0.195875, abs=1e-6)
    assert b5[1].item() == pytest.approx(0.458818, abs=1e-6)
    assert b5[4].item() == pytest.approx(0.835031, abs=1e-6)
    b10 = vp_beta_schedule(10)
    # T=10, t=1: 1 - exp(-0.01 - 0.0495) = 0.057764; t=2: 1 - exp(-0.01 - 0.1485) = 0.146577
    # T=10, t=10: 1 - exp(-0.01 - 0.9405) = 0.613452
    assert b10[0].item() == pytest.approx(0.057764, abs=1e-6)
    assert b10[1].item() == pytest.approx(0.146577, abs=1e-6)
    assert b10[9].item() == pytest.approx(0.613452, abs=1e-6)
    for betas in (b5, b10):
        assert torch.all(betas[1:] > betas[:-1])  # increasing noise
        # sum_t (2t - 1) = T^2, so abar_T = exp(-(0.1 + 4.95)) whatever T
        assert torch.prod(1 - betas).item() == pytest.approx(math.exp(-5.05), rel=1e-5)
    with pytest.raises(ValueError):
        vp_beta_schedule(0)


def test_policy_buffers_follow_schedule():
    policy = small_policy(steps=10)
    assert torch.equal(policy.betas, vp_beta_schedule(10))
    assert torch.allclose(policy.alpha_bars, torch.cumprod(1 - vp_beta_schedule(10), 0))
    # the schedule is derived from the config, not stored
    assert not any("beta" in k or "alpha" in k for k in policy.state_dict())


# ---------------------------------------------------------------- network


def test_film_zero_init_makes_output_independent_of_z():
    torch.manual_seed(0)
    net = NoisePredictor(3, 2, 4, hidden_dim=16, blocks=3, mult=2, dropout=0.0, time_dim=8,
                         time_hidden_dim=8).eval()
    a_t, t, obs = torch.randn(6, 2), torch.randint(0, 5, (6,)), torch.randn(6, 3)
    out = [net(a_t, t, obs, torch.randn(6, 4) * scale) for scale in (0.0, 1.0, 100.0)]
    assert torch.equal(out[0], out[1]) and torch.equal(out[0], out[2])
    # the z path is wired: once FiLM has weights, z changes the output
    with torch.no_grad():
        net.film.weight.normal_()
    z1, z2 = torch.randn(6, 4), torch.randn(6, 4)
    assert not torch.allclose(net(a_t, t, obs, z1), net(a_t, t, obs, z2))


def test_split_input_layer_equals_one_linear_on_the_concatenation():
    torch.manual_seed(1)
    net = NoisePredictor(3, 2, 4, hidden_dim=16, blocks=1, mult=1, dropout=0.0, time_dim=8,
                         time_hidden_dim=8)
    tau, a_t, obs = torch.randn(5, 8), torch.randn(5, 2), torch.randn(5, 3)
    weight = torch.cat([net.in_time.weight, net.in_action.weight, net.in_obs.weight], dim=1)
    expected = torch.cat([tau, a_t, obs], -1) @ weight.T + net.in_time.bias
    got = net.in_time(tau) + net.in_action(a_t) + net.condition(obs, torch.zeros(5, 4))[0]
    assert torch.allclose(got, expected, atol=1e-6)
    # the whole input layer shares one init bound 1/sqrt(8 + 2 + 3)
    assert weight.abs().max() <= 1 / math.sqrt(13)


def test_weighted_loss_scales_with_weights_and_is_reproducible():
    policy = small_policy()
    action, obs, z = torch.randn(8, 2), torch.randn(8, 3), torch.randn(8, 4)

    def loss(weights):
        return policy.loss(action, obs, z, weights, torch.Generator().manual_seed(3))

    base = loss(None)
    assert torch.equal(base, loss(None))
    assert loss(torch.full((8,), 2.0)).item() == pytest.approx(2 * base.item(), rel=1e-6)
    assert loss(torch.zeros(8)).item() == 0.0
    # the weights are constants: no gradient flows into them
    w = torch.ones(8, requires_grad=True)
    loss(w).backward()
    assert w.grad is None


def test_sampler_with_an_oracle_noise_predictor_returns_the_data_point():
    """For data at a single point a0 the optimal eps-prediction is (a_t - sqrt(abar) a0) /
    sqrt(1 - abar); DDPM's last step then lands exactly on a0: with abar_0 = alpha_0 and
    beta_0 = 1 - alpha_0, (x - (x - sqrt(alpha_0) a0)) / sqrt(alpha_0) = a0."""
    policy = small_policy(steps=5)
    a0 = torch.tensor([0.3, -0.7])

    def time_features(t):
        return t.float().unsqueeze(-1)  # the step index itself

    def denoise(x, time_feat, cond):
        abar = policy.alpha_bars[time_feat[0, 0].long()]
        return (x - abar.sqrt() * a0) / (1 - abar).sqrt()

    policy.net.time_features = time_features
    policy.net.denoise = denoise
    samples = policy.sample(torch.randn(50, 3), torch.randn(50, 4),
                            torch.Generator().manual_seed(0))
    assert torch.allclose(samples, a0.expand(50, -1), atol=1e-5)


def test_sample_shape_and_generator_determinism():
    policy = small_policy(dropout=0.1).eval()
    obs, z = torch.randn(7, 3), torch.randn(7, 4)
    a = policy.sample(obs, z, torch.Generator().manual_seed(5))
    b = policy.sample(obs, z, torch.Generator().manual_seed(5))
    c = policy.sample(obs, z, torch.Generator().manual_seed(6))
    assert a.shape == (7, 2) and torch.equal(a, b) and not torch.equal(a, c)


def test_sample_draws_in_the_order_of_the_interleaved_loop():
    """sample = sample_from_noise(sampling_noise(...)): bit-equal to DDPM sampling that draws a_T
    and each step's noise inside the loop, so splitting draws from the loop changed nothing."""
    policy = small_policy(dropout=0.1).eval()
    obs, z = torch.randn(6, 3), torch.randn(6, 4)
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        # the former loop: the same network calls, a_T then one draw per step i > 0 inside it
        cond, time_feats = policy.net.condition(obs, z), policy.net.time_features(torch.arange(5))
        x = torch.randn(6, 2, generator=gen)
        for i in reversed(range(policy.steps)):
            eps = policy.net.denoise(x, time_feats[i:i + 1], cond)
            x = (x - policy.betas[i] / (1 - policy.alpha_bars[i]).sqrt() * eps) \
                / policy.alphas[i].sqrt()
            if i > 0:
                x = x + policy.betas[i].sqrt() * torch.randn(6, 2, generator=gen)
        split = torch.Generator().manual_seed(3)
        noise = policy.sampling_noise(6, split)
        assert noise.shape == (policy.steps, 6, 2)
        assert torch.equal(policy.sample(obs, z, torch.Generator().manual_seed(3)), x)
        assert torch.equal(policy.sample_from_noise(obs, z, noise), x)
    assert torch.equal(split.get_state(), gen.get_state())  # the same number of draws


# ---------------------------------------------------------------- weighted regression


def train_bimodal(weighted: bool, steps: int = 300) -> torch.Tensor:
    """Fit a 1-D policy to actions from two modes +-1; with weights favouring +1 (10:1) the
    weighted-regression target is 10/11 of its mass at +1. Returns 2000 samples."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    policy = DiffusionPolicy(1, 1, 1, steps=5, hidden_dim=32, blocks=2, mult=1, dropout=0.0,
                             time_dim=16, time_hidden_dim=32)
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    obs, z = torch.zeros(256, 1), torch.zeros(256, 1)
    for _ in range(steps):
        sign = torch.where(torch.rand(256, 1, generator=gen) < 0.5, -1.0, 1.0)
        action = sign + 0.05 * torch.randn(256, 1, generator=gen)
        weights = torch.where(sign[:, 0] > 0, 10.0, 1.0) if weighted else None
        loss = policy.loss(action, obs, z, weights, gen)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return policy.sample(torch.zeros(2000, 1), torch.zeros(2000, 1), gen)[:, 0]


def test_weighted_regression_selects_the_favoured_mode():
    weighted = train_bimodal(weighted=True)
    assert weighted.mean().item() > 0.5, weighted.mean().item()
    assert (weighted > 0).float().mean().item() > 0.75
    # the samples land in the modes, not between them
    assert ((weighted - 1).abs() < 0.5).float().mean().item() > 0.6
    plain = train_bimodal(weighted=False)
    assert abs(plain.mean().item()) < 0.35, plain.mean().item()  # both modes kept
