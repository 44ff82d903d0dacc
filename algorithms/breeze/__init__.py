"""BREEZE (Zheng et al., NeurIPS 2025), one job per module: ``agent`` (the model, losses and
update; registers ``breeze``), ``config`` (its options), ``policies`` and ``diffusion`` (the
task-conditioned diffusion policy and the Gaussian ablation), ``sampling`` (rejection sampling
and ``compile_act``), ``dropout_stream`` (the checkpointed dropout RNG), ``attention_nets``
(attention F, transformer B), ``hparams`` (the paper's per-domain tables)."""

from algorithms.breeze.agent import BreezeAgent, BreezeConfig, BreezeModel

__all__ = ["BreezeAgent", "BreezeConfig", "BreezeModel"]
