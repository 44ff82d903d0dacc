# Table 2 of the BREEZE paper (100k-transition subsamples) as the paper's code made it: jaco's
# reach_top_right with reach_bottom_right's target, quadruped with unscaled actions and the
# reward-inference samples re-simulated from stale physics, as in paper_full_replication.yaml
# (docs/replication.md).
# 4 methods x 3 domains x 4 datasets x 5 seeds = 240 cells (GPU work).
name: paper_100k_replication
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
domain_train:
  walker: {replicate_stale_reward_set: true, variant: paper_code}
  quadruped: {replicate_unscaled_actions: true, replicate_stale_reward_set: true,
              variant: paper_code}
  jaco: {replicate_jaco_top_right: true, replicate_stale_reward_set: true, variant: paper_code}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 32
