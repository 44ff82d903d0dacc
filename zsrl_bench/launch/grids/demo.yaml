# The laptop demo (`make demo`): six methods and the uniform-random floor on one small local walker
# dataset (20 episodes of URLB's RND collector, preset cpu), two seeds. Small networks (preset
# tiny with batch 256; SF-LAP preset demo) and a few thousand updates, with larger learning rates where the paper's
# would learn too little in that budget: NOT the paper's settings (1M updates at batch 512 with
# the paper's networks). Budgets are set per method by its update speed so that every run takes
# about 1.5 minutes on one core (README: the measured time and margins over the floor).
name: demo
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [uniform, fb, vcfb, mcfb, sf_lap, hilp, breeze]
domains: [walker]
datasets: [rnd]
seeds: [0, 1]
source: local
collect:
  episodes: 20
  seed: 0
  preset: cpu
train:
  # one reward-inference draw for every run, as when the README's demo numbers were measured
  # (the default draws per run from the run's seed; CHANGELOG.md)
  reward_set_seed: 0
  steps: 9000
  eval_every: 3000
  eval_episodes: 10
  log_every: 500
  preset: tiny
  device: cpu
method_train:
  fb: {agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.001}}
  vcfb: {steps: 7500, eval_every: 2500,
         agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.0003}}
  mcfb: {steps: 4500, eval_every: 1500,
         agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.0003}}
  # SF-LAP is unstable with the tiny nets at any learning rate tried: the demo nets, paper rates
  sf_lap: {preset: demo, steps: 4000, eval_every: 1000}
  hilp: {steps: 7500, eval_every: 2500, agent: {batch_size: 256, lr_psi: 0.001, lr_actor: 0.001}}
  breeze: {steps: 2100, eval_every: 700, agent: {batch_size: 256}}
