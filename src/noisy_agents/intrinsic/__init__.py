"""The intrinsic side that every loop and every reward share, below both.

The protocol a reward implements (:mod:`~noisy_agents.intrinsic.protocol`: ``Transitions``,
``EnvSpec``, ``IntrinsicReward``) and its options; the recorder that turns env steps into
transitions; the actors that choose a step's actions; the random-action rollouts of a warm-up;
and the pipeline that runs a reward module inside any training loop. Nothing here names a
method: the methods live in :mod:`noisy_agents.rewards`, one layer up.
"""
