"""Random features (Burda et al. 2018, large-scale curiosity): forward error in fixed features."""

from __future__ import annotations

import torch

from noisy_agents.intrinsic.protocol import Transitions
from noisy_agents.rewards.baselines.feature_dynamics import FeatureDynamicsReward
from noisy_agents.rewards.registry import register


@register("rf")
class RandomFeatures(FeatureDynamicsReward):
    """Curiosity in the features of a random, never-trained ConvEncoder (``feat_learning=none``).

    Reward: squared error of the residual forward model's prediction of the next features, mean
    over features. Options:
    :class:`~noisy_agents.rewards.baselines.feature_dynamics.FeatureOptions` (the reference
    code's feature and hidden size 512, Adam 1e-4, 3 epochs; 4 minibatches of a 128 x 8 rollout
    give 256 rows, as PPO's minibatches here).
    """

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        return self._forward_error(batch, rows)


@register("rf-sound")
class RandomFeaturesSound(RandomFeatures):
    """RF whose forward model also hears the sound textures of the clip heard at ``s_t``."""

    uses_sound = True
