# The committed record (results/cpu-ablations): the paper's ablations on Amidar at the budget of
# cpu-100k (same steps, envs and seeds), beside AEP itself: sound-regression (regress the sound
# features instead of predicting the event class), sound-novelty (phase 1's cluster novelty as
# the reward throughout) and aep-random-collection (phase 1's 10,240 steps acted at random,
# inside the budget, with no PPO update on them; phase 2 from step 10,240, as AEP's). AEP's own
# runs are cpu-100k's (the same configs), reused rather than trained twice.
version: 1
name: cpu-ablations
description: "Record: Amidar x AEP, sound-regression, sound-novelty, aep-random-collection x 5 seeds, 100K steps"
envs: [Amidar]
methods: [aep, sound-regression, sound-novelty, aep-random-collection]
num_seeds: 5
metric: mean
reuse: [cpu-100k]
train:
  steps: 102400  # 100 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
