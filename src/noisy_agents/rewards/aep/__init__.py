"""Auditory Event Prediction, the paper's method, and its ablations.

Phase 1 (:mod:`~noisy_agents.rewards.aep.clusters`) explores for novel sounds with online
clustering; K-means then fixes the auditory event classes, and phase 2's targets
(:mod:`~noisy_agents.rewards.aep.targets`, :mod:`~noisy_agents.rewards.aep.regression`) are
what a network predicts from image and action; :mod:`~noisy_agents.rewards.aep.sources` counts
what made each class's sounds. :mod:`~noisy_agents.rewards.aep.method` registers the methods.
"""
