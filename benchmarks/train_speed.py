"""Training and evaluation speed of the registered methods; prints one JSON line per method.

    python benchmarks/train_speed.py [algorithm=<name>] [batch_size=512] [device=cpu] [steps=20]
        [warmup=3] [eval=false] [eval_episodes=10] [preset=<name>] [threads=<n>]
        [compiled=false] [compile_backend=inductor] [gemm_floor=true]

Each method is built with its paper settings for walker (obs 24, action 6; per-domain defaults
applied as the trainer does, then ``batch_size``) and updated on synthetic random batches that
already sit on the device, so the number is the update's own cost. Peak memory is
``torch.cuda.max_memory_allocated`` on CUDA and the process's peak RSS on CPU (``getrusage``;
without ``algorithm=`` every method runs in its own process so the peaks do not mix).
``eval=true`` also times :func:`zsrl_bench.training.evaluate.evaluate` on the 4 walker tasks x
``eval_episodes`` episodes with random z's, batched (one network call per env step for all
episodes) and one env at a time.
"""

from __future__ import annotations

import json
import platform
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch
from torch.utils._python_dispatch import TorchDispatchMode

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import run_script  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.agents import registry  # noqa: E402
from zsrl_bench.core.config import parse  # noqa: E402
from zsrl_bench.data.batch import Batch  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402
from zsrl_bench.nets.layers import sqrt_d_normalize  # noqa: E402
from zsrl_bench.training.trainer import TrainConfig, algorithm_config  # noqa: E402

DOMAIN = "walker"
EPISODE_ROWS = 1001  # rows per synthetic episode (T + 1, as ExORL walker)
EPISODES = 20  # synthetic episodes (HILP's goal sampler needs episode structure)
N_BATCHES = 8  # distinct pre-built batches, cycled


@dataclass
class SpeedConfig:
    algorithm: str | None = None  # a registered method; None: every one, each in a subprocess
    batch_size: int = 512  # transitions per update (overrides the method's default)
    device: str = "cpu"  # cpu | cuda | cuda:N
    steps: int = 20  # timed updates
    warmup: int = 3  # untimed updates first (allocator, lazy init)
    eval: bool = False  # also time batched vs one-at-a-time evaluation
    eval_episodes: int = 10  # episodes per walker task for eval=true
    preset: str | None = None  # a method preset (e.g. tiny for a smoke run); None: paper nets
    threads: int | None = None  # torch.set_num_threads; None: torch's default
    compiled: bool = False  # also time the compile_update form beside eager
    compile_backend: str = "inductor"  # inductor | aot_eager
    gemm_floor: bool = True  # the update's matmul FLOPs and their time alone (module docstring)
    seed: int = 0


def synthetic_dataset(obs_dim: int, action_dim: int, device: torch.device) -> SimpleNamespace:
    """Random observations and actions in EPISODES episodes, with ``rows``, ``episode_end`` and
    ``statistics()`` like an ``OfflineDataset`` (the ``TransitionData`` that ``prepare``
    reads)."""
    g = torch.Generator(device=device).manual_seed(0)
    n_rows = EPISODES * EPISODE_ROWS
    row = torch.arange(n_rows, device=device)
    step = row % EPISODE_ROWS
    rows = row[(step != 0) & (step != EPISODE_ROWS - 1)]
    observations = torch.randn(n_rows, obs_dim, generator=g, device=device)
    actions = torch.rand(n_rows, action_dim, generator=g, device=device) * 2 - 1

    def statistics() -> dict[str, torch.Tensor]:
        obs, act = observations[rows - 1], actions[rows]
        return {"obs_mean": obs.mean(0), "obs_std": obs.std(0), "action_mean": act.mean(0),
                "action_std": act.std(0)}

    return SimpleNamespace(observations=observations, actions=actions, rows=rows,
                           episode_end=(rows // EPISODE_ROWS) * EPISODE_ROWS + EPISODE_ROWS - 1,
                           statistics=statistics)


def synthetic_batches(data: SimpleNamespace, action_dim: int, batch_size: int,
                      device: torch.device) -> list[Batch]:
    g = torch.Generator(device=device).manual_seed(1)
    batches = []
    for _ in range(N_BATCHES):
        row = data.rows[torch.randint(len(data.rows), (batch_size,), generator=g, device=device)]
        batches.append(Batch(
            obs=data.observations[row - 1],
            action=torch.rand(batch_size, action_dim, generator=g, device=device) * 2 - 1,
            next_obs=data.observations[row],
            next_action=torch.rand(batch_size, action_dim, generator=g, device=device) * 2 - 1,
            index=row,  # one task's rewards, for the single-task references
            reward=torch.rand(batch_size, 1, generator=g, device=device)))
    return batches


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def peak_memory_mib(device: torch.device) -> tuple[float, str]:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20, "cuda_max_memory_allocated"
    # Linux reports ru_maxrss in KiB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "cpu_peak_rss_process"


def time_eval(agent: Any, z_dim: int, episodes: int, seed: int,
              device: torch.device) -> dict[str, Any]:
    """Batched evaluation (environments built, then stepped together) and the references' way
    (one dm_control environment at a time); ``benchmarks/eval_speed.py`` has the full split."""
    from eval_speed import one_env_at_a_time  # this folder: the references' way, timed there too

    from zsrl_bench.training.evaluate import evaluate

    tasks = list(get_domain(DOMAIN).spec.tasks)
    g = torch.Generator().manual_seed(seed)
    z_by_task = {t: sqrt_d_normalize(torch.randn(z_dim, generator=g)).to(device) for t in tasks}
    out: dict[str, Any] = {"tasks": tasks, "episodes_per_task": episodes}
    began = time.perf_counter()
    evaluate(agent, DOMAIN, z_by_task, episodes, seed, 0, device)  # all envs in one act call
    _sync(device)
    out["batched_s"] = round(time.perf_counter() - began, 2)
    began = time.perf_counter()  # the references' way: one env, one act call per step
    one_env_at_a_time(agent, DOMAIN, tasks, episodes, seed, z_by_task, device)
    _sync(device)
    out["one_at_a_time_s"] = round(time.perf_counter() - began, 2)
    out["speedup"] = round(out["one_at_a_time_s"] / max(out["batched_s"], 1e-9), 2)
    return out


_MATMULS = {"mm", "addmm", "bmm", "baddbmm"}


class _MatmulRecorder(TorchDispatchMode):
    """Records (op name, operand shapes) of every matrix product dispatched while active."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[str, tuple[tuple[int, ...], ...]]] = []

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None
                           ) -> Any:
        name = func.overloadpacket.__name__
        if name in _MATMULS:
            operands = args[1:3] if name in ("addmm", "baddbmm") else args[:2]
            self.calls.append((name, tuple(tuple(t.shape) for t in operands)))
        return func(*args, **(kwargs or {}))


def _matmul_flops(shapes: tuple[tuple[int, ...], ...]) -> int:
    """2 x (batch) x m x k x n for [(b,) m, k] @ [(b,) k, n]."""
    a, b = shapes
    batch = a[0] if len(a) == 3 else 1
    return 2 * batch * a[-2] * a[-1] * b[-1]


def _time_matmul(shapes: tuple[tuple[int, ...], ...], device: torch.device,
                 repeats: int = 20) -> float:
    """Seconds of one product of these shapes alone (the median of ``repeats``)."""
    a, b = (torch.randn(s, device=device) for s in shapes)
    product = torch.bmm if len(shapes[0]) == 3 else torch.mm
    product(a, b)
    times = []
    for _ in range(repeats):
        _sync(device)
        began = time.perf_counter()
        product(a, b)
        _sync(device)
        times.append(time.perf_counter() - began)
    return sorted(times)[len(times) // 2]


def gemm_floor(update: Any, batch: Batch, device: torch.device) -> dict[str, Any]:
    """One update's matrix products (recorded while it runs) and their time alone."""
    recorder = _MatmulRecorder()
    with recorder:
        update(batch)
    counts: dict[tuple[tuple[int, ...], ...], int] = {}
    for _, shapes in recorder.calls:
        counts[shapes] = counts.get(shapes, 0) + 1
    seconds = sum(n * _time_matmul(shapes, device) for shapes, n in counts.items())
    flops = sum(n * _matmul_flops(shapes) for shapes, n in counts.items())
    return {"matmuls": len(recorder.calls), "distinct_shapes": len(counts),
            "gflop": round(flops / 1e9, 3), "seconds": round(seconds, 5),
            "gflop_per_s": round(flops / 1e9 / seconds, 2) if seconds else None,
            "updates_per_s": round(1 / seconds, 2) if seconds else None}


def time_updates(update: Any, batches: list[Batch], warmup: int, steps: int,
                 device: torch.device) -> tuple[float, dict[str, torch.Tensor]]:
    """(updates/s over ``steps`` updates after ``warmup`` untimed ones, the last metrics); each
    loop cycles through ``batches`` from its first."""
    for step in range(warmup):
        update(batches[step % len(batches)])
    _sync(device)
    began = time.perf_counter()
    for step in range(steps):
        metrics = update(batches[step % len(batches)])
    _sync(device)
    return steps / (time.perf_counter() - began), metrics


def param_diff(a: Any, b: Any) -> float:
    """The largest absolute difference between two agents' model parameters (on any device)."""
    return max(float((p.detach().cpu() - q.detach().cpu()).abs().max()) for p, q in
               zip(a.model.parameters(), b.model.parameters(), strict=True))


def _build(cfg: SpeedConfig, device: torch.device) -> tuple[Any, Any, SimpleNamespace]:
    spec = get_domain(DOMAIN).spec
    algo_cfg = algorithm_config(TrainConfig(algorithm=cfg.algorithm, domain=DOMAIN,
                                            preset=cfg.preset,
                                            agent={"batch_size": cfg.batch_size}))
    agent = registry.get(cfg.algorithm).agent_cls(algo_cfg, spec.obs_dim, spec.action_dim,
                                                  device, cfg.seed)
    data = synthetic_dataset(spec.obs_dim, spec.action_dim, device)
    agent.prepare(data)
    return agent, algo_cfg, data


def compiled_speed(cfg: SpeedConfig, device: torch.device, batches: list[Batch],
                   eager: Any, floor: dict[str, Any] | None) -> dict[str, Any]:
    """The compile_update form of a second agent from the same seed, taking the batches
    ``eager`` took, in its order: first call s, updates/s over the last ``cfg.steps``, fraction
    of the floor, and the parameter difference from ``eager`` at the end."""
    from zsrl_bench.training.compiled import compiled_update

    agent, _, _ = _build(cfg, device)
    update = compiled_update(agent.update, device, cfg.compile_backend)
    turned = batches[1:] + batches[:1]  # what eager's timing got after the floor's update (batch 0)
    order = ([batches[0]] if floor is not None else []) + \
        [turned[i % N_BATCHES] for i in range(cfg.warmup)] + \
        [turned[i % N_BATCHES] for i in range(cfg.steps)]
    began = time.perf_counter()
    update(order[0])
    first_call = time.perf_counter() - began
    for batch in order[1:-cfg.steps]:
        update(batch)
    per_s, _ = time_updates(update, order[-cfg.steps:], 0, cfg.steps, device)
    out: dict[str, Any] = {
        "backend": cfg.compile_backend, "first_call_s": round(first_call, 2),
        "updates_per_s": round(per_s, 3), "max_param_abs_diff_vs_eager": param_diff(agent, eager)}
    if floor is not None and floor["updates_per_s"]:
        out["fraction_of_gemm_floor"] = round(per_s / floor["updates_per_s"], 4)
    return out


def bench(cfg: SpeedConfig) -> dict[str, Any]:
    """Updates/s, peak memory and (optionally) evaluation time of ``cfg.algorithm``."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = torch.device(cfg.device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    spec = get_domain(DOMAIN).spec
    agent, algo_cfg, data = _build(cfg, device)
    batches = synthetic_batches(data, spec.action_dim, cfg.batch_size, device)
    # the floor's recorded update comes first, so a compiled twin can take the same updates
    floor = gemm_floor(agent.update, batches[0], device) if cfg.gemm_floor else None
    per_s, metrics = time_updates(agent.update, batches[1:] + batches[:1], cfg.warmup,
                                  cfg.steps, device)
    elapsed = cfg.steps / per_s
    finite = all(bool(torch.isfinite(v)) for v in metrics.values())
    memory, memory_kind = peak_memory_mib(device)
    result: dict[str, Any] = {
        "algorithm": cfg.algorithm, "device": str(device), "batch_size": cfg.batch_size,
        "preset": cfg.preset, "steps": cfg.steps, "updates_per_s": round(cfg.steps / elapsed, 3),
        "seconds_per_update": round(elapsed / cfg.steps, 4),
        "peak_memory_mib": round(memory, 1), "memory_kind": memory_kind,
        "parameters": sum(p.numel() for p in agent.model.parameters()),
        "metrics_finite": finite, "torch": torch.__version__, "threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
    }
    if floor is not None:
        result["gemm_floor"] = floor
        if floor["updates_per_s"]:
            result["fraction_of_gemm_floor"] = round(per_s / floor["updates_per_s"], 4)
    if cfg.compiled:
        result["compiled"] = compiled_speed(cfg, device, batches, agent, floor)
    if device.type == "cuda":
        result["gpu"] = torch.cuda.get_device_name(device)
    if cfg.eval:
        result["eval"] = time_eval(agent, algo_cfg.z_dim, cfg.eval_episodes, cfg.seed, device)
    return result


def main(argv: list[str]) -> int:
    cfg = parse(SpeedConfig, argv)
    if cfg.algorithm is not None:
        print(json.dumps(bench(cfg)), flush=True)
        return 0
    others = [a for a in argv if not a.startswith("algorithm=")]
    code = 0
    for name in registry.learning_names():
        done = subprocess.run([sys.executable, __file__, f"algorithm={name}", *others])
        code = code or done.returncode
    return code


if __name__ == "__main__":
    sys.exit(run_script(main, SpeedConfig, __doc__))
