"""The prediction-error curiosity methods AEP is compared with.

ICM, Random Features, Disagreement and audio-visual curiosity (See, Hear, Explore) predict
features of the next observation (:mod:`~noisy_agents.rewards.baselines.feature_dynamics`);
RND predicts a fixed random network. All train through
:class:`~noisy_agents.rewards.baselines.prediction.PredictionReward`, and each has a ``-sound``
variant that is also fed the step's sound.
"""
