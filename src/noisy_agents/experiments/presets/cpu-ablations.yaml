# The committed record (results/cpu-ablations): the paper's ablations on Amidar at the budget of
# cpu-100k (same steps, envs and seeds), so each compares with cpu-100k's Amidar/aep runs:
# sound-regression (regress the sound features instead of predicting the event class),
# sound-novelty (phase 1's cluster novelty as the reward throughout) and aep-random-collection
# (phase 1 with random actions instead of the novelty-seeking policy).
version: 1
name: cpu-ablations
description: "Record: Amidar x sound-regression, sound-novelty, aep-random-collection x 2 seeds, 100K steps (compare cpu-100k's aep)"
envs: [Amidar]
methods: [sound-regression, sound-novelty, aep-random-collection]
num_seeds: 2
metric: mean
train:
  steps: 102400  # 100 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
