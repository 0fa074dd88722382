"""The policy: Nature-CNN torso, a categorical actor and one value head per reward stream;
:class:`PolicyActor`, the policy as the :class:`~noisy_agents.intrinsic.actors.Actor` that
training, ``evaluate`` and ``sounds`` act through."""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Categorical

from noisy_agents.intrinsic.actors import ActorOutput
from noisy_agents.nn import PRECISIONS, autocast, conv_input, orthogonal_init_


class ActorCritic(nn.Module):
    """Mnih et al.'s CNN (3 conv + 512 linear) with a policy head and value heads by name.

    ``value_heads`` is e.g. ``("int",)`` for intrinsic-only training, ``("ext",)`` for plain PPO
    and ``("ext", "int")`` for the combined setting of RND.

    ``precision="bfloat16"`` runs the torso's convolutions and matrix products in bfloat16 under
    ``torch.autocast`` (several times faster on CPUs with AMX and on GPUs); the weights, their
    gradients, the optimiser, the heads and every loss stay float32.
    """

    def __init__(
        self,
        num_actions: int,
        value_heads: tuple[str, ...],
        in_channels: int = 4,
        precision: str = "float32",
    ) -> None:
        super().__init__()
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got '{precision}'")
        self.precision = precision
        self.torso = nn.Sequential(
            orthogonal_init_(nn.Conv2d(in_channels, 32, 8, stride=4)),
            nn.ReLU(),
            orthogonal_init_(nn.Conv2d(32, 64, 4, stride=2)),
            nn.ReLU(),
            orthogonal_init_(nn.Conv2d(64, 64, 3, stride=1)),
            nn.ReLU(),
            nn.Flatten(),
            orthogonal_init_(nn.Linear(64 * 7 * 7, 512)),
            nn.ReLU(),
        )
        self.actor = orthogonal_init_(nn.Linear(512, num_actions), gain=0.01)
        self.critics = nn.ModuleDict(
            {head: orthogonal_init_(nn.Linear(512, 1), gain=1.0) for head in value_heads}
        )

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """The torso's 512 features of images ``(N, C, 84, 84)``, in float32 (or the default
        float dtype) whatever the precision."""
        with autocast(images.device, self.precision):
            hidden = self.torso(conv_input(images))
        return hidden.float() if hidden.dtype == torch.bfloat16 else hidden

    def values(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Each value head's estimate, ``(N,)`` by head name."""
        hidden = self.features(images)
        return {head: critic(hidden).squeeze(-1) for head, critic in self.critics.items()}

    def act(
        self,
        images: torch.Tensor,
        actions: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Sample (or score the given) actions: ``actions, log_probs, entropy, values``.

        Samples are drawn from ``generator`` (torch's default one when None), so that training
        and playing a saved policy draw actions the same way.
        """
        hidden = self.features(images)
        distribution = Categorical(logits=self.actor(hidden))
        if actions is None:
            # What distribution.sample() draws, but it takes no generator.
            actions = torch.multinomial(distribution.probs, 1, True, generator=generator)[:, 0]
        values = {head: critic(hidden).squeeze(-1) for head, critic in self.critics.items()}
        return actions, distribution.log_prob(actions), distribution.entropy(), values


class PolicyActor:
    """Acts with ``policy``'s sampled actions (:meth:`ActorCritic.act`), drawn from
    ``generator`` (torch's default one when None, as training draws them), with their
    log-probabilities and values.

    Images reach a GPU ``device`` through pinned staging memory without blocking; the actions'
    copy back to the CPU (which the envs need) is the step's one synchronisation, after which
    the staging memory is free again.
    """

    def __init__(
        self,
        policy: ActorCritic,
        generator: torch.Generator | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        self.policy = policy
        self.generator = generator
        self.device = torch.device(device)
        self._staging: torch.Tensor | None = None

    def act(self, images: torch.Tensor) -> ActorOutput:
        """The policy's actions for ``images`` (on the CPU), its log-probabilities and values
        (on ``device``)."""
        with torch.inference_mode():
            actions, log_probs, _, values = self.policy.act(
                self._on_device(images), generator=self.generator
            )
        return ActorOutput(actions.cpu(), log_probs, values)

    def _on_device(self, images: torch.Tensor) -> torch.Tensor:
        if self.device.type == "cpu":
            return images
        if self._staging is None or self._staging.shape != images.shape:
            self._staging = torch.empty(images.shape, dtype=images.dtype, pin_memory=True)
        return self._staging.copy_(images).to(self.device, non_blocking=True)
