# The BREEZE paper's Kitchen figure (fig:kitchen_result, fig:cur_kitchen): D4RL Kitchen mixed and
# partial, full data, goal-conditioned evaluation (z from the task's goal observation), normalized
# score 25 x return. Methods the harness can train: FB and BREEZE (run by the paper) and HILP (its
# Kitchen box comes from the HILP paper, with the goal-conditioned baselines GCBC, GCIVL, GCIQL,
# QRL, CRL, HIQL, which are reported numbers, not zero-shot methods). The paper used the D4RL v0
# files; this grid reads the Minari v2 re-simulations, which match the FrankaKitchen-v1 evaluation
# env (source: d4rl reads v0 files instead; see docs/kitchen.md).
# 3 methods x 1 domain x 2 datasets x 5 seeds = 30 runs of 1M updates each (GPU work).
name: paper_kitchen
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [fb, hilp, breeze]
domains: [kitchen]
datasets: [mixed, partial]
seeds: [0, 1, 2, 3, 4]
source: minari
subsample: null
train:
  steps: 1000000
  eval_every: 10000
  eval_episodes: 10
  device: cuda
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 32
