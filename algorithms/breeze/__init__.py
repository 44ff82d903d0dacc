"""BREEZE (Zheng et al., NeurIPS 2025): ``agent`` (config, model, agent; registers ``breeze``),
``attention_nets`` (attention F, transformer B), ``diffusion`` (the task-conditioned diffusion
policy), ``hparams`` (the paper's per-domain tables)."""

from algorithms.breeze.agent import BreezeAgent, BreezeConfig, BreezeModel

__all__ = ["BreezeAgent", "BreezeConfig", "BreezeModel"]
