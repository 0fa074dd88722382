"""The paper's ablation "predict sound features": regress the step's sound textures."""

from __future__ import annotations

import torch

from noisy_agents.rewards.aep import AuditoryEventPrediction
from noisy_agents.rewards.base import Transitions
from noisy_agents.rewards.registry import register


@register("sound-regression")
class SoundRegression(AuditoryEventPrediction):
    """AEP with a regression target: phase 2 predicts the sound features of the clip a step
    produces, not its event class.

    Everything else is AEP's, so the ablation changes only what is predicted: the same phase 1
    (novelty-driven collection, same budget), the same network over ``s_t`` and ``a_t`` (its
    last layer has one output per feature instead of one per class), the same learning rate,
    epochs and minibatches. Targets are the features in AEP's family-weighted space, frozen at
    the end of phase 1, where K-means would define the classes: per-dimension scaling would let
    189 nearly random envelope correlations dominate the error and turn the reward into noise.
    Reward: the squared distance between prediction and target in that space. ``max_events`` is
    not used.
    """

    loss_name = "regression_loss"

    def _define_targets(self, collected: torch.Tensor) -> None:
        """Nothing to define: the targets are the features themselves."""

    def _num_outputs(self) -> int:
        return self.sound_features.dim

    def _targets(self, features: torch.Tensor) -> torch.Tensor:
        return self._standardise(features)

    def _errors(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return (outputs - targets).square().sum(1)

    def _rollout_metrics(
        self, batch: Transitions, outputs: torch.Tensor, targets: torch.Tensor
    ) -> dict[str, float]:
        return {}
