"""Disagreement (Pathak et al. 2019): variance of an ensemble of forward models' predictions."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import option
from noisy_agents.intrinsic.protocol import Transitions
from noisy_agents.rewards.baselines.feature_dynamics import FeatureDynamicsReward, FeatureOptions
from noisy_agents.rewards.baselines.prediction import kept
from noisy_agents.rewards.registry import register

#: The forward models' batched minibatches have a multiple of this many rows.
ROW_MULTIPLE = 32


@dataclass(frozen=True)
class DisagreementOptions(FeatureOptions):
    """The reference's ensemble of 5, each model on 80% of every minibatch."""

    ensemble_size: int = option(5, "forward models")
    bootstrap_keep: float = option(0.8, "probability that a model trains on a row")

    @override
    def check(self) -> None:
        super().check()
        if self.ensemble_size < 2:
            raise UserError(
                f"ensemble_size must be at least 2 to disagree, got {self.ensemble_size}"
            )
        self.within("bootstrap_keep", 0.0, 1.0)


@register("disagreement")
class Disagreement(FeatureDynamicsReward):
    """Self-supervised exploration via disagreement, with the Atari setting's random features.

    ``ensemble_size`` residual forward models predict the next random features; each trains on
    its own random subset of every minibatch (each row kept with probability
    ``bootstrap_keep``, as the reference's dropout on per-row losses). Reward: the variance of
    their predictions across the ensemble, mean over features; it does not shrink where the
    outcome is merely noisy, since all models learn the same mean there.
    """

    Options: ClassVar[type[DisagreementOptions]] = DisagreementOptions

    @property
    def ensemble_size(self) -> int:
        """Number of forward models in the ensemble."""
        return self.options.ensemble_size

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        inputs, _, _ = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows)).float()
        # The ensemble's (population) variance, mean over features, written out: torch's var
        # over the leading dim of (5, 512, 512) runs a strided Welford pass 40x slower.
        deviations = predictions - predictions.mean(0)
        return deviations.square().mean(0).mean(-1)

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        inputs, _, next_features = self._encode(batch, rows)
        actions = self._to_device(batch.actions, rows)
        order, trained = self._bootstrap_rows(len(rows))
        index = order.flatten().to(inputs.device)

        def per_model(tensor: torch.Tensor) -> torch.Tensor:
            return tensor.index_select(0, index).view(*order.shape, *tensor.shape[1:])

        predictions = self._predictions(per_model(inputs), per_model(actions))
        errors = self._errors(predictions, per_model(next_features))
        trained = trained.to(errors)
        losses = (errors * trained).sum(1) / trained.sum(1).clamp(min=1.0)
        # Summed, not averaged, over the ensemble, as the reference: each model's gradient is
        # then that of its own loss.
        return {"forward_loss": losses.sum()}

    def _bootstrap_rows(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Each model's rows of an ``n``-row minibatch, ``(ensemble_size, m)``, and whether it
        trains on each (bool, same shape).

        A model trains on a Bernoulli(``bootstrap_keep``) subset of the rows. For one batched
        product every model computes ``m`` rows, the largest subset's size rounded up to a
        multiple of :data:`ROW_MULTIPLE` (at most ``n``): its own kept rows, then dropped ones,
        masked out of its loss. The same gradients as computing each model's subset alone;
        few shapes recur (one oneDNN primitive each); about a tenth more rows than the subsets.
        """
        kept_by_model = kept((self.ensemble_size, n), self.options.bootstrap_keep, self.generator)
        largest = int(kept_by_model.sum(1).max())
        m = min(n, math.ceil(largest / ROW_MULTIPLE) * ROW_MULTIPLE)
        order = torch.argsort(~kept_by_model, dim=1, stable=True)[:, :m]
        return order, kept_by_model.gather(1, order)


@register("disagreement-sound")
class DisagreementSound(Disagreement):
    """Disagreement whose forward models also hear the textures of the clip heard at ``s_t``."""

    uses_sound = True
