# How much HILP's episode cut moves its numbers: seohongpark/HILP loads the first 5,000 ExORL
# episodes (replay_buffer_episodes; 20,000 for jaco) while the paper says full datasets. HILP at
# the paper's batch 512 on RND, with the full data (variant full: paper_full's own run folders)
# and with the cut (variant episode_cut), three seeds each (docs/replication.md).
# 1 method x 2 variants x 3 domains x 1 dataset x 3 seeds = 18 runs of 1M updates (GPU work).
name: hilp_episode_cut
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [hilp]
domains: [walker, quadruped, jaco]
datasets: [rnd]
seeds: [0, 1, 2]
source: exorl
subsample: null
train:
  steps: 1000000
  eval_every: 10000
  eval_episodes: 10
  device: cuda
  agent: {batch_size: 512}
variants:
  full: {variant: null}
  episode_cut: {max_episodes: 5000}
cell_train:
  - variants: [episode_cut]
    domains: [jaco]
    train: {max_episodes: 20000}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 64
