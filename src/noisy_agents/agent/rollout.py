"""Rollout storage: CleanRL's per-step tensors, kept together."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from noisy_agents.intrinsic.protocol import Transitions


@dataclass
class Rollout:
    """``steps x num_envs`` transitions, time-major, on the CPU, except the policy's log-probs
    and values, which stay on its device (no per-step copy back).

    ``dones[t]`` marks an episode that ended at step ``t``; there ``next_observations[t]`` and
    ``sounds[t]`` hold that episode's true last observation, and ``observation_sounds[t + 1]`` the
    next episode's first (silence) (autoreset SAME_STEP puts the next
    episode's first one in the step's return). ``bootstraps[t]`` is ``gamma_ext * V(final obs)``
    where a time limit, not the game, ended the episode. ``sound_sources[t]`` counts what made
    step ``t``'s sound, where the env says (no columns where it does not).
    """

    observations: torch.Tensor
    next_observations: torch.Tensor
    sounds: torch.Tensor
    observation_sounds: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    extrinsic_rewards: torch.Tensor
    bootstraps: torch.Tensor
    dones: torch.Tensor
    sound_sources: torch.Tensor
    values: dict[str, torch.Tensor]

    @classmethod
    def empty(
        cls,
        steps: int,
        num_envs: int,
        observation_shape: tuple[int, ...],
        sound_samples: int,
        value_heads: tuple[str, ...],
        device: torch.device | None = None,
        sound_sources: int = 0,
    ) -> Rollout:
        """Zeroed tensors for ``steps`` x ``num_envs`` transitions of this observation shape;
        ``device``: the policy's, for the log-probs and values; ``sound_sources``: how many
        counts of what made a step's sound the env gives."""
        shape = (steps, num_envs)
        return cls(
            observations=torch.zeros((*shape, *observation_shape), dtype=torch.uint8),
            next_observations=torch.zeros((*shape, *observation_shape), dtype=torch.uint8),
            sounds=torch.zeros((*shape, sound_samples)),
            observation_sounds=torch.zeros((*shape, sound_samples)),
            actions=torch.zeros(shape, dtype=torch.long),
            log_probs=torch.zeros(shape, device=device),
            extrinsic_rewards=torch.zeros(shape),
            bootstraps=torch.zeros(shape),
            dones=torch.zeros(shape, dtype=torch.bool),
            sound_sources=torch.zeros((*shape, sound_sources), dtype=torch.int16),
            values={head: torch.zeros(shape, device=device) for head in value_heads},
        )

    @classmethod
    def bytes_per_transition(
        cls,
        observation_shape: tuple[int, ...],
        sound_samples: int,
        value_heads: tuple[str, ...],
        sound_sources: int = 0,
    ) -> int:
        """The memory one transition takes in a rollout of this layout."""
        one = cls.empty(
            1, 1, observation_shape, sound_samples, value_heads, sound_sources=sound_sources
        )
        tensors = [getattr(one, f.name) for f in fields(one) if f.name != "values"]
        return sum(t.nbytes for t in [*tensors, *one.values.values()])

    def transitions(self) -> Transitions:
        """The rollout flattened time-major, as reward modules take it."""
        steps, num_envs = self.actions.shape
        image_shape = self.observations.shape[2:]
        return Transitions(
            observations=self.observations.reshape(steps * num_envs, *image_shape),
            actions=self.actions.reshape(-1),
            next_observations=self.next_observations.reshape(steps * num_envs, *image_shape),
            sounds=self.sounds.reshape(steps * num_envs, -1),
            num_envs=num_envs,
            observation_sounds=self.observation_sounds.reshape(steps * num_envs, -1),
            sound_sources=self.sound_sources.reshape(steps * num_envs, -1)
            if self.sound_sources.shape[-1]
            else None,
        )
