# The ExORL protocol of TD-JEPA (Bagatella et al. 2025, arXiv 2510.00739), as its code runs it
# (marbaga/td_jepa_public scripts/train/proprio/launch_{td_jepa,td_jepa_sym,rldp,sf}_dmc.py at
# 9152a32): RND data cut to its first 5,000 episodes, 3M updates at batch 1024 (gamma 0.98; the
# point-mass maze 0.99 with lr_actor 1e-6, each method's for_run), an evaluation every 250,000
# updates of 10 episodes per task, 10,000 reward-labelled transitions drawn anew at each
# evaluation, z from rewards on every domain (the maze too), the peers' task set (tasks=[field]:
# walker stand/walk/run/spin, cheetah walk/walk_backward/run/run_backward, quadruped
# stand/walk/run/jump, the maze's 8 tasks) and its five seeds. Its methods at the base config of
# their launchers (docs/methods/td_jepa.md, rldp.md, byol.md, icvf.md), beside this harness's
# other zero-shot methods at their own defaults with the same data, budget and batch.
# 12 methods x 4 domains x 1 dataset x 5 seeds = 240 runs of 3M updates (GPU work).
name: td_jepa_dmc
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [td_jepa, td_jepa_sym, rldp, byol, byol_gamma, icvf, fb, vcfb, mcfb, sf_lap, hilp,
          breeze]
domains: [walker, cheetah, quadruped, point_mass_maze]
datasets: [rnd]
seeds: [3917, 3502, 8948, 9460, 4729]
source: exorl
subsample: null
train:
  steps: 3000000
  eval_every: 250000
  eval_episodes: 10
  reward_set_size: 10000
  reward_set_redraw: true
  max_episodes: 5000
  tasks: [field]
  device: cuda
  variant: td_jepa
  agent: {batch_size: 1024}
slurm:
  time_min: 2880
  gpus: 1
  cpus: 8
  mem_gb: 64
