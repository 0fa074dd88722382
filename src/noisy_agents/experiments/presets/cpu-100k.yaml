# The committed record (results/cpu-100k): two event-driven games of the paper's Table 1
# (Frostbite, Amidar) and one with background sound (Asteroids) x AEP, See-Hear-Explore's
# audio-visual association, RND, ICM and the random-policy reference x 5 seeds, 102,400 agent
# steps (100 PPO updates for every arm) each, intrinsic reward only: about 7.7M agent steps,
# days of background compute on 2 cores
# (two runs at a time: --max-parallel 2 --cpus-per-run 1). AEP's 10K-step phase 1 is part of its
# budget; the baselines' 10K-step random warm-up runs before step 0 and is not.
version: 1
name: cpu-100k
description: "Record: Frostbite, Amidar, Asteroids x AEP, audio-visual, RND, ICM, random x 5 seeds, 100K steps, 8 envs, intrinsic only"
envs: [Frostbite, Amidar, Asteroids]
methods: [aep, audio-visual, rnd, icm, random]
num_seeds: 5
metric: mean
train:
  steps: 102400  # 100 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
