# A pilot of the paper's section 4.2 at a CPU budget: AEP with the extrinsic reward against
# plain PPO on the extrinsic reward alone, in the two games whose ratios the paper states
# (AEP: 4x PPO's max episodic return in Venture, about 30x in PrivateEye, at 4M steps and 32
# envs). The two value heads are RND's, as the paper says: gamma 0.99 intrinsic, gamma_ext
# 0.999, ext_coef 2, int_coef 1 (TrainConfig's defaults), and plain PPO shares the extrinsic
# stream. 3 seeds carry no per-game claim (the smallest exact two-sided p is then 0.1): read it
# for a gross effect, such as zero against non-zero on every seed.
version: 1
name: cpu-hard-pilot
description: "Hard-exploration pilot: Venture, PrivateEye x AEP+extrinsic vs PPO x 3 seeds, 512K steps, 8 envs, max episodic return"
envs: [Venture, PrivateEye]
methods: [aep, ppo]
num_seeds: 3
metric: max
train:
  steps: 512000  # 500 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: true
methods_train:
  ppo: {extrinsic: false}
