"""The paper's ablation "predict sound features": phase 2 regresses the step's sound features."""

from __future__ import annotations

import torch
from typing_extensions import override

from noisy_agents.rewards.aep.targets import Target


class SoundFeatureTarget(Target):
    """The ``sound-regression`` target: the sound features of the clip a step produces, not its
    event class.

    Everything else is AEP's phase 2, so the ablation changes only what is predicted: the same
    network over ``s_t`` and ``a_t`` (its last layer has one output per feature instead of one
    per class), the same learning rate, epochs and minibatches. Targets are the features in
    AEP's family-weighted space, frozen at the end of phase 1, where K-means would define the
    classes: per-dimension scaling would let 189 nearly random envelope correlations dominate
    the error and turn the reward into noise. Error: the squared distance between prediction
    and target in that space.
    """

    loss_name = "regression_loss"

    @override
    def _num_outputs(self) -> int:
        return len(self.event_mean)

    @override
    def _targets(self, features: torch.Tensor) -> torch.Tensor:
        return features

    @override
    def _errors(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return (outputs - targets).square().sum(1)
