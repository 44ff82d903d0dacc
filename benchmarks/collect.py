"""Collection throughput with learning on: env steps/s per policy, preset and domain; one JSON.

    python benchmarks/collect.py [--domains walker,quadruped,jaco] [--presets urlb,cpu]
                                 [--policies random,rnd,aps,proto,diayn] [--steps 600]
                                 [--urlb-steps 120] [--threads N]

Each measurement builds the policy, runs ``--seed-steps`` env steps of seed frames (uniform
actions, no updates; ``num_seed_frames`` is set to that so learning starts right after), then times
the next steps: act + env step + store + every ``update_every_steps``-th step one full update
(intrinsic module, critic, actor, targets). ``urlb`` is URLB's defaults (update every 2 steps,
batch 1024), ``cpu`` the named CPU preset. Target (checked in ``targets``): >= 100 walker env
steps/s for every learning policy with ``preset=cpu`` (URLB's network sizes). On a shared
machine wall-clock rates fall with the load: the JSON also gives the load average and, per run,
env steps per CPU second of this process (= the idle-core rate with ``--threads 1``).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _script import OneLineParser  # noqa: E402 (benchmarks/ is the script's folder)

from zsrl_bench.data.policies import make_policy  # noqa: E402
from zsrl_bench.envs import get_domain  # noqa: E402
from zsrl_bench.explore.backbone import CPU_PRESETS  # noqa: E402

TARGET_STEPS_PER_S = 100.0
LEARNING = ("rnd", "aps", "proto", "diayn")


def measure(domain: str, policy_name: str, preset: str | None, seed_steps: int,
            steps: int) -> dict[str, float]:
    spec = get_domain(domain).spec
    overrides = {} if policy_name == "random" else {"num_seed_frames": seed_steps}
    policy = make_policy(policy_name, spec, 0, preset, overrides)
    episode = 0
    env = get_domain(domain).make_env(spec.tasks[0], 0)
    obs = env.reset()
    policy.begin_episode(episode)

    def step() -> None:
        nonlocal obs, episode, env
        action = policy(obs)
        policy.row_extras()
        next_obs, _, done = env.step(action)
        policy.observe(obs, action, next_obs)
        obs = next_obs
        if done:
            episode += 1
            env = get_domain(domain).make_env(spec.tasks[0], episode)
            obs = env.reset()
            policy.begin_episode(episode)

    for _ in range(seed_steps):
        step()
    updates_before = getattr(policy, "updates", 0)
    began, cpu_began = time.perf_counter(), time.process_time()
    for _ in range(steps):
        step()
    elapsed, cpu = time.perf_counter() - began, time.process_time() - cpu_began
    updates = getattr(policy, "updates", 0) - updates_before
    # CPU time of this process (all its threads): with one torch thread, steps per CPU second is
    # the rate on an otherwise idle core, whatever else the shared machine runs.
    result = {"env_steps": steps, "seconds": round(elapsed, 2),
              "env_steps_per_s": round(steps / elapsed, 1), "cpu_seconds": round(cpu, 2),
              "env_steps_per_cpu_s": round(steps / cpu, 1), "updates": updates}
    if updates:
        result["ms_per_update_incl_steps"] = round(1000 * elapsed / updates, 1)
    return result


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domains", default="walker,quadruped,jaco")
    parser.add_argument("--policies", default="random," + ",".join(LEARNING))
    parser.add_argument("--presets", default="urlb,cpu", help="urlb (defaults) and/or cpu")
    parser.add_argument("--steps", type=int, default=600, help="timed steps, cpu preset")
    parser.add_argument("--urlb-steps", type=int, default=120, help="timed steps, urlb preset")
    parser.add_argument("--seed-steps", type=int, default=300)
    parser.add_argument("--urlb-domains", default="walker", help="domains timed with urlb")
    parser.add_argument("--threads", type=int, default=None, help="torch threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    load_before = os.getloadavg()
    results: dict[str, dict] = {}
    for domain in args.domains.split(","):
        for policy in args.policies.split(","):
            runs = results.setdefault(domain, {}).setdefault(policy, {})
            if policy == "random":
                runs["none"] = measure(domain, policy, None, 0, args.steps)
                continue
            for preset in args.presets.split(","):
                if preset == "urlb" and domain not in args.urlb_domains.split(","):
                    continue
                steps = args.urlb_steps if preset == "urlb" else args.steps
                runs[preset] = measure(domain, policy, None if preset == "urlb" else preset,
                                       args.seed_steps, steps)
                print(f"{domain}/{policy}/{preset}: {runs[preset]}", file=sys.stderr)
    walker = results.get("walker", {})
    cpu_rates = {p: walker[p]["cpu"]["env_steps_per_s"] for p in LEARNING
                 if "cpu" in walker.get(p, {})}
    per_cpu_s = {p: walker[p]["cpu"]["env_steps_per_cpu_s"] for p in cpu_rates}
    report = {
        "machine": {"python": platform.python_version(), "torch": torch.__version__,
                    "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "load_average_before": [round(x, 2) for x in load_before],
                    "load_average_after": [round(x, 2) for x in os.getloadavg()]},
        "cpu_preset": CPU_PRESETS,
        "results": results,
        "targets": {"walker_cpu_preset_min_env_steps_per_s": TARGET_STEPS_PER_S,
                    "walker_cpu_preset_rates": cpu_rates,
                    "met": bool(cpu_rates) and min(cpu_rates.values()) >= TARGET_STEPS_PER_S,
                    "walker_cpu_preset_rates_per_cpu_s": per_cpu_s,
                    "met_per_cpu_s": bool(per_cpu_s)
                    and min(per_cpu_s.values()) >= TARGET_STEPS_PER_S},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
