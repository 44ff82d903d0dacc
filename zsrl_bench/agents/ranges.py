"""The range of every numeric method option, checked before anything heavy runs.

A method config's field takes its range from ``MethodConfig.RANGES`` (the method's own, for a
field only it has or means differently; declared beside the method) or else from
:data:`FIELD_RANGES`, the vocabulary that several methods share (``z_dim``, ``gamma``,
``lr_*``, ...), which names no method. Tuples (layer widths, Adam betas)
are checked element by element. ``tests/test_contract.py`` asserts that every numeric field of
every registered method has one, so a new field cannot go unchecked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from zsrl_bench.core.config import ConfigError


@dataclass(frozen=True)
class Range:
    """[low, high] (either end open or absent); ``integer`` asks for whole numbers."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def holds(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if not math.isfinite(value) or (self.integer and value != int(value)):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def text(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.low is not None and self.high is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"{kind} in {left}{self.low:g}, {self.high:g}{right}"
        if self.low is not None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None:
            return f"{kind} {'<' if self.high_open else '<='} {self.high:g}"
        return kind


COUNT = Range(1, integer=True)  # widths, heads, batch sizes, samples
WHOLE = Range(0, integer=True)  # layer counts, or counts whose 0 means none or a default
POSITIVE = Range(0, low_open=True)  # learning rates, clip levels
NON_NEGATIVE = Range(0)  # loss weights, noise levels, weight decay (0: off)
DISCOUNT = Range(0, 1, low_open=True, high_open=True)  # (0, 1)
RATE = Range(0, 1, low_open=True)  # Polyak / EMA rates: (0, 1]
PROBABILITY = Range(0, 1)  # mixing ratios, probabilities: [0, 1]
BELOW_ONE = Range(0, 1, high_open=True)  # dropout, Adam betas, geometric continuation: [0, 1)
ANY = Range()  # a finite number of either sign

FIELD_RANGES: dict[str, Range] = {
    # sizes: widths, heads, layer counts, batch sizes, sampled actions
    "batch_size": COUNT, "z_dim": COUNT, "hidden_dim": COUNT, "hidden_layers": COUNT,
    "f_hidden_dim": COUNT, "f_heads": COUNT, "f_preprocessor_dims": COUNT, "b_hidden_dim": COUNT,
    "actor_hidden_dim": COUNT, "actor_preprocessor_dims": COUNT, "psi_heads": COUNT,
    "psi_hidden_dim": COUNT, "psi_preprocessor_dims": COUNT, "phi_hidden_dim": COUNT,
    "n_uniform_actions": COUNT, "n_policy_actions": COUNT,
    # optimisation
    "lr_f": POSITIVE, "lr_b": POSITIVE, "lr_actor": POSITIVE, "lr_critic": POSITIVE,
    "lr_psi": POSITIVE, "lr_features": POSITIVE, "lr_alpha": POSITIVE, "grad_clamp": NON_NEGATIVE,
    # the objective and its exploration noise
    "gamma": DISCOUNT, "tau": RATE, "expectile": DISCOUNT, "ortho_coef": NON_NEGATIVE,
    "q_loss_coef": NON_NEGATIVE, "z_mix_ratio": PROBABILITY, "actor_noise_std": NON_NEGATIVE,
    "actor_noise_clip": NON_NEGATIVE, "std_dev": NON_NEGATIVE, "std_dev_clip": NON_NEGATIVE,
    "alpha": NON_NEGATIVE, "alpha_max": POSITIVE, "target_penalty": ANY,
    "whiten_ridge": NON_NEGATIVE,
    # td_jepa_public's methods (algorithms/td_jepa.py, rldp.py, latent_successor_features.py)
    "phi_dim": COUNT, "left_dim": COUNT, "left_hidden_dim": COUNT, "features_hidden_dim": COUNT,
    "sf_hidden_dim": COUNT, "predictor_hidden_dim": COUNT, "t_hidden_dim": COUNT,
    "predictor_ensemble": COUNT, "ensemble": COUNT, "prediction_steps": COUNT,
    "phi_hidden_layers": WHOLE, "psi_hidden_layers": WHOLE, "left_hidden_layers": WHOLE,
    "b_hidden_layers": WHOLE, "f_hidden_layers": WHOLE, "features_hidden_layers": WHOLE,
    "sf_hidden_layers": WHOLE, "predictor_hidden_layers": WHOLE, "actor_hidden_layers": WHOLE,
    "t_hidden_layers": WHOLE,
    "lr_predictor": POSITIVE, "lr_phi": POSITIVE, "lr_sf": POSITIVE,
    "encoder_tau": RATE, "predictor_tau": RATE, "f_tau": RATE, "b_tau": RATE, "sf_tau": RATE,
    "features_tau": RATE, "phi_ortho_coef": NON_NEGATIVE, "psi_ortho_coef": NON_NEGATIVE,
    "future": BELOW_ONE, "prob_random_goal": PROBABILITY, "prob_same_goal": PROBABILITY,
}


def numeric_fields(config: Any) -> list[str]:
    """The fields of a method config holding numbers or tuples of numbers (not bools)."""
    out = []
    for f in fields(config):
        value = getattr(config, f.name)
        items = value if isinstance(value, (tuple, list)) else (value,)
        if items and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            out.append(f.name)
    return out


def range_of(config: Any, name: str) -> Range | None:
    """The config's own range for ``name`` (``MethodConfig.RANGES``), else the shared one."""
    own: Mapping[str, Range] = config.RANGES
    return own.get(name) or FIELD_RANGES.get(name)


def check_ranges(config: Any, prefix: str = "agent.") -> None:
    """One line naming the first option outside its range: key, value, range."""
    for name in numeric_fields(config):
        bounds = range_of(config, name)
        if bounds is None:
            continue  # tests/test_contract.py makes sure no registered field gets here
        value = getattr(config, name)
        items = value if isinstance(value, (tuple, list)) else (value,)
        if not items or not all(bounds.holds(v) for v in items):
            each = " (each)" if isinstance(value, (tuple, list)) else ""
            shown = list(value) if isinstance(value, (tuple, list)) else value
            raise ConfigError(f"{prefix}{name}={shown}: must be {bounds.text()}{each}")
