# ExORL's own offline protocol for TD3+BC (Yarats et al. 2022, "Don't Change the Algorithm,
# Change the Data"; denisyarats/exorl train_offline.py, agent/td3_bc.yaml): 500k updates, an
# evaluation every 10,000 updates of 10 episodes, on the data its replay loader holds: 4
# workers, each loading its episodes (every 4th file) until it holds 250,000 transitions, the
# episode that crosses the cap included: 251 episodes each, the first 1,004 episodes of the sorted
# files (max_episodes). ExORL scores a cell by the plain mean of its 10 episodes; `zsrl report`
# gives per-task IQMs, and store/returns has every episode for the mean (docs/methods/td3_bc.md).
# 1 method x 3 domains x 4 datasets x 5 seeds = 60 runs of 500k updates (GPU work).
name: exorl_td3_bc
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [td3_bc]
domains: [walker, quadruped, jaco]
datasets: [rnd, aps, proto, diayn]
seeds: [0, 1, 2, 3, 4]
source: exorl
subsample: null
train:
  steps: 500000
  eval_every: 10000
  eval_episodes: 10
  max_episodes: 1004
  device: cuda
  variant: exorl
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 32
