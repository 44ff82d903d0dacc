# paper_full on ExORL's datasets replayed under the installed MuJoCo (`zsrl replay
# source=exorl domain=<d> dataset=<ds>` for each of its 12 datasets first): every episode
# restarted from its first stored state and stepped with its stored actions, as td_jepa_public's
# update_data.py and Meta Motivo's ExORL example prepare the data. Set beside paper_full's
# report, it shows what replaying changes. Same cells and options as paper_full; its runs live
# under source exorl_replayed, so no run folder is shared.
name: paper_full_replayed
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [sf_lap, fb, vcfb, mcfb, hilp, breeze]
domains: [walker, quadruped, jaco]
datasets: [rnd, aps, proto, diayn]
seeds: [0, 1, 2, 3, 4]
source: exorl_replayed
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
