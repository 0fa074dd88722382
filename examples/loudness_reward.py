"""A complete intrinsic reward of one's own, as docs/own-reward.md builds it: the error of
predicting how loud the next clip will be, from the image and the action.

    import loudness_reward   # registers "loudness"
    noisy-agents train --method loudness   (from a script that imports it first)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from noisy_agents.nn import ConvEncoder
from noisy_agents.rewards import (
    EnvSpec,
    IntrinsicReward,
    RewardOptions,
    Transitions,
    option,
    register,
)


@dataclass(frozen=True)
class LoudnessOptions(RewardOptions):
    """Each field: a default and a doc (``--help-options`` shows them)."""

    learning_rate: float = option(1e-3, "Adam step of the predictor")
    hidden_dim: int = option(64, "width of the encoder's features")

    def check(self) -> None:  # ranges, when the options are built
        self.positive("learning_rate", "hidden_dim")


@register("loudness")
class LoudnessPrediction(IntrinsicReward):
    """Reward: squared error of a network that predicts the level (dB) of the clip a step
    produces from ``s_t`` and ``a_t``; it learns on every rollout, so the reward fades where
    loudness has become predictable."""

    Options = LoudnessOptions
    uses_sound = True

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)  # checked, in self.options
        width = self.options.hidden_dim
        with torch.random.fork_rng(devices=[]):  # initialised from seed, global RNG untouched
            torch.manual_seed(seed)
            self.encoder = ConvEncoder(spec.observation_shape[0], width, channels=(8, 16, 16))
            self.head = nn.Linear(width + spec.num_actions, 1)
        self.networks = nn.ModuleDict({"encoder": self.encoder, "head": self.head}).to(device)
        self.optimizer = torch.optim.Adam(self.networks.parameters(), lr=self.options.learning_rate)

    def _errors(self, batch: Transitions) -> torch.Tensor:
        # Target: the level of the clip each step produced, in dB re a full-scale sine.
        level = 10 * torch.log10(2 * batch.sounds.square().mean(1) + 1e-6) / 60.0
        actions = F.one_hot(batch.actions, self.spec.num_actions).float().to(self.device)
        features = F.relu(self.encoder(batch.frames(self.device).all()))
        prediction = self.head(torch.cat([features, actions], 1)).squeeze(1)
        return (prediction - level.to(self.device)).square()

    def compute(self, batch: Transitions) -> torch.Tensor:
        with torch.no_grad():
            return self._errors(batch).cpu()

    def update(self, batch: Transitions) -> dict[str, float]:
        loss = self._errors(batch).mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return {"loudness_loss": loss.item()}

    def state_dict(self) -> dict[str, Any]:
        return {"networks": self.networks.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.networks.load_state_dict(state["networks"])
        self.optimizer.load_state_dict(state["optimizer"])
