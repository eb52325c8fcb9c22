# examples/sweep.toml as YAML: the same eight trials.
#   pbrl-gym sweep examples/sweep.yaml --out runs/sweep-example
#   pbrl-gym report runs/sweep-example
name: example
seeds: [0, 1]
algos: [sac-true, star]     # sac-true is the baseline that normalises the scores
baseline: sac-true

flags:                      # pbrl-gym train flags of every trial
  steps: 800
  hidden: 32
  batch: 32
  segment_length: 10
  reward_updates: 20
  eval_episodes: 2
  eval_every: 200
  rerun: false

tasks:
  - env: InvertedDoublePendulum-v5
    max_feedback: 20
  - env: InvertedPendulum-v5
    max_feedback: 20
