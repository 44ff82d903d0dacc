# Table 2 of the BREEZE paper: the 100k-transition uniform subsample (fixed seed 42).
# 4 methods x 3 domains x 4 datasets x 5 seeds = 240 runs of 1M updates each (GPU work).
name: paper_100k
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [fb, vcfb, mcfb, breeze]
domains: [walker, quadruped, jaco]
datasets: [rnd, aps, proto, diayn]
seeds: [0, 1, 2, 3, 4]
source: exorl
subsample: 100000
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
