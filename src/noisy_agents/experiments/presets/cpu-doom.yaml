# The committed record (results/cpu-doom): intrinsic-only exploration in a ViZDoom scenario whose
# sounds carry its events (shots, monsters' cries and deaths, the player's pain), AEP against RND
# at the same budget. The extrinsic return (kills minus a death) is only logged, never rewarded.
version: 1
name: cpu-doom
description: "Record: Doom/DefendTheCenter x AEP, RND x 2 seeds, 51K steps, 8 envs, intrinsic only"
envs: [Doom/DefendTheCenter]
methods: [aep, rnd]
num_seeds: 2
metric: mean
train:
  steps: 51200  # 50 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
