"""Random network distillation (Burda et al. 2018b): error of predicting a fixed random network."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import option
from noisy_agents.intrinsic.protocol import EnvSpec, Transitions
from noisy_agents.nn import ConvEncoder, RunningMeanStd, TFLeakyReLU, orthogonal_init_
from noisy_agents.rewards.baselines.prediction import (
    CLIP,
    REWARD_CHUNK,
    PredictionOptions,
    PredictionReward,
    kept_rows,
    mean_or_zero,
)
from noisy_agents.rewards.registry import register


class RNDNetwork(nn.Module):
    """RND's target (``hidden_layers=0``) or predictor (``hidden_layers=2``) network.

    Three leaky-ReLU convs over one normalised frame, a linear layer to ``width``, then
    ``hidden_layers`` ReLU + linear layers (the last to ``out_dim``). Sound features, when given,
    enter the first linear layer next to the conv output: a linear map of the concatenation,
    written as a sum.
    """

    def __init__(self, out_dim: int, hidden_dim: int, hidden_layers: int, sound_dim: int) -> None:
        super().__init__()
        width = hidden_dim if hidden_layers else out_dim
        self.image = ConvEncoder(1, width, activation=TFLeakyReLU)
        self.sound = nn.Linear(sound_dim, width, bias=False) if sound_dim else None
        layers: list[nn.Module] = []
        for i in range(hidden_layers):
            layers += [
                nn.ReLU(),
                nn.Linear(hidden_dim, out_dim if i == hidden_layers - 1 else hidden_dim),
            ]
        self.head = nn.Sequential(*layers)

    @override
    def forward(self, frames: torch.Tensor, sound: torch.Tensor | None = None) -> torch.Tensor:
        h = self.image(frames)
        if self.sound is not None:
            h = h + self.sound(sound)
        return self.head(h)


@dataclass(frozen=True)
class RNDOptions(PredictionOptions):
    """RND's reference defaults (Adam 1e-4, 4 epochs x 4 minibatches, 512-wide networks)."""

    epochs: int = option(4, "passes over each rollout")
    feature_dim: int = option(512, "target and predictor outputs")
    hidden_dim: int = option(512, "predictor's hidden width")
    predictor_proportion: float = option(1.0, "fraction of each rollout the predictor trains on")

    @override
    def check(self) -> None:
        super().check()
        self.within("predictor_proportion", 0.0, 1.0)
        if self.feature_dim < 1 or self.hidden_dim < 1:
            raise UserError(
                f"feature_dim and hidden_dim must be positive, got {self.feature_dim}, "
                f"{self.hidden_dim}"
            )


@register("rnd")
class RND(PredictionReward):
    """Random network distillation on the last frame of ``s_{t+1}``.

    The frame is normalised by running per-pixel mean and std (fitted on the random warm-up
    rollouts, then on every rollout before training, as the reference) and clipped to [-5, 5].
    Reward: squared error of the predictor against the fixed target, mean over ``feature_dim``
    outputs. Each update trains the predictor on a random ``predictor_proportion`` of the rows.
    RND kept 0.25 of 128 envs' experience, as much as 32 envs give; with our 8 envs the same
    amount would be 4 times a rollout, hence all of it (1.0). Defaults otherwise follow the
    reference code: Adam 1e-4, 4 epochs x 4 minibatches.
    """

    Options: ClassVar[type[RNDOptions]] = RNDOptions

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        feature_dim, hidden_dim = self.options.feature_dim, self.options.hidden_dim
        self.statistics["frames"] = RunningMeanStd((1, *spec.observation_shape[1:]), device)
        with self.seeded():
            target = RNDNetwork(feature_dim, hidden_dim, 0, self.sound_dim)
            predictor = RNDNetwork(feature_dim, hidden_dim, 2, self.sound_dim)
            networks = {
                "target": orthogonal_init_(target),
                "predictor": orthogonal_init_(predictor),
            }
        self._setup(networks, fixed=("target",))
        #: During an update: the batch, its standardised frames and the target's outputs.
        self._training: tuple[Transitions, torch.Tensor, torch.Tensor] | None = None

    def _fit_statistics(self, batch: Transitions, warmup: bool) -> None:
        super()._fit_statistics(batch, warmup)
        self.statistics["frames"].update(batch.next_observations[:, -1:])

    def _inputs(self, batch: Transitions, rows: torch.Tensor) -> tuple[torch.Tensor, ...]:
        frames = self._to_device(batch.next_observations, rows)[:, -1:]
        frames = self.statistics["frames"].standardise(frames).clamp(-CLIP, CLIP)
        return frames, self._sound(batch, rows) if self.uses_sound else None

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        frames, sound = self._inputs(batch, rows)
        target = self.networks["target"](frames, sound).float()
        return (self.networks["predictor"](frames, sound).float() - target).square().mean(1)

    @override
    def update(self, batch: Transitions) -> dict[str, float]:
        try:
            return super().update(batch)
        finally:
            self._training = None

    def _training_inputs(self, batch: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        """The batch's standardised frames and target outputs, computed once per update: the
        statistics and the target are frozen while the predictor trains (every epoch would
        otherwise run the target on every row again)."""
        if self._training is None or self._training[0] is not batch:
            parts = []
            with torch.no_grad():
                for rows in torch.arange(len(batch)).split(REWARD_CHUNK):
                    frames, sound = self._inputs(batch, rows)
                    parts.append((frames, self.networks["target"](frames, sound)))
            frames, targets = (torch.cat(column) for column in zip(*parts, strict=True))
            self._training = (batch, frames, targets)
        return self._training[1], self._training[2]

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        frames, targets = self._training_inputs(batch)
        rows = kept_rows(rows, self.options.predictor_proportion, self.generator)
        on_device = rows.to(frames.device)
        sound = self._sound(batch, rows) if self.uses_sound else None
        prediction = self.networks["predictor"](frames.index_select(0, on_device), sound)
        errors = (prediction.float() - targets.index_select(0, on_device).float()).square().mean(1)
        return {"predictor_loss": mean_or_zero(errors)}


@register("rnd-sound")
class RNDSound(RND):
    """RND whose target and predictor also take the sound textures of ``s_{t+1}``'s clip."""

    uses_sound = True
