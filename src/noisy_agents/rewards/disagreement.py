"""Disagreement (Pathak et al. 2019): variance of an ensemble of forward models' predictions."""

from __future__ import annotations

import torch

from noisy_agents.errors import UserError
from noisy_agents.rewards.base import EnvSpec, Transitions
from noisy_agents.rewards.forward import WARMUP_STEPS, FeatureDynamicsReward, masked_mean
from noisy_agents.rewards.registry import register


@register("disagreement")
class Disagreement(FeatureDynamicsReward):
    """Self-supervised exploration via disagreement, with the Atari setting's random features.

    ``ensemble_size`` residual forward models predict the next random features; each trains on
    its own random subset of every minibatch (each row kept with probability
    ``bootstrap_keep``, as the reference's dropout on per-row losses). Reward: the variance of
    their predictions across the ensemble, mean over features; it does not shrink where the
    outcome is merely noisy, since all models learn the same mean there.
    """

    def __init__(
        self,
        spec: EnvSpec,
        device: torch.device,
        seed: int = 0,
        *,
        ensemble_size: int = 5,
        bootstrap_keep: float = 0.8,
        feature_dim: int = 512,
        hidden_dim: int = 512,
        learning_rate: float = 1e-4,
        epochs: int = 3,
        minibatches: int = 4,
        init_steps: int = WARMUP_STEPS,
    ) -> None:
        if ensemble_size < 2:
            raise UserError(f"ensemble_size must be at least 2 to disagree, got {ensemble_size}")
        if not 0.0 < bootstrap_keep <= 1.0:
            raise UserError(f"bootstrap_keep must be in (0, 1], got {bootstrap_keep}")
        self.bootstrap_keep = bootstrap_keep
        super().__init__(
            spec,
            device,
            seed,
            feature_dim=feature_dim,
            hidden_dim=hidden_dim,
            ensemble_size=ensemble_size,
            learning_rate=learning_rate,
            epochs=epochs,
            minibatches=minibatches,
            init_steps=init_steps,
        )

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        inputs, _, _ = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        return predictions.var(0, unbiased=False).mean(-1)

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        inputs, _, next_features = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        errors = self._errors(predictions, next_features)
        # Summed, not averaged, over the ensemble, as the reference: each model's gradient is
        # then that of its own loss.
        losses = [masked_mean(e, self.bootstrap_keep, self.generator) for e in errors]
        return {"forward_loss": torch.stack(losses).sum()}


@register("disagreement-sound")
class DisagreementSound(Disagreement):
    """Disagreement whose forward models also hear the textures of the clip heard at ``s_t``."""

    uses_sound = True
