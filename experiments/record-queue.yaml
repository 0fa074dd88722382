# What `python experiments/record.py` trains, in order, and with which code. Each step is a
# `noisy-agents sweep` into results/<sweep>; a step may name a later `commit:` of its own (a
# sweep that needs code the record's commit lacks), never an earlier one for a sweep begun.
commit: f6b8f0d            # aep-random-collection budget-matched; reuse and --methods in sweeps
worktree: ../record-wt-{commit}
venv: ../venv-rec-{commit}
logs: ../record-logs
max_parallel: 2            # two runs at a time on the 2-core machines
cpus_per_run: 1            # and one torch thread each
steps:
  # The ablations first: 12 runs (about an hour) close the statistics issue's record, before
  # wave 1's remaining ~90 runs; wave 1's runs begun resume from their checkpoints.
  - sweep: cpu-ablations   # sound-regression, sound-novelty, aep-random-collection to 5 seeds
  - sweep: cpu-atari20     # wave 1 of the 20 games (Frostbite, Amidar, Asteroids: cpu-100k's)
    methods: [aep, rnd, random]
  - sweep: cpu-atari20     # wave 2: See, Hear, Explore's audio-visual
    methods: [audio-visual]
  - sweep: cpu-hard-pilot  # section 4.2's pilot (#41): the round runs it after the waves
    commit: 7e14d30        # the preset is newer than the record's commit
  - sweep: paper-billiard  # section 4.3 at the paper's 200K steps, with what AEP's classes hear (#41)
    commit: 48b645e        # contact kinds per event class; the 5-seed, 4-arm preset
