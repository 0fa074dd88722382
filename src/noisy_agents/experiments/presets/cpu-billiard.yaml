# The committed record (results/cpu-billiard): the physics world's Figure 4 at a quarter of the
# paper's 200K steps (51,200: 50 updates for every arm). Billiard's extrinsic reward is always 0;
# reports rank methods by the agent's contacts with objects per episode (the paper's claim: AEP
# makes the agent interact with objects), the other kinds of contact beside it.
version: 1
name: cpu-billiard
description: "Record: Billiard x AEP, audio-visual, RND, ICM, random x 5 seeds, 51K steps, 8 envs, agent-object contacts per episode"
envs: [Billiard]
methods: [aep, audio-visual, rnd, icm, random]
num_seeds: 5
metric: mean
train:
  steps: 51200  # 50 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
