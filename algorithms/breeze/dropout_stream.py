"""BREEZE's dropout stream: dropout draws from the global RNG of the agent's device, so the agent
keeps that RNG's state of its own, swaps it in for an update and the caller's back after: the
caller's global RNG is untouched, and the stream is checkpointed and resumes exactly."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


class DropoutStream:
    """The global-RNG state dropout draws from on ``device`` (``state``: a uint8 tensor)."""

    def __init__(self, device: torch.device, state: torch.Tensor) -> None:
        self.device = device
        self.state = state

    @classmethod
    def seeded(cls, device: torch.device, seed: int) -> DropoutStream:
        """Seed the device's global generator with ``seed`` and keep its state (call it inside
        ``torch.random.fork_rng``, which puts the caller's state back)."""
        if device.type == "cuda":
            index = device.index if device.index is not None else torch.cuda.current_device()
            torch.cuda.default_generators[index].manual_seed(seed)
        else:
            torch.default_generator.manual_seed(seed)
        return cls(device, _global_state(device))

    @contextmanager
    def swapped_in(self) -> Iterator[None]:
        """Run with this stream as the device's global RNG, then restore the caller's."""
        caller = _global_state(self.device)
        _set_global_state(self.device, self.state)
        try:
            yield
        finally:
            self.state = _global_state(self.device)
            _set_global_state(self.device, caller)


def _global_state(device: torch.device) -> torch.Tensor:
    if device.type == "cuda":
        return torch.cuda.get_rng_state(device)
    return torch.get_rng_state()


def _set_global_state(device: torch.device, state: torch.Tensor) -> None:
    if device.type == "cuda":
        torch.cuda.set_rng_state(state, device)
    else:
        torch.set_rng_state(state)
