# The laptop demo: a small local random-policy walker dataset, small networks (preset=demo),
# two seeds. `make demo` runs it through the launcher and the report.
name: demo
methods: [fb]
domains: [walker]
datasets: [random]
seeds: [0, 1]
source: local
collect:
  episodes: 20
  seed: 0
train:
  steps: 8000
  eval_every: 2000
  eval_episodes: 5
  log_every: 250
  preset: demo
  device: cpu
