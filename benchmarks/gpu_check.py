"""The first command to run on a GPU: every method on CUDA beside the CPU; prints one JSON object.

    python benchmarks/gpu_check.py [device=cuda] [preset=<name>] [updates=3] [timed=20]
        [episodes=10] [algorithms=[fb,breeze]] [batch_size=512] [compiled=true]
        [compile_backend=inductor]

For each learning method at its paper settings for walker (``preset=`` for smaller nets):
twin agents from the same seed (the same weights: networks are initialised on the CPU, then
moved), one on ``device`` and one on the CPU, take ``updates`` updates on identical batches
(drawn on the CPU, then copied). The output has each update's metric differences and the
largest parameter difference after the last one. The twins' own random draws (z samples,
policy noise) come from each device's generator, and CUDA's stream is not the CPU's, so
these differences include sampling: a method without draws in its update shows float error
alone. Then ``timed`` updates on the device give updates/s, and it times one FB evaluation
(4 walker tasks x ``episodes`` episodes, batched) and one BREEZE ``act`` (40 environments,
``k_eval`` candidates each). It also prints peak GPU memory, the GPU's name and the
torch/CUDA versions.

With ``compiled=true`` (the default) a third twin on the device runs the same updates as
compiled graphs (``compile_update``: inductor, CUDA graphs on CUDA): its differences from the
eager device twin per update and in the parameters (the same device, so the same random
stream: float error alone), the first call's seconds (tracing and code generation) and its
updates/s beside eager's.

Without CUDA, ``device=cuda`` is refused in one line (exit 2). ``device=cpu`` runs the same
steps against the CPU twin (all differences 0), the CPU part CI runs at preset tiny.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import run_script  # noqa: E402 (benchmarks/ is the script's folder)
from train_speed import (  # noqa: E402
    _sync,
    param_diff,
    synthetic_batches,
    synthetic_dataset,
    time_updates,
)

from zsrl_bench.agents import registry  # noqa: E402
from zsrl_bench.core.config import parse  # noqa: E402
from zsrl_bench.core.errors import UserError  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402
from zsrl_bench.nets.layers import sqrt_d_normalize  # noqa: E402
from zsrl_bench.training.trainer import TrainConfig, algorithm_config  # noqa: E402

DOMAIN = "walker"


@dataclass
class GpuCheckConfig:
    device: str = "cuda"  # the device checked against the CPU
    preset: str | None = None  # a method preset (tiny: CI-sized); None: paper settings
    updates: int = 3  # compared updates per method
    timed: int = 20  # timed updates per method on the device
    episodes: int = 10  # episodes per task of the FB evaluation
    batch_size: int | None = None  # None: each method's own (paper) batch size
    algorithms: list[str] = field(default_factory=list)  # default: every learning method
    compiled: bool = True  # also a compile_update twin: its differences, compile s, updates/s
    compile_backend: str = "inductor"  # inductor | aot_eager
    seed: int = 0


def _agent(name: str, cfg: GpuCheckConfig, device: torch.device) -> Any:
    spec = get_domain(DOMAIN).spec
    agent_options = {"batch_size": cfg.batch_size} if cfg.batch_size else {}
    # a method without that preset (presets are optional) runs at its defaults
    preset = cfg.preset if cfg.preset in registry.get(name).config_cls.PRESETS else None
    algo_cfg = algorithm_config(TrainConfig(algorithm=name, domain=DOMAIN, preset=preset,
                                            agent=agent_options))
    agent = registry.get(name).agent_cls(algo_cfg, spec.obs_dim, spec.action_dim, device,
                                         cfg.seed)
    agent.prepare(synthetic_dataset(spec.obs_dim, spec.action_dim, device))
    return agent


def _on(batch: Any, device: torch.device) -> Any:
    return dataclasses.replace(batch, **{f.name: getattr(batch, f.name).to(device)
                                         for f in dataclasses.fields(batch)
                                         if getattr(batch, f.name) is not None})


def _timed(update: Any, batches: list[Any], steps: int, device: torch.device) -> float:
    """updates/s of ``update`` over ``steps`` updates (after 2 warm-up updates: allocator, lazy
    init, kernel selection, CUDA graphs)."""
    return round(time_updates(update, batches, 2, steps, device)[0], 3)


def check_compiled(name: str, cfg: GpuCheckConfig, device: torch.device,
                   device_batches: list[Any]) -> dict[str, Any]:
    """An eager and a compile_update twin on ``device`` from the same seed: per-update metric
    differences, the parameter difference, the first (compiling) call's seconds, updates/s."""
    from zsrl_bench.training.compiled import compiled_update

    torch._dynamo.reset()
    eager, twin = _agent(name, cfg, device), _agent(name, cfg, device)
    update = compiled_update(twin.update, device, cfg.compile_backend)
    metric_diffs, first_call_s = [], 0.0
    for step in range(cfg.updates):
        batch = device_batches[step % len(device_batches)]
        began = time.perf_counter()
        compiled = {k: float(v) for k, v in update(batch).items()}
        if step == 0:
            first_call_s = round(time.perf_counter() - began, 2)
        reference = eager.update(batch)
        metric_diffs.append({k: abs(compiled[k] - float(reference[k])) for k in reference})
    return {"backend": cfg.compile_backend, "first_call_s": first_call_s,
            "metric_abs_diff_per_update": metric_diffs,
            "max_param_abs_diff": param_diff(eager, twin),
            "generator_equal": torch.equal(eager.generator.get_state(),
                                           twin.generator.get_state()),
            "updates_per_s": _timed(update, device_batches, cfg.timed, device)}


def check_method(name: str, cfg: GpuCheckConfig, device: torch.device) -> dict[str, Any]:
    """Twin agents on the device and the CPU: per-update metric differences, the parameter
    difference after them, then updates/s on the device (and the compiled twin's figures)."""
    cpu = torch.device("cpu")
    twin, here = _agent(name, cfg, device), _agent(name, cfg, cpu)
    spec = get_domain(DOMAIN).spec
    batches = synthetic_batches(synthetic_dataset(spec.obs_dim, spec.action_dim, cpu),
                                spec.action_dim, here.cfg.batch_size, cpu)
    metric_diffs = []
    for step in range(cfg.updates):
        batch = batches[step % len(batches)]
        on_device, on_cpu = twin.update(_on(batch, device)), here.update(batch)
        metric_diffs.append({k: abs(float(on_device[k]) - float(on_cpu[k])) for k in on_cpu})
    max_param_diff = param_diff(twin, here)
    device_batches = [_on(b, device) for b in batches]
    out = {"batch_size": here.cfg.batch_size, "metric_abs_diff_per_update": metric_diffs,
           "max_param_abs_diff": max_param_diff,
           "updates_per_s": _timed(twin.update, device_batches, cfg.timed, device)}
    if cfg.compiled:
        out["compiled"] = check_compiled(name, cfg, device, device_batches)
    return out


def time_fb_evaluation(cfg: GpuCheckConfig, device: torch.device) -> dict[str, Any]:
    from zsrl_bench.training.evaluate import evaluate, make_eval_envs

    agent = _agent("fb", cfg, device)
    tasks = list(get_domain(DOMAIN).spec.tasks)
    g = torch.Generator().manual_seed(cfg.seed)
    z_by_task = {t: sqrt_d_normalize(torch.randn(agent.z_dim, generator=g)).to(device)
                 for t in tasks}
    envs = make_eval_envs(DOMAIN, tasks, cfg.episodes)
    began = time.perf_counter()
    evaluate(agent, DOMAIN, z_by_task, cfg.episodes, cfg.seed, 0, device, envs=envs)
    _sync(device)
    return {"tasks": len(tasks), "episodes": cfg.episodes,
            "seconds": round(time.perf_counter() - began, 2)}


def time_breeze_act(cfg: GpuCheckConfig, device: torch.device, envs: int = 40) -> dict[str, Any]:
    agent = _agent("breeze", cfg, device)
    spec = get_domain(DOMAIN).spec
    g = torch.Generator().manual_seed(cfg.seed)
    obs = torch.randn(envs, spec.obs_dim, generator=g).to(device)
    z = sqrt_d_normalize(torch.randn(envs, agent.z_dim, generator=g)).to(device)
    agent.act(obs, z)  # warm-up
    _sync(device)
    began = time.perf_counter()
    for _ in range(5):
        agent.act(obs, z)
    _sync(device)
    return {"envs": envs, "k_eval": agent.cfg.k_eval,
            "ms_per_act": round((time.perf_counter() - began) / 5 * 1000, 2)}


def main(argv: list[str]) -> int:
    cfg = parse(GpuCheckConfig, argv)
    device = torch.device(cfg.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError("no CUDA device here (torch.cuda.is_available() is False); run it on "
                        "a GPU machine, or with device=cpu for its CPU part")
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    names = cfg.algorithms or registry.learning_names()
    unknown = [n for n in names if n not in registry.learning_names()]
    if unknown:
        raise UserError(f"algorithms: {unknown[0]!r} is not a learning method; known: "
                        f"{', '.join(registry.learning_names())}")
    began = time.perf_counter()
    out: dict[str, Any] = {
        "device": str(device), "preset": cfg.preset, "torch": torch.__version__,
        "cuda": torch.version.cuda, "machine": platform.processor() or platform.machine(),
        "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
        "methods": {name: check_method(name, cfg, device) for name in names},
        "fb_evaluation": time_fb_evaluation(cfg, device),
        "breeze_act": time_breeze_act(cfg, device),
    }
    if device.type == "cuda":
        out["peak_gpu_memory_mib"] = round(torch.cuda.max_memory_allocated(device) / 2**20, 1)
    out["seconds"] = round(time.perf_counter() - began, 1)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main, GpuCheckConfig, __doc__))
