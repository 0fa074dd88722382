# The committed record (results/cpu-100k): two event-driven games of the paper's Table 1
# (Frostbite, Amidar) and one with background sound (Asteroids) x AEP, RND, ICM x 2 seeds,
# 102,400 agent steps (100 updates) each, intrinsic reward only: 1.84M agent steps, more than
# one sitting on 2 cores (two runs at a time: --max-parallel 2 --cpus-per-run 1). AEP keeps its
# 10K-step phase 1, the baselines their 10K-step random warm-up.
version: 1
name: cpu-100k
description: "Record: Frostbite, Amidar, Asteroids x AEP, RND, ICM x 2 seeds, 100K steps, 8 envs, intrinsic only"
envs: [Frostbite, Amidar, Asteroids]
methods: [aep, rnd, icm]
num_seeds: 2
metric: mean
train:
  steps: 102400  # 100 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
