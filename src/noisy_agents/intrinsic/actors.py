"""Who chooses the actions: the one interface of every loop that steps envs.

Training's collection, the warm-up's random-action rollouts, ``evaluate``/``record`` and the
``sounds`` analysis all act through an :class:`Actor`: a :class:`UniformActor` here (the
warm-up, the random-policy reference), or the trained policy's
:class:`~noisy_agents.agent.networks.PolicyActor` beside the policy in ``agent/`` (which this
layer does not import).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch


@dataclass(frozen=True)
class ActorOutput:
    """What an actor chose for one step of every env.

    ``log_probs`` and ``values`` are a policy's, what a PPO update needs of the step; an actor
    without a policy gives ``None`` and no values.
    """

    actions: torch.Tensor  #: int64 ``(num_envs,)``, on the CPU
    log_probs: torch.Tensor | None = None  #: float ``(num_envs,)``: each action's log-probability
    values: dict[str, torch.Tensor] = field(default_factory=dict)  #: ``(num_envs,)`` by value head


class Actor(Protocol):
    """Chooses one action per env from the images the envs stand at."""

    def act(self, images: torch.Tensor) -> ActorOutput:
        """The actions for ``images``, uint8 ``(num_envs, 4, 84, 84)`` on the CPU."""
        ...


class UniformActor:
    """Uniformly random actions: ``rng.integers(0, num_actions, num_envs)`` per step, one draw
    of ``rng`` (the caller's, checkpointed with its run) per step."""

    def __init__(self, num_actions: int, rng: np.random.Generator) -> None:
        self.num_actions = num_actions
        self.rng = rng

    def act(self, images: torch.Tensor) -> ActorOutput:
        """Uniform actions, one per row of ``images`` (which it does not look at)."""
        return ActorOutput(torch.from_numpy(self.rng.integers(0, self.num_actions, len(images))))
