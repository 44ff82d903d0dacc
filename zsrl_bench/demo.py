"""``make demo``: collect a small local walker dataset, train FB on it, evaluate zero-shot.

Uses the ``demo`` preset (smaller networks and batch than the paper) so that it finishes in a
few minutes on a 2-core laptop; the output says so. Paper settings are the defaults of
``zsrl train``.
"""

from __future__ import annotations

import sys
import time

from zsrl_bench.data.collect import collect
from zsrl_bench.paths import data_root, results_root
from zsrl_bench.train import TrainConfig, run_train

DEMO_EPISODES = 20
DEMO_STEPS = 6000


def main() -> int:
    began = time.perf_counter()
    root = data_root()
    print(f"[demo] collecting {DEMO_EPISODES} random walker episodes into {root}/local/walker/random",
          file=sys.stderr)
    collect("walker", "random", DEMO_EPISODES, root, seed=0)
    cfg = TrainConfig(algorithm="fb", domain="walker", dataset="random", source="local", seed=0,
                      steps=DEMO_STEPS, eval_every=DEMO_STEPS // 3, eval_episodes=5,
                      log_every=250, preset="demo",
                      run_dir=str(results_root() / "demo" / "fb_walker_random_seed0"))
    print(f"[demo] training FB (preset=demo, {DEMO_STEPS} updates; the paper uses 1M updates "
          "at batch 512 with larger networks)", file=sys.stderr)
    run_train(cfg)
    print(f"[demo] done in {time.perf_counter() - began:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
