"""Collecting a rollout: an actor steps the envs ``T`` times.

The actor is the trainer's: the policy as a :class:`~noisy_agents.agent.networks.PolicyActor`,
or a :class:`~noisy_agents.intrinsic.actors.UniformActor` for a rollout acted at random. Steps
are recorded by the same
:class:`~noisy_agents.intrinsic.recorder.TransitionRecorder` that every loop feeding a reward
module uses, into the trainer's preallocated :class:`Rollout`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.rollout import Rollout
from noisy_agents.intrinsic.actors import Actor
from noisy_agents.intrinsic.recorder import TransitionRecorder


class RolloutCollector:
    """Steps ``envs`` (observing ``image`` and ``sound``, autoreset SAME_STEP) and fills
    rollouts; remembers where the envs stand between rollouts.

    Args:
        envs: the vector env.
        policy: whose extrinsic value bootstraps a time-limit end, whoever acted.
        device: the policy's device.
        extrinsic_gamma: the extrinsic stream's discount (``None``: no extrinsic stream, and
            no bootstraps).
    """

    def __init__(
        self,
        envs: VectorEnv,
        policy: ActorCritic,
        device: torch.device,
        extrinsic_gamma: float | None,
    ) -> None:
        self.envs = envs
        self.policy = policy
        self.device = device
        self.extrinsic_gamma = extrinsic_gamma
        self.recorder = TransitionRecorder.for_env(envs)

    @property
    def observation(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The images and sounds the envs stand at, one row per env."""
        observation = self.recorder.observation
        return torch.from_numpy(observation["image"]), torch.from_numpy(observation["sound"])

    def start(self, observation: dict[str, np.ndarray]) -> None:
        """The envs stand at ``observation`` (after a reset or a replay)."""
        self.recorder.start(observation)

    def collect(self, rollout: Rollout, actor: Actor) -> list[dict[str, Any]]:
        """Fill ``rollout`` with ``T`` steps of every env, acting with ``actor`` (its
        log-probabilities and values are kept where it gives them); returns the episodes that
        ended, in order, each as its step ``t``, ``env_index``, ``extrinsic_return``,
        ``length`` and the env's own counters."""
        episodes: list[dict[str, Any]] = []
        for t in range(len(rollout.actions)):
            image, sound = self.observation
            rollout.observations[t] = image
            rollout.observation_sounds[t] = sound
            acted = actor.act(image)
            if acted.log_probs is not None:
                rollout.log_probs[t] = acted.log_probs
                for head, head_values in rollout.values.items():
                    head_values[t] = acted.values[head]
            action = acted.actions
            rollout.actions[t] = action
            obs, reward, terminated, truncated, info = self.envs.step(action.numpy())
            step = self.recorder.record(action.numpy(), obs, terminated, truncated, info)
            ended = np.logical_or(terminated, truncated)
            rollout.next_observations[t] = step.next_observations
            rollout.sounds[t] = step.sounds
            if step.sound_sources is not None:
                rollout.sound_sources[t] = step.sound_sources
            rollout.extrinsic_rewards[t] = torch.from_numpy(np.asarray(reward, dtype=np.float32))
            rollout.dones[t] = torch.from_numpy(ended)
            rollout.bootstraps[t] = 0.0
            for env_index in np.flatnonzero(ended):
                episodes.append(self._episode(t, env_index, info))
                if truncated[env_index] and not terminated[env_index]:
                    rollout.bootstraps[t, env_index] = self._bootstrap(
                        step.next_observations[env_index]
                    )
        return episodes

    def _episode(self, t: int, env_index: int, info: dict[str, Any]) -> dict[str, Any]:
        final_info = info["final_info"]
        episode: dict[str, Any] = {
            "t": t,
            "env_index": int(env_index),
            "extrinsic_return": float(final_info["episode"]["r"][env_index]),
            "length": int(final_info["episode"]["l"][env_index]),
        }
        # An env's own per-episode counts (Billiard's collisions), from EpisodeCounters.
        counters = final_info.get("episode_counters", {})
        for name, values in counters.items():
            if not name.startswith("_") and counters[f"_{name}"][env_index]:
                episode[name] = values[env_index].item()
        return episode

    def _bootstrap(self, final_image: torch.Tensor) -> float:
        """A time limit is not a real end: ``gamma_ext * V_ext(final observation)``. A game
        that ended on the time limit's last step did end (terminated): nothing follows it."""
        if self.extrinsic_gamma is None:
            return 0.0
        with torch.no_grad():
            value = self.policy.values(final_image[None].to(self.device))["ext"].item()
        return self.extrinsic_gamma * value
