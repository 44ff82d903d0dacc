# The laptop demo (`make demo`): six methods and the uniform-random floor on one small local
# cartpole dataset (50 episodes of the random policy, collected in seconds), two seeds. Small
# networks (preset tiny with batch 256; SF-LAP preset demo) and a few hundred to 1500
# updates, with larger learning rates where the paper's would learn too little in that budget:
# NOT the paper's settings (1M updates at batch 512 with the paper's networks). Budgets are
# counted in updates, set per method by its update cost so that every run takes 20-40 s on one
# core of an idle machine. Measured beside the former walker/RND demo on the same machine
# (README): cartpole shows every method above the floor in the aggregate IQM, in a quarter of
# the time; walker (rnd, 20 episodes, 4-7x the updates) did not.
name: demo
protocol: 2  # the evaluation protocol (CHANGELOG.md)
methods: [uniform, fb, vcfb, mcfb, sf_lap, hilp, breeze]
domains: [cartpole]
datasets: [random]
seeds: [0, 1]
source: local
collect:
  episodes: 50
  seed: 0
train:
  # one reward-inference draw for every run, as when the README's demo numbers were measured
  # (the default draws per run from the run's seed; CHANGELOG.md)
  reward_set_seed: 0
  steps: 1500
  eval_every: 500
  eval_episodes: 10
  log_every: 300
  preset: tiny
  device: cpu
method_train:
  fb: {agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.001}}
  vcfb: {steps: 1200, eval_every: 400,
         agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.0003}}
  mcfb: {steps: 600, eval_every: 200,
         agent: {batch_size: 256, lr_f: 0.001, lr_b: 0.001, lr_actor: 0.0003}}
  # SF-LAP is unstable with the tiny nets at any learning rate tried: the demo nets, paper rates
  sf_lap: {preset: demo, steps: 450, eval_every: 150}
  hilp: {steps: 1200, eval_every: 400, agent: {batch_size: 256, lr_psi: 0.001, lr_actor: 0.001}}
  breeze: {steps: 450, eval_every: 150, agent: {batch_size: 256}}
