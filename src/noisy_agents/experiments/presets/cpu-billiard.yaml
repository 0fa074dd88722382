# The committed record (results/cpu-billiard): the physics world's Figure 4 at a quarter of the
# paper's 200K steps (51,200: 50 updates). Billiard's extrinsic reward is always 0; reports rank
# methods by collisions per episode.
version: 1
name: cpu-billiard
description: "Record: Billiard x AEP, RND, ICM x 3 seeds, 50K steps, 8 envs, collisions per episode"
envs: [Billiard]
methods: [aep, rnd, icm]
num_seeds: 3
metric: mean
train:
  steps: 51200  # 50 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
