"""``compile_update=true``: a method's whole update run as ``torch.compile`` graphs.

Every method's :meth:`~zsrl_bench.agents.protocol.Agent.update` is compiled as it is written: the
forward passes, the losses, the backward passes, the optimizer steps and the Polyak updates.
Dynamo splits an update where it cannot trace (``zero_grad`` and ``backward`` calls), so one
update is a few graphs, each compiled once and reused (the shapes are static: ``dynamic=False``).

The random draws stay the agent's: ``torch.randn(..., generator=self.generator)`` inside a
compiled graph draws from that generator as eager code does, so a compiled run leaves the
generator where an eager run leaves it and uses the same stream (tested per method). The
results differ from eager within float tolerance only (fused kernels sum in another order).

On CUDA with inductor each graph is recorded as a CUDA graph (``mode="reduce-overhead"``): an
update is a few graph launches, no Python between kernels. Its outputs (the metrics) live in
memory the next replay overwrites, so the trainer reads them before the next update (it does:
at log steps, right after the update) and marks each update as a new step.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from zsrl_bench.data.batch import Batch
from zsrl_bench.training.config import COMPILE_BACKENDS

Update = Callable[[Batch], dict[str, torch.Tensor]]


def compile_mode(device: torch.device, backend: str) -> str | None:
    """``reduce-overhead`` (CUDA graphs) for inductor on CUDA; torch's default otherwise."""
    return "reduce-overhead" if device.type == "cuda" and backend == "inductor" else None


def compiled_update(update: Update, device: torch.device | str,
                    backend: str = "inductor") -> Update:
    """``update`` (an agent's bound ``update``) as compiled graphs, built on the first call.

    backend: ``inductor`` (generated kernels) or ``aot_eager`` (the captured forward and
    backward graphs run with eager kernels: checks the capture without code generation).
    """
    if backend not in COMPILE_BACKENDS:
        raise ValueError(f"compile_backend={backend}: use {' or '.join(COMPILE_BACKENDS)}")
    device = torch.device(device)
    mode = compile_mode(device, backend)
    graph = torch.compile(update, backend=backend, mode=mode, dynamic=False)
    if mode != "reduce-overhead":
        return graph

    def step(batch: Batch) -> dict[str, torch.Tensor]:
        # each update is a new CUDA-graph step: the previous metrics have been read by now
        torch.compiler.cudagraph_mark_step_begin()
        return graph(batch)

    return step
