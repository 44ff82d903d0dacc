"""An exported model folder, the layout the Hugging Face Hub expects of a model repository:

- ``config.json``: the format, the method and its resolved config, the widths (obs, action, z),
  the run's domain, tasks and task-context kind, the step, its scores and provenance;
- ``model.safetensors``: :meth:`Agent.policy_state` (the inference model's tensors and the
  generators ``act`` draws from);
- ``README.md``: the model card (written by :mod:`zsrl_bench.training.export`).

Reading one needs the method's code (the registry) and torch, never the trainer or the run's
dataset: :func:`load_agent` builds the agent from ``config.json`` and loads its tensors.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from zsrl_bench.agents import registry
from zsrl_bench.agents.protocol import Agent
from zsrl_bench.core.config import ConfigError, build
from zsrl_bench.core.errors import UserError, first_line

FORMAT = "zsrl-bench-policy"
FORMAT_VERSION = 1
CONFIG_FILE, WEIGHTS_FILE, CARD_FILE = "config.json", "model.safetensors", "README.md"
# what config.json must hold for load_agent, beside the format fields
REQUIRED = ("algorithm", "method_config", "obs_dim", "action_dim", "z_dim", "seed", "tasks",
            "context_kind", "domain", "step")


def read_config(folder: str | Path) -> dict[str, Any]:
    """The config.json of an exported folder, checked; a missing or foreign file is one line."""
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise UserError(f"no {CONFIG_FILE} in {folder}: pass a folder written by "
                        f"`zsrl export run_dir=... out=...`")
    try:
        config = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise UserError(f"{path}: not readable JSON ({first_line(err)}); export the run "
                        f"again") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise UserError(f"{path}: not a zsrl-bench policy (format must be {FORMAT!r})")
    if config.get("format_version") != FORMAT_VERSION:
        raise UserError(f"{path}: format_version {config.get('format_version')!r}; this "
                        f"zsrl-bench reads version {FORMAT_VERSION}: export the run again")
    missing = [key for key in REQUIRED if key not in config]
    if missing:
        raise UserError(f"{path}: missing {', '.join(missing)}; export the run again")
    return config


def load_agent(folder: str | Path, device: str | torch.device = "cpu"
               ) -> tuple[Agent, dict[str, Any]]:
    """The agent of an exported folder with its policy state loaded, and its config.json."""
    from safetensors.torch import load_file

    config = read_config(folder)
    name = config["algorithm"]
    spec = registry.get(name)
    try:
        method_cfg = build(spec.config_cls, config["method_config"],
                           context=f"{Path(folder) / CONFIG_FILE} method_config")
    except ConfigError as err:
        raise UserError(str(err)) from None
    agent = registry.build_agent(name, method_cfg, int(config["obs_dim"]),
                                 int(config["action_dim"]), device, int(config["seed"]),
                                 list(config["tasks"]))
    weights = Path(folder) / WEIGHTS_FILE
    if not weights.is_file():
        raise UserError(f"no {WEIGHTS_FILE} in {folder}: export the run again")
    try:
        agent.load_policy_state(load_file(str(weights)))
    except Exception as err:  # truncated file, or tensors of another config
        raise UserError(f"{weights}: does not load into {name} with its config.json "
                        f"({first_line(err)[:160]}); export the run again") from None
    if int(agent.z_dim) != int(config["z_dim"]):
        raise UserError(f"{weights}: z has {agent.z_dim} entries, config.json says "
                        f"{config['z_dim']}; export the run again")
    return agent, config
