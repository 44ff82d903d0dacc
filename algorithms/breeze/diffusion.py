"""A task-conditioned diffusion policy pi(a | s, z) for weighted-regression policy extraction.

The pieces BREEZE uses (paper §4.2, App. C; IDQL's noise predictor), usable by any method that
extracts a policy by advantage-weighted regression on a diffusion model:

- :func:`vp_beta_schedule`: the discrete variance-preserving schedule
  beta_t = 1 - exp(-b_min/T - (b_max - b_min)/2 * (2t - 1)/T^2), t = 1..T (b_min 0.1, b_max 10).
- :class:`NoisePredictor`: epsilon-prediction residual MLP on [time embedding, a_t, s] with the
  task vector z entering every block through FiLM (zero-initialised, so the output is independent
  of z at initialisation) and a learned (Fourier-feature) time embedding.
- :class:`DiffusionPolicy`: the weighted denoising loss mean_b w_b ||eps_hat - eps||^2 and DDPM
  ancestral sampling.

Every random draw takes an explicit ``torch.Generator`` (``None``: the global RNG), so training and
acting are reproducible. Dropout layers draw from the global RNG (see
``algorithms/breeze/agent.py`` for how an agent keeps that reproducible). Shape letters:
N = batch, o = obs dim, a = action dim, d = z dim, h = hidden width, T = diffusion steps.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional

VP_BETA_MIN = 0.1
VP_BETA_MAX = 10.0


def vp_beta_schedule(steps: int, beta_min: float = VP_BETA_MIN,
                     beta_max: float = VP_BETA_MAX) -> torch.Tensor:
    """Discrete VP noise schedule: [T] float32 betas for t = 1..T.

    beta_t = 1 - exp(-beta_min/T - (beta_max - beta_min)/2 * (2t - 1)/T^2); with the defaults
    1 - exp(-0.1/T - 4.95 * (2t - 1)/T^2). Computed in float64, returned as float32.
    """
    if steps < 1:
        raise ValueError(f"diffusion steps must be >= 1, got {steps}")
    t = torch.arange(1, steps + 1, dtype=torch.float64)
    log_alpha = -beta_min / steps - 0.5 * (beta_max - beta_min) * (2 * t - 1) / steps**2
    return (1.0 - torch.exp(log_alpha)).float()


class LearnedTimeEmbedding(nn.Module):
    """Learned Fourier features of the step index: t [N] -> [N, dim] = [cos 2pi t w, sin 2pi t w].

    The dim/2 frequencies w are parameters, initialised N(0, 0.2^2) (IDQL's learned embedding).
    """

    def __init__(self, dim: int, init_std: float = 0.2) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"time embedding dim must be even, got {dim}")
        self.frequencies = nn.Parameter(torch.randn(dim // 2) * init_std)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        angle = 2 * math.pi * t.to(self.frequencies.dtype).unsqueeze(-1) * self.frequencies
        return torch.cat([angle.cos(), angle.sin()], dim=-1)  # N x dim


class FiLMResidualBlock(nn.Module):
    """x + Linear(FiLM_z(Mish(Linear(LayerNorm(Dropout(x)))))), widths h -> h*mult -> h.

    FiLM: u -> gamma(z) * u + beta(z) on the inner features; gamma and beta come from the caller
    (one projection of z for all blocks, see :class:`NoisePredictor`). forward: x [N, h],
    gamma [N, h*mult], beta [N, h*mult] -> [N, h].
    """

    def __init__(self, hidden_dim: int, mult: int, dropout: float) -> None:
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(hidden_dim)
        self.expand = nn.Linear(hidden_dim, hidden_dim * mult)
        self.contract = nn.Linear(hidden_dim * mult, hidden_dim)

    def forward(self, x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
        u = functional.mish(self.expand(self.norm(self.dropout(x))))  # N x h*mult
        return x + self.contract(gamma * u + beta)


class NoisePredictor(nn.Module):
    """eps_theta(a_t, t, s, z): residual MLP with FiLM on z and a learned time embedding.

    Layout (IDQL's MLPResNet, BREEZE's FiLM): time features tau(t) = Linear(time_dim, th)-Mish-
    Linear(th, th) of :class:`LearnedTimeEmbedding`; input layer Linear([tau, a_t, s], h);
    ``blocks`` x :class:`FiLMResidualBlock`; Mish; Linear(h, a). The FiLM parameters of all blocks
    come from one Linear(d, 2 * blocks * h * mult), zero-initialised: at initialisation
    gamma = beta = 0, every block is the identity and the output does not depend on z.

    The input layer is stored as three column blocks (time, action, state) so that a sampler can
    compute the state and z terms once (:meth:`condition`) and reuse them over the T denoising
    steps; it is the same function (and the same default init) as one Linear on the concatenation.
    forward: a_t [N, a], t [N] int, obs [N, o], z [N, d] -> eps_hat [N, a].
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, hidden_dim: int = 1024,
                 blocks: int = 3, mult: int = 4, dropout: float = 0.1, time_dim: int = 64,
                 time_hidden_dim: int = 128) -> None:
        super().__init__()
        self.blocks_n, self.inner = blocks, hidden_dim * mult
        self.time_embed = LearnedTimeEmbedding(time_dim)
        self.time_mlp = nn.Sequential(nn.Linear(time_dim, time_hidden_dim), nn.Mish(),
                                      nn.Linear(time_hidden_dim, time_hidden_dim))
        self.in_time = nn.Linear(time_hidden_dim, hidden_dim)  # carries the input layer's bias
        self.in_action = nn.Linear(action_dim, hidden_dim, bias=False)
        self.in_obs = nn.Linear(obs_dim, hidden_dim, bias=False)
        self.blocks = nn.ModuleList(FiLMResidualBlock(hidden_dim, mult, dropout)
                                    for _ in range(blocks))
        self.film = nn.Linear(z_dim, 2 * blocks * self.inner)
        self.out = nn.Linear(hidden_dim, action_dim)
        self._reset_input_layer(time_hidden_dim + action_dim + obs_dim)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def _reset_input_layer(self, fan_in: int) -> None:
        """nn.Linear's default init U(-1/sqrt(fan_in), 1/sqrt(fan_in)) of the whole input layer."""
        bound = 1.0 / math.sqrt(fan_in)
        with torch.no_grad():
            for layer in (self.in_time, self.in_action, self.in_obs):
                layer.weight.uniform_(-bound, bound)
            self.in_time.bias.uniform_(-bound, bound)

    def time_features(self, t: torch.Tensor) -> torch.Tensor:
        """tau(t): step indices [N] -> [N, th]."""
        return self.time_mlp(self.time_embed(t))

    def condition(self, obs: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The step-independent terms: (state part of the input layer [N, h], FiLM [N, 2*n*h*m])."""
        return self.in_obs(obs), self.film(z)

    def denoise(self, noisy_action: torch.Tensor, time_feat: torch.Tensor,
                cond: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """eps_hat from a_t [N, a], tau(t) [B or 1, th] and :meth:`condition`'s output -> [N, a]."""
        obs_part, film = cond
        x = self.in_time(time_feat) + self.in_action(noisy_action) + obs_part  # N x h
        gammas_betas = film.view(film.shape[0], 2 * self.blocks_n, self.inner)
        for i, block in enumerate(self.blocks):
            x = block(x, gammas_betas[:, 2 * i], gammas_betas[:, 2 * i + 1])
        return self.out(functional.mish(x))

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, obs: torch.Tensor,
                z: torch.Tensor) -> torch.Tensor:
        return self.denoise(noisy_action, self.time_features(t), self.condition(obs, z))


class DiffusionPolicy(nn.Module):
    """A DDPM over actions with an epsilon-prediction :class:`NoisePredictor`, given (s, z).

    Forward process a_t = sqrt(abar_t) a + sqrt(1 - abar_t) eps with the VP schedule
    (abar_t = prod_{i<=t} (1 - beta_i)); steps are indexed 0..T-1 (index i is t = i + 1).
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, steps: int = 5,
                 hidden_dim: int = 1024, blocks: int = 3, mult: int = 4, dropout: float = 0.1,
                 time_dim: int = 64, time_hidden_dim: int = 128) -> None:
        super().__init__()
        self.steps, self.action_dim = steps, action_dim
        self.net = NoisePredictor(obs_dim, action_dim, z_dim, hidden_dim, blocks, mult, dropout,
                                  time_dim, time_hidden_dim)
        betas = vp_beta_schedule(steps)
        alphas = 1.0 - betas
        alpha_bars = torch.cumprod(alphas, dim=0)
        # derived from ``steps``: not part of the state dict
        self.register_buffer("betas", betas, persistent=False)
        self.register_buffer("alphas", alphas, persistent=False)
        self.register_buffer("alpha_bars", alpha_bars, persistent=False)
        self.register_buffer("step_index", torch.arange(steps), persistent=False)

    def loss(self, action: torch.Tensor, obs: torch.Tensor, z: torch.Tensor,
             weights: torch.Tensor | None = None,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """Weighted denoising loss mean_b w_b ||eps_theta(a_t, t, s, z) - eps||^2 -> scalar.

        action [N, a] (the regression target a_0), obs [N, o], z [N, d], weights [N] (treated as
        constants; ``None``: all ones). t ~ U{0..T-1} and eps ~ N(0, I) per row, from
        ``generator``.
        """
        n, device = action.shape[0], action.device
        t = torch.randint(0, self.steps, (n,), generator=generator, device=device)
        noise = torch.randn(action.shape, generator=generator, device=device, dtype=action.dtype)
        abar = self.alpha_bars[t].unsqueeze(-1)  # N x 1
        noisy = abar.sqrt() * action + (1.0 - abar).sqrt() * noise
        per_row = (self.net(noisy, t, obs, z) - noise).pow(2).sum(-1)  # B
        if weights is not None:
            per_row = per_row * weights.detach()
        return per_row.mean()

    def sampling_noise(self, rows: int, generator: torch.Generator | None = None,
                       device: torch.device | None = None,
                       dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """Every draw of one ancestral sampling call, in the order :meth:`sample` makes them:
        [T, rows, a]; row 0 is a_T, row j >= 1 the noise added at step i = T - j."""
        return torch.stack([torch.randn((rows, self.action_dim), generator=generator,
                                        device=device, dtype=dtype) for _ in range(self.steps)])

    def sample(self, obs: torch.Tensor, z: torch.Tensor,
               generator: torch.Generator | None = None,
               bounds: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """DDPM ancestral sampling: obs [N, o], z [N, d] -> actions [N, a].

        The draws (:meth:`sampling_noise`, from ``generator``) come first, then the deterministic
        loop :meth:`sample_from_noise`: the same numbers as drawing inside the loop, since nothing
        else in the loop draws from ``generator`` (dropout, in train mode, draws from the global
        RNG; with ``generator=None`` in train mode the two would share one stream).
        """
        noise = self.sampling_noise(obs.shape[0], generator, obs.device, obs.dtype)
        return self.sample_from_noise(obs, z, noise, bounds)

    def sample_from_noise(self, obs: torch.Tensor, z: torch.Tensor, noise: torch.Tensor,
                          bounds: tuple[torch.Tensor, torch.Tensor] | None = None
                          ) -> torch.Tensor:
        """The sampling loop given its draws: obs [N, o], z [N, d], noise [T, N, a] -> [N, a].

        a <- noise[0] (a_T); for i = T-1..0:
        a <- (a - beta_i / sqrt(1 - abar_i) eps_hat) / sqrt(alpha_i) [+ sqrt(beta_i) noise, i > 0]
        ``bounds`` (low [a], high [a]): clip a to the box after every step (IDQL's clipped
        sampler); ``None``: no clipping. The state and z terms of the network are computed once;
        the loop has T network calls, no random draws and no host syncs, so it can be compiled
        or captured as one graph.
        """
        cond = self.net.condition(obs, z)
        time_feats = self.net.time_features(self.step_index)  # T x th, shared by all rows
        x = noise[0]
        for j, i in enumerate(reversed(range(self.steps))):
            eps = self.net.denoise(x, time_feats[i:i + 1], cond)
            x = (x - (self.betas[i] / (1.0 - self.alpha_bars[i]).sqrt()) * eps) \
                / self.alphas[i].sqrt()
            if i > 0:
                x = x + self.betas[i].sqrt() * noise[j + 1]
            if bounds is not None:
                x = torch.maximum(torch.minimum(x, bounds[1]), bounds[0])
        return x

    def compile_networks(self) -> None:
        """torch.compile the noise predictor's training call and its denoising step, in place."""
        self.net.compile()
        self.net.denoise = torch.compile(self.net.denoise)
