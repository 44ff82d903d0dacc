# The ExORL setting of zero-shot-rl (Jeen et al., NeurIPS 2024, "Zero-Shot RL from Low Quality
# Data"): its zero-shot methods and CQL, its single-task normaliser, on its four domains
# and three datasets, 100k-transition subsample.
# As its code (enjeeneer/zero-shot-rl main_exorl.py, agents/*/config.yaml): 1M updates, an
# evaluation every 20,000 updates of 10 episodes per task, 10,000 reward-labelled samples for
# z; the maze infers z from each task's goal state (agents/workspaces.py), every other domain
# from rewards. Tasks are ExORL's (quadruped: stand, walk, run, jump; zero-shot-rl's paper
# evaluates its own stand, roll, roll_fast, jump, escape, which this harness does not have).
# zero_shot_rl_full.yaml is the same on the full datasets.
# Its runs live under the variant zero_shot_rl (.../fb/zero_shot_rl/seed_0), apart from the
# paper grids' runs of the same cells, which evaluate every 10,000 updates.
# zero_shot_rl_100k_replication.yaml turns on that code's quirks as well.
# CQL trains one learner per task in each run (docs/methods/cql.md); `zsrl report` then also
# normalises every score by CQL's, task by task (its Figure 2).
# 5 methods x 4 domains x 3 datasets x 5 seeds = 300 runs of 1M updates each (GPU work).
name: zero_shot_rl_100k
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [sf_lap, fb, vcfb, mcfb, cql]
reference: cql  # the report's second normaliser (zero-shot-rl's Figure 2)
domains: [walker, quadruped, point_mass_maze, jaco]
datasets: [rnd, diayn, random]
seeds: [0, 1, 2, 3, 4]
source: exorl
subsample: 100000
train:
  steps: 1000000
  eval_every: 20000
  eval_episodes: 10
  device: cuda
  variant: zero_shot_rl
cell_train:
  - methods: [sf_lap, fb, vcfb, mcfb]
    domains: [point_mass_maze]
    train: {z_from_goal: true}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 32
