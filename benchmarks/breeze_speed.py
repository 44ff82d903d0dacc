"""BREEZE speed: updates/s, the time split of one update, act() for a batch of envs; prints JSON.

    python benchmarks/breeze_speed.py [--updates 3] [--warmup 1] [--device cpu]
        [--domain walker --dataset rnd --regime full] [--preset demo] [--act-envs 40]
        [--act-calls 2] [--compile] [--compile-act] [--threads N]

Defaults: paper settings (BreezeConfig defaults plus the per-domain row that ``for_run`` picks;
Walker-RND full: K_train 9, T 5, K_eval 64) with walker's dims (obs 24, action 6) and random
batches of 512. The split comes from the ``breeze/*`` ``record_function`` ranges of
``BreezeAgent.update`` under ``torch.profiler`` (on CUDA: their device time):
representation = F/B forward, losses, backward and step; value = V step; policy = policy step
(its advantage weights included); sampling = the K_train-candidate next-action rejection sampling
(EMA policy T steps + F scoring); sample_z and targets (Polyak/EMA). updates/s is measured
separately, without the profiler. Peak memory: the process's max RSS (CPU) or
``torch.cuda.max_memory_allocated`` (CUDA).
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from pathlib import Path

import torch
from torch.autograd import DeviceType
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import OneLineParser  # noqa: E402 (benchmarks/ is the script's folder)

from algorithms.breeze.agent import BreezeAgent, BreezeConfig  # noqa: E402
from zsrl_bench.data.batch import Batch  # noqa: E402

DIMS = {"walker": (24, 6), "quadruped": (78, 12), "jaco": (42, 9)}
PHASES = ("representation", "value", "policy", "sampling", "sample_z", "targets")


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def random_batch(n: int, obs_dim: int, action_dim: int, device: torch.device,
                 gen: torch.Generator) -> Batch:
    def obs() -> torch.Tensor:
        return torch.randn(n, obs_dim, generator=gen).to(device)

    def action() -> torch.Tensor:
        return (torch.rand(n, action_dim, generator=gen) * 2 - 1).to(device)

    return Batch(obs=obs(), action=action(), next_obs=obs(), next_action=action(),
                 index=torch.arange(n, device=device))


def build_config(args: argparse.Namespace) -> BreezeConfig:
    values = BreezeConfig.for_run(args.domain, args.dataset, args.regime)
    if args.preset:
        values.update(BreezeConfig.PRESETS[args.preset])
    values["compile"] = args.compile
    values["compile_act"] = args.compile_act
    return BreezeConfig(**values)


def time_updates(agent: BreezeAgent, batches: list[Batch], device: torch.device) -> float:
    sync(device)
    began = time.perf_counter()
    for _step, batch in enumerate(batches):
        agent.update(batch)
    sync(device)
    return time.perf_counter() - began


def profile_split(agent: BreezeAgent, batches: list[Batch],
                  device: torch.device) -> dict[str, float]:
    """Seconds per update spent in each ``breeze/*`` range."""
    activities = [ProfilerActivity.CPU]
    if device.type == "cuda":
        activities.append(ProfilerActivity.CUDA)
    with profile(activities=activities) as prof:
        time_updates(agent, batches, device)
    split = dict.fromkeys(PHASES, 0.0)
    for event in prof.key_averages():
        name = event.key.removeprefix("breeze/")
        # the range's host-side row: on CUDA its device_time_total sums the kernels launched
        # inside it (CUDA also gets a GPU-side annotation row of the same key: skipped)
        if (event.key.startswith("breeze/") and name in split
                and event.device_type == DeviceType.CPU):
            total_us = event.device_time_total if device.type == "cuda" else event.cpu_time_total
            split[name] = total_us / 1e6 / len(batches)
    return split


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--domain", default="walker", choices=sorted(DIMS))
    parser.add_argument("--dataset", default="rnd")
    parser.add_argument("--regime", default="full")
    parser.add_argument("--preset", default=None, choices=sorted(BreezeConfig.PRESETS))
    parser.add_argument("--act-envs", type=int, default=40)
    parser.add_argument("--act-calls", type=int, default=2)
    parser.add_argument("--compile", action="store_true")
    parser.add_argument("--compile-act", action="store_true",
                        help="act's sampling loop and scoring as one compiled graph")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    obs_dim, action_dim = DIMS[args.domain]
    cfg = build_config(args)
    gen = torch.Generator().manual_seed(0)
    rss_before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    agent = BreezeAgent(cfg, obs_dim, action_dim, device, seed=0)

    def batches(n: int) -> list[Batch]:
        return [random_batch(cfg.batch_size, obs_dim, action_dim, device, gen) for _ in range(n)]

    warmup_s = time_updates(agent, batches(args.warmup), device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    timed_s = time_updates(agent, batches(args.updates), device)
    split = profile_split(agent, batches(args.updates), device)
    profiled = sum(split.values())

    obs = torch.randn(args.act_envs, obs_dim, generator=gen).to(device)
    z = agent.infer_z_from_rewards(torch.randn(256, obs_dim, generator=gen).to(device),
                                   torch.rand(256, generator=gen).to(device))
    z = z.expand(args.act_envs, -1)
    agent.act(obs, z)  # warm-up
    sync(device)
    began = time.perf_counter()
    for _ in range(args.act_calls):
        agent.act(obs, z)
    sync(device)
    act_s = (time.perf_counter() - began) / args.act_calls

    params = {name: sum(p.numel() for p in net.parameters()) for name, net in (
        ("F", agent.model.forward_net), ("B", agent.model.backward_net),
        ("V", agent.value_net), ("policy", agent.online_policy))}
    memory = {"cpu_max_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                                      1),
              "cpu_max_rss_before_agent_mb": round(rss_before_mb, 1)}
    if device.type == "cuda":
        memory["cuda_max_allocated_mb"] = round(torch.cuda.max_memory_allocated(device) / 2**20, 1)
    out = {
        "device": str(device) if device.type != "cuda" else torch.cuda.get_device_name(device),
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "setting": {"domain": args.domain, "dataset": args.dataset, "regime": args.regime,
                    "preset": args.preset, "compile": args.compile,
                    "compile_act": args.compile_act, "obs_dim": obs_dim,
                    "action_dim": action_dim, "batch_size": cfg.batch_size,
                    "k_train": cfg.k_train, "rho_a": cfg.rho_a, "k_eval": cfg.k_eval,
                    "diffusion_steps": cfg.diffusion_steps, "policy": cfg.policy,
                    "fb_enhancement": cfg.fb_enhancement},
        "params_millions": {k: round(v / 1e6, 3) for k, v in params.items()},
        "update": {"warmup_updates": args.warmup, "warmup_s": round(warmup_s, 3),
                   "timed_updates": args.updates,
                   "s_per_update": round(timed_s / args.updates, 4),
                   "updates_per_s": round(args.updates / timed_s, 4),
                   "split_s_per_update": {k: round(v, 4) for k, v in split.items()},
                   "split_fraction": {k: round(v / profiled, 3) if profiled else None
                                      for k, v in split.items()}},
        "act": {"envs": args.act_envs, "k_eval": cfg.k_eval, "rows": args.act_envs * cfg.k_eval,
                "s_per_call": round(act_s, 4), "calls": args.act_calls},
        "peak_memory": memory,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
