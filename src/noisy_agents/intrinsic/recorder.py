"""Turning a vector env's steps into :class:`~noisy_agents.intrinsic.protocol.Transitions`.

Every loop that feeds a reward module (our trainer, the SB3 adapter, the vector wrapper, random
rollouts, ``noisy-agents sounds``) records its steps through :class:`TransitionRecorder`, so
they agree on the two details that are easy to get wrong with autoreset SAME_STEP:

- at an episode's end the step returns the *next* episode's first observation; the transition
  holds the true final one, from ``info["final_obs"]``;
- the sound an observation arrived with is the one the env returned with it: a step's clip, or
  whatever the env's reset gives (silence for every env of ours: no step produced it);
- what made a step's sound (the env's :func:`~noisy_agents.intrinsic.protocol.sound_sources`) is in
  the step's ``info``, or in ``info["final_info"]`` where the step ended an episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.intrinsic.protocol import Transitions, sound_sources


class TransitionRecorder:
    """Remembers the observation a vector env (observing ``image`` and ``sound``, autoreset
    SAME_STEP) stands at, and turns each step from it into a :class:`Transitions` of one row
    per env.

    Call :meth:`start` with a reset's observation, then :meth:`record` with every step's
    action and return values.

    Args:
        sound_sources: the ``info`` counts to record as ``Transitions.sound_sources``
            (:meth:`for_env` takes the env's own); none by default.
    """

    def __init__(self, sound_sources: Sequence[str] = ()) -> None:
        self.sound_sources = tuple(sound_sources)
        self._image: np.ndarray | None = None
        self._sound: np.ndarray | None = None

    @classmethod
    def for_env(cls, envs: VectorEnv) -> TransitionRecorder:
        """A recorder of ``envs``'s steps, with what the env says made their sounds."""
        return cls(sound_sources(envs))

    @property
    def observation(self) -> dict[str, np.ndarray]:
        """The observation the envs stand at (``image`` and ``sound``, one row per env)."""
        if self._image is None or self._sound is None:
            raise RuntimeError("call start() with the envs' reset observation first")
        return {"image": self._image, "sound": self._sound}

    def start(self, observation: dict[str, np.ndarray]) -> None:
        """The envs stand at ``observation`` (a reset's, or a replayed one)."""
        self._image, self._sound = observation["image"], observation["sound"]

    def record(
        self,
        actions: np.ndarray,
        observation: dict[str, np.ndarray],
        terminated: np.ndarray,
        truncated: np.ndarray,
        info: dict[str, Any],
    ) -> Transitions:
        """The step the envs just took with ``actions`` (its return values after them), one
        row per env; then the envs stand at ``observation``."""
        start = self.observation
        next_images, sounds = observation["image"], observation["sound"]
        ended = np.flatnonzero(np.logical_or(terminated, truncated))
        if len(ended):
            next_images, sounds = next_images.copy(), sounds.copy()
            for env_index in ended:
                final = info["final_obs"][env_index]
                next_images[env_index] = final["image"]
                sounds[env_index] = final["sound"]
        self.start(observation)
        return Transitions(
            observations=torch.from_numpy(start["image"]),
            actions=torch.as_tensor(np.asarray(actions), dtype=torch.long),
            next_observations=torch.from_numpy(next_images),
            sounds=torch.from_numpy(sounds),
            num_envs=len(next_images),
            observation_sounds=torch.from_numpy(start["sound"]),
            sound_sources=self._sources(info, ended) if self.sound_sources else None,
        )

    def _sources(self, info: dict[str, Any], ended: np.ndarray) -> torch.Tensor:
        """int16 ``(num_envs, len(sound_sources))``: each env's counts of this step; an ended
        episode's from its final info (``info`` holds the next episode's reset there)."""
        counts = np.stack([np.asarray(info[name]) for name in self.sound_sources], axis=1)
        for env_index in ended:
            final = info["final_info"]
            counts[env_index] = [final[name][env_index] for name in self.sound_sources]
        return torch.from_numpy(counts.astype(np.int16))


def concatenate(steps: list[Transitions]) -> Transitions:
    """Steps recorded one after another, as one time-major batch."""
    return Transitions(
        observations=torch.cat([step.observations for step in steps]),
        actions=torch.cat([step.actions for step in steps]),
        next_observations=torch.cat([step.next_observations for step in steps]),
        sounds=torch.cat([step.sounds for step in steps]),
        num_envs=steps[0].num_envs,
        observation_sounds=torch.cat([step.observation_sounds for step in steps]),
        sound_sources=None
        if any(step.sound_sources is None for step in steps)
        else torch.cat([step.sound_sources for step in steps]),
    )
