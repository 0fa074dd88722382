# Section 4.4: what matters in AEP. sound-regression predicts sound textures instead of event
# classes; sound-novelty keeps phase 1's novelty reward throughout; aep-random-collection
# collects phase-1 sounds with a random policy that does not learn, inside the budget.
version: 1
name: paper-ablations
description: "Ablations: Amidar, BattleZone, Carnival x AEP vs sound-regression, sound-novelty, aep-random-collection x 3 seeds, 2M steps, 8 envs"
envs: [Amidar, BattleZone, Carnival]
methods: [aep, sound-regression, sound-novelty, aep-random-collection]
num_seeds: 3
metric: mean
train:
  steps: 2000000
  num_envs: 8
  extrinsic: false
