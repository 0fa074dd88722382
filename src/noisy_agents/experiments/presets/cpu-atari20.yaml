# The committed record (results/cpu-atari20): the paper's Figure 3 games (its supplement's
# Table 1, in its sound categories) at cpu-100k's protocol: 102,400 agent steps (100 PPO
# updates), 8 envs, intrinsic reward only, one torch thread per run, 3 seeds.
#   event-driven:  Amidar Carnival NameThisGame Frostbite FishingDerby MsPacman
#   action-driven: AirRaid Assault Jamesbond ChopperCommand StarGunner Tutankham WizardOfWor
#                  Gopher DemonAttack
#   background:    Asteroids Freeway TimePilot BattleZone CrazyClimber
# Every game makes sound under our ALE settings (1,000 random steps each: from 2% of steps
# with sound in Amidar to 100% in Assault and Freeway), so AEP runs on all 20.
# Frostbite, Amidar and Asteroids reuse cpu-100k's runs (the same configs). It is swept in two
# waves: aep, rnd and random first (--methods aep rnd random), then audio-visual.
version: 1
name: cpu-atari20
description: "Record: the paper's 20 Figure-3 games x AEP, RND, random, audio-visual x 3 seeds, 100K steps, 8 envs, intrinsic only"
envs: [Amidar, Carnival, NameThisGame, Frostbite, FishingDerby, MsPacman,
       AirRaid, Assault, Jamesbond, ChopperCommand, StarGunner, Tutankham, WizardOfWor, Gopher, DemonAttack,
       Asteroids, Freeway, TimePilot, BattleZone, CrazyClimber]
methods: [aep, rnd, random, audio-visual]
num_seeds: 3
metric: mean
reuse: [cpu-100k]
train:
  steps: 102400  # 100 updates of 8 envs x 128 steps
  num_envs: 8
  extrinsic: false
