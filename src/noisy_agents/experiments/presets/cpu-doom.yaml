# The committed record (results/cpu-doom): intrinsic-only exploration in a ViZDoom scenario whose
# sounds carry its events (shots, monsters' cries and deaths, the player's pain), AEP against RND
# and the random-policy reference at the same budget. The extrinsic return (kills minus a death)
# is only logged, never rewarded.
version: 1
name: cpu-doom
description: "Record: Doom/DefendTheCenter x AEP, RND, random x 5 seeds, 51K steps, 8 envs, intrinsic only"
envs: [Doom/DefendTheCenter]
methods: [aep, rnd, random]
num_seeds: 5
metric: mean
train:
  steps: 51200  # 50 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
