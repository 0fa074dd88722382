"""ICM (Pathak et al. 2017) as large-scale curiosity runs it: features from inverse dynamics."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from noisy_agents.intrinsic.protocol import Transitions
from noisy_agents.nn import glorot_init_
from noisy_agents.rewards.baselines.feature_dynamics import FeatureDynamicsReward
from noisy_agents.rewards.registry import register


@register("icm")
class ICM(FeatureDynamicsReward):
    """Intrinsic curiosity: forward error in features trained to predict the action taken.

    The encoder's features of ``s_t`` and ``s_{t+1}`` go to an MLP (``[f_t, f_t+1] -> hidden ->
    actions``) trained with cross-entropy on ``a_t``; the forward model sees those features with
    their gradient stopped, so only the inverse loss shapes them (large-scale curiosity's
    ``feat_learning=idf``). Reward: squared forward error, mean over features. Options:
    :class:`~noisy_agents.rewards.baselines.feature_dynamics.FeatureOptions` (large-scale
    curiosity's defaults).
    """

    learns_features = True
    # Minibatches of whole envs, as large-scale curiosity: a trained encoder then encodes each
    # frame once for s_t and s_{t+1} (rows of other envs would need a second pass).
    env_minibatches = True

    def _feature_learners(self, feature_dim: int, hidden_dim: int) -> dict[str, nn.Module]:
        inverse = nn.Sequential(
            nn.Linear(2 * feature_dim, hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, self.spec.num_actions),
        )
        return {"inverse": glorot_init_(inverse)}

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        # Curiosity is the forward model's surprise; the inverse model only shapes the features.
        return self._forward_error(batch, rows)

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        inputs, features, next_features = self._encode(batch, rows)
        actions = self._to_device(batch.actions, rows)
        forward = self._errors(self._predictions(inputs, actions), next_features)[0]
        logits = self.networks["inverse"](torch.cat([features, next_features], 1))
        return {"forward_loss": forward.mean(), "inverse_loss": F.cross_entropy(logits, actions)}


@register("icm-sound")
class ICMSound(ICM):
    """ICM whose forward model also hears the sound textures of the clip heard at ``s_t``."""

    uses_sound = True
