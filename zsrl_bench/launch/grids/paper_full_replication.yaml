# Table 1 of the BREEZE paper as the paper's code made it, cell by cell (docs/replication.md).
# Beside paper_full.yaml (every task as ExORL defines it), this grid turns on, where that code had
# them:
# - SF-LAP, FB, VCFB, MCFB, BREEZE (zero-shot-rl's and the official BREEZE code): jaco's
#   reach_top_right scored and its z inferred with reach_bottom_right's target
#   (rewards/jaco/reach_top_right.py), and quadruped evaluated with unscaled actions, its reward
#   set re-simulated so (custom_dmc_tasks.make without action_scale.Wrapper); and on walker,
#   quadruped and jaco the reward-inference samples re-simulated as rewards/__init__.py
#   process_timesteps runs them (stale physics, draw order, the fresh environment's resets).
# - HILP (seohongpark/HILP): the first 5,000 episodes of each dataset (20,000 for jaco), its
#   replay_buffer_episodes; batch 512 as the paper's appendix says.
# Cells that differ from paper_full run in their own folder level (variant paper_code), so both
# grids' runs can be reported side by side.
# 6 methods x 3 domains x 4 datasets x 5 seeds = 360 cells, none of them paper_full's (GPU work).
name: paper_full_replication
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
  hilp: {agent: {batch_size: 512}, max_episodes: 5000, variant: paper_code}
cell_train:
  - methods: [sf_lap, fb, vcfb, mcfb, breeze]
    domains: [walker, quadruped, jaco]
    train: {replicate_stale_reward_set: true, variant: paper_code}
  - methods: [sf_lap, fb, vcfb, mcfb, breeze]
    domains: [quadruped]
    train: {replicate_unscaled_actions: true, variant: paper_code}
  - methods: [sf_lap, fb, vcfb, mcfb, breeze]
    domains: [jaco]
    train: {replicate_jaco_top_right: true, variant: paper_code}
  - methods: [hilp]
    domains: [jaco]
    train: {max_episodes: 20000}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 64
