# Section 4.3 at the paper's budget: the physics world for 200K steps with 8 envs (the paper does
# not say how many seeds; 5, under the record's statistics). Billiard's extrinsic reward is
# always 0; reports rank methods by the agent's contacts with objects per episode (the paper's
# claim: AEP makes the agent interact with objects), every kind of contact beside it, and AEP's
# runs report which contact kinds their event classes hear (events/summary.json).
version: 1
name: paper-billiard
description: "Physics world: Billiard x AEP, ICM, RND, random x 5 seeds, 200K steps, 8 envs, agent-object contacts per episode"
envs: [Billiard]
methods: [aep, icm, rnd, random]
num_seeds: 5
metric: mean
train:
  steps: 200000  # the paper's: 195 updates of 8 envs x 128 steps (199,680 steps)
  num_envs: 8
  extrinsic: false
