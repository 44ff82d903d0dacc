"""BREEZE's options: :class:`BreezeConfig`, every field the paper's appendix or the official code
sets (``agent.<field>=``), its presets and its per-run rows (``hparams.py``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from algorithms.breeze.hparams import breeze_hparams
from zsrl_bench.agents.launcher_defaults import maze_launcher_defaults
from zsrl_bench.agents.protocol import MemoryCost, MethodConfig
from zsrl_bench.agents.ranges import (
    BELOW_ONE,
    COUNT,
    NON_NEGATIVE,
    POSITIVE,
    PROBABILITY,
    RATE,
    WHOLE,
    Range,
)

STD_EPS = 1e-5  # (x - mu) / (sigma + STD_EPS)
POLICIES = ("diffusion", "gaussian")


@dataclass
class BreezeConfig(MethodConfig):
    """BREEZE hyperparameters. Defaults: the paper's general table and its Walker-RND full row.

    The seven per-domain fields (``k_train`` .. ``alpha``) are set per run by :meth:`for_run` from
    the paper's tables; presets and ``agent.<field>=`` overrides come after it.
    """
    MEMORY: ClassVar[MemoryCost] = MemoryCost(2.5, copies_observations=True)

    z_dim: int = 50  # dimension d of z and of the F / B outputs
    gamma: float = 0.98  # discount of the successor measure
    # --- per-domain (table:hyp_domain_full / table:hyp_domain_small) ---
    k_train: int = 9  # diffusion candidates per next state for the FB target's a'
    rho_a: float = 0.1  # probability that a' is the dataset next action instead
    k_eval: int = 64  # candidates per state when acting; the best by min_k F_k^T z is taken
    expectile: float = 0.99  # expectile tau of the V loss
    omega_q: float = 0.001  # weight of the F-reg loss
    diffusion_steps: int = 5  # diffusion steps T
    alpha: float = 0.05  # inverse temperature of the advantage weights exp(alpha * (Q - V))
    # --- general ---
    ortho_coef: float = 10.0  # weight of the orthonormality loss on B
    z_mix_ratio: float = 0.5  # prob. a training z is sqrt(d)*normalize(B(s_perm)) instead
    target_tau: float = 0.01  # Polyak rate of the target F and B, every update
    policy_ema: float = 0.001  # EMA rate of the acting (target) policy, every update
    weight_clip: float = 100.0  # upper clip of the advantage weights
    # clip policy samples to the action box [-1, 1] (in standardised units) after every denoising
    # step, as IDQL's sampler (a switch); False: no clipping, as the official code
    clip_samples: bool = False
    # F-reg's bootstrap V(s', z) from V after this update's V step (a switch); False: V before
    # its step, as the official code (V_next is computed before the V update)
    freg_updated_v: bool = False
    freg_detach_b: bool = False  # detach B in F-reg's implicit reward (official code: False)
    standardize: bool = True  # standardise states and actions with the dataset statistics
    # --- ablations (table:component_abl) ---
    fb_enhancement: bool = True  # attention F and transformer B; False: FB's MLP F and B
    policy: str = "diffusion"  # diffusion | gaussian (Gaussian policy, same weighted regression)
    # --- attention F ---
    f_preprocessor_dims: tuple[int, ...] = (1024, 1024, 512)  # phi(s,a), phi(s,z); last = token
    f_blocks: int = 2  # self-attention blocks
    f_ff_dim: int = 2048  # inner width of each block's feed-forward
    f_head_hidden_dim: int = 256  # hidden width of each (linear) output head
    f_dropout: float = 0.1  # dropout in the blocks
    f_heads: int = 2  # number of F heads; targets, V targets and selection use their minimum
    # --- transformer B ---
    b_d_model: int = 256  # token width
    b_heads: int = 8  # attention heads
    b_encoder_layers: int = 2  # encoder layers
    b_decoder_layers: int = 2  # decoder layers
    b_ff_dim: int = 2048  # feed-forward width
    b_dropout: float = 0.1  # dropout
    # --- MLP F and B (fb_enhancement=False: FB's networks) ---
    # zero-shot-rl's FB layout (zsrl_bench.nets.forward_backward.LAYOUTS["zero_shot_rl"]),
    # preprocessors as above
    mlp_f_hidden_dim: int = 1024  # hidden width of each MLP F head
    mlp_b_hidden_dim: int = 256  # hidden width of the MLP B
    # --- V(s, z) ---
    v_hidden_dims: tuple[int, ...] = (512, 512)  # Linear-LN-Tanh, then Linear-ReLU
    # --- policy ---
    policy_hidden_dim: int = 1024  # residual width of the noise predictor (Gaussian: MLP width)
    policy_blocks: int = 3  # residual blocks
    policy_ff_mult: int = 4  # inner width = hidden * mult in each block (IDQL)
    policy_dropout: float = 0.1  # dropout at the start of each block
    time_dim: int = 64  # learned Fourier time features
    time_hidden_dim: int = 128  # width of the time MLP
    gaussian_hidden_layers: int = 3  # hidden layers of the Gaussian policy's MLP
    # --- optimisation (AdamW everywhere, as the official code) ---
    lr_f: float = 1e-4  # learning rate of F
    lr_b: float = 1e-4  # learning rate of B
    fb_weight_decay: float = 0.03  # AdamW weight decay of F and B
    fb_betas: tuple[float, ...] = (0.9, 0.99)  # AdamW betas of F and B
    lr_schedule: bool = True  # cosine annealing with warm restarts on F/B, stepped every update
    lr_restart_period: int = 5  # T_0, in updates
    lr_restart_mult: int = 2  # T_mult
    lr_min: float = 1e-5  # eta_min
    lr_value: float = 3e-4  # learning rate of V
    value_weight_decay: float = 0.03  # AdamW weight decay of V
    value_betas: tuple[float, ...] = (0.9, 0.99)  # AdamW betas of V
    lr_actor: float = 1e-4  # learning rate of the policy
    actor_weight_decay: float = 0.01  # AdamW weight decay of the policy (torch default)
    actor_betas: tuple[float, ...] = (0.9, 0.999)  # AdamW betas of the policy (torch default)
    grad_clamp: float = 1.0  # element-wise gradient clamp of F/B and the policy (0 disables)
    # --- implementation ---
    # keep dropout on in the no-grad passes of an update (targets, candidate scoring, z mix,
    # advantage weights, next-action sampling), as the official code, whose nets stay in train
    # mode between evaluations; False (a switch) runs those passes in eval mode
    no_grad_dropout: bool = True
    compile: bool = False  # torch.compile F, B, V and the policy networks
    # torch.compile act's K x T sampling loop and candidate scoring as one graph (CUDA: a CUDA
    # graph); equal to eager within float tolerance
    compile_act: bool = False
    max_sample_rows: int = 16384  # act/diagnostics sample at most this many rows per call
    diag_k: int = 0  # candidates for the Q diagnostic's action (0: k_eval, as act)

    # the ranges of its own fields (the shared names' are in agents/ranges.py)
    RANGES: ClassVar[dict[str, Range]] = {
        "b_d_model": COUNT, "b_ff_dim": COUNT, "b_heads": COUNT, "b_encoder_layers": WHOLE,
        "b_decoder_layers": WHOLE, "f_blocks": WHOLE, "f_ff_dim": COUNT,
        "f_head_hidden_dim": COUNT, "mlp_f_hidden_dim": COUNT, "mlp_b_hidden_dim": COUNT,
        "policy_blocks": WHOLE, "policy_hidden_dim": COUNT, "policy_ff_mult": COUNT,
        "time_dim": COUNT, "time_hidden_dim": COUNT, "v_hidden_dims": COUNT,
        "gaussian_hidden_layers": WHOLE, "diffusion_steps": COUNT, "k_train": COUNT,
        "k_eval": COUNT, "diag_k": WHOLE,  # 0: k_eval
        "max_sample_rows": COUNT, "lr_restart_period": COUNT, "lr_restart_mult": COUNT,
        "b_dropout": BELOW_ONE, "f_dropout": BELOW_ONE, "policy_dropout": BELOW_ONE,
        "lr_value": POSITIVE, "lr_min": NON_NEGATIVE, "fb_betas": BELOW_ONE,
        "actor_betas": BELOW_ONE, "value_betas": BELOW_ONE, "fb_weight_decay": NON_NEGATIVE,
        "actor_weight_decay": NON_NEGATIVE, "value_weight_decay": NON_NEGATIVE,
        "target_tau": RATE, "policy_ema": RATE, "omega_q": NON_NEGATIVE, "rho_a": PROBABILITY,
        "weight_clip": POSITIVE}

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # small nets for demos and laptop runs; same losses and rates; fewer candidates
        "demo": {
            "f_preprocessor_dims": (256, 256, 128),
            "f_ff_dim": 512,
            "f_head_hidden_dim": 128,
            "b_d_model": 64,
            "b_heads": 4,
            "b_ff_dim": 256,
            "mlp_f_hidden_dim": 256,
            "mlp_b_hidden_dim": 128,
            "v_hidden_dims": (256, 256),
            "policy_hidden_dim": 256,
            "batch_size": 256,
            "diffusion_steps": 5,
            "k_train": 2,
            "k_eval": 8,
        },
        # smallest nets, for smoke tests of the trainer and CLI on CPU
        "tiny": {
            "z_dim": 8,
            "f_preprocessor_dims": (32, 32),
            "f_ff_dim": 32,
            "f_head_hidden_dim": 32,
            "b_d_model": 32,
            "b_heads": 4,
            "b_encoder_layers": 1,
            "b_decoder_layers": 1,
            "b_ff_dim": 32,
            "mlp_f_hidden_dim": 32,
            "mlp_b_hidden_dim": 32,
            "v_hidden_dims": (32, 32),
            "policy_hidden_dim": 32,
            "policy_blocks": 2,
            "policy_ff_mult": 1,
            "time_dim": 8,
            "time_hidden_dim": 16,
            "gaussian_hidden_layers": 2,
            "batch_size": 32,
            "diffusion_steps": 3,
            "k_train": 4,
            "k_eval": 4,
        },
    }

    def __post_init__(self) -> None:
        # numeric ranges (k_train, k_eval, diffusion_steps >= 1, rho_a in [0, 1], ...) are
        # checked by name with every method's (zsrl_bench/agents/ranges.py)
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {self.policy!r}")

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """Per-run defaults: the paper's per-domain row for (domain, dataset, regime); on the maze
        gamma 0.99 and z_dim 100, as BREEZE's launcher (``main_offline.py``) passes them."""
        return {**breeze_hparams(domain, dataset, regime), **maze_launcher_defaults(domain)}
