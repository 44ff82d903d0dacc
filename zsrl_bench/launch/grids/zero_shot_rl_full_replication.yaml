# zero_shot_rl_full.yaml as enjeeneer/zero-shot-rl's code ran it, quirks included
# (docs/replication.md): walker and quadruped evaluated with unscaled actions
# (custom_dmc_tasks.make without action_scale.Wrapper; CQL's evaluation uses the same
# environment), jaco's reach_top_right scored with reach_bottom_right's target
# (rewards/jaco/reach_top_right.py), and the reward-inference samples of the zero-shot methods
# re-simulated as rewards/__init__.py process_timesteps runs them (stale physics, draw order,
# the fresh environment's hidden resets). The maze infers z from goal states, as in
# zero_shot_rl_full.yaml. Runs live under the variant zero_shot_rl_code.
# 5 methods x 4 domains x 3 datasets x 5 seeds = 300 runs of 1M updates each (GPU work).
name: zero_shot_rl_full_replication
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [sf_lap, fb, vcfb, mcfb, cql]
reference: cql  # the report's second normaliser (zero-shot-rl's Figure 2)
domains: [walker, quadruped, point_mass_maze, jaco]
datasets: [rnd, diayn, random]
seeds: [0, 1, 2, 3, 4]
source: exorl
subsample: null
train:
  steps: 1000000
  eval_every: 20000
  eval_episodes: 10
  device: cuda
  variant: zero_shot_rl_code
cell_train:
  - methods: [sf_lap, fb, vcfb, mcfb]
    domains: [point_mass_maze]
    train: {z_from_goal: true}
  - methods: [sf_lap, fb, vcfb, mcfb, cql]
    domains: [walker, quadruped]
    train: {replicate_unscaled_actions: true}
  - methods: [sf_lap, fb, vcfb, mcfb, cql]
    domains: [jaco]
    train: {replicate_jaco_top_right: true}
  - methods: [sf_lap, fb, vcfb, mcfb]
    domains: [walker, quadruped, jaco]
    train: {replicate_stale_reward_set: true}
slurm:
  time_min: 1440
  gpus: 1
  cpus: 8
  mem_gb: 64
