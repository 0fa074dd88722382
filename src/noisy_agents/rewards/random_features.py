"""Random features (Burda et al. 2018, large-scale curiosity): forward error in fixed features."""

from __future__ import annotations

import torch

from noisy_agents.rewards.base import EnvSpec
from noisy_agents.rewards.forward import WARMUP_STEPS, FeatureDynamicsReward
from noisy_agents.rewards.registry import register


@register("rf")
class RandomFeatures(FeatureDynamicsReward):
    """Curiosity in the features of a random, never-trained ConvEncoder (``feat_learning=none``).

    Reward: squared error of the residual forward model's prediction of the next features, mean
    over features. Options follow the reference code (feature and hidden size 512, Adam 1e-4,
    3 epochs); 4 minibatches of a 128 x 8 rollout give 256 rows, as PPO's minibatches here.
    """

    def __init__(
        self,
        spec: EnvSpec,
        device: torch.device,
        seed: int = 0,
        *,
        feature_dim: int = 512,
        hidden_dim: int = 512,
        learning_rate: float = 1e-4,
        epochs: int = 3,
        minibatches: int = 4,
        init_steps: int = WARMUP_STEPS,
    ) -> None:
        super().__init__(
            spec,
            device,
            seed,
            feature_dim=feature_dim,
            hidden_dim=hidden_dim,
            ensemble_size=1,
            learning_rate=learning_rate,
            epochs=epochs,
            minibatches=minibatches,
            init_steps=init_steps,
        )


@register("rf-sound")
class RandomFeaturesSound(RandomFeatures):
    """RF whose forward model also hears the sound textures of the clip heard at ``s_t``."""

    uses_sound = True
