# Table 1 of the BREEZE paper: six methods on the full ExORL datasets, every task as ExORL defines
# it. Every method at batch 512, as the paper's appendix says ("We set the batch size to 512 ...
# for baselines"): HILP's own default is 1024. paper_full_replication.yaml runs the cells the
# paper's code made differently the way that code made them.
# 6 methods x 3 domains x 4 datasets x 5 seeds = 360 runs of 1M updates each (GPU work).
name: paper_full
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [sf_lap, fb, vcfb, mcfb, hilp, breeze]
domains: [walker, quadruped, jaco]
datasets: [rnd, aps, proto, diayn]
seeds: [0, 1, 2, 3, 4]
source: exorl
subsample: null
train:
  steps: 1000000
  eval_every: 10000
  eval_episodes: 10
  device: cuda
method_train:
  hilp: {agent: {batch_size: 512}}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 64
