"""A run's checkpoint: the agent's whole training state, the batch generator and the step.

Written atomically (a temp file, then a rename), so an interrupted write leaves the previous
checkpoint; a run keeps only its latest.
"""

from __future__ import annotations

from pathlib import Path

import torch

from zsrl_bench.agents.protocol import Agent, restore_generator
from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.core.errors import UserError, first_line


def save_checkpoint(path: Path, step: int, agent: Agent, generator: torch.Generator) -> None:
    """Write ``{"step", "agent", "generator"}`` to ``path`` atomically."""
    state = {"step": step, "agent": agent.state_dict(), "generator": generator.get_state()}
    with atomic_open(path, "wb") as handle:
        torch.save(state, handle)


def restore_checkpoint(path: Path, agent: Agent, generator: torch.Generator) -> int:
    """Load the checkpoint at ``path`` into ``agent`` and ``generator``; returns its step (0 and
    nothing loaded when there is none). An unreadable file is a one-line error."""
    if not path.is_file():
        return 0
    # on the CPU: load_state_dict copies weights and optimizer state to their parameters'
    # devices, while non-fused Adam's step counters stay on the CPU (on the device they
    # would cost a host sync per parameter in every update)
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
        agent.load_state_dict(state["agent"])
        step = int(state["step"])
    except Exception as err:  # truncated, empty, or another method's file
        detail = first_line(err)[:120]
        raise UserError(f"{path}: not a readable checkpoint of this run ({detail}); a run "
                        f"keeps only this one, so delete it and rerun the same command to "
                        f"train the run again from step 0") from None
    if not restore_generator(generator, state["generator"]):
        print(f"note: {path} was written on another device type than {generator.device}; "
              f"weights loaded, random generators start from the seed")
    return step
