"""Per-episode counts of what an env reports each step, for the trainer's ``episodes.csv``.

An env names the ``info`` keys it wants counted in ``metadata["episode_counters"]`` (Billiard:
``("collisions",)``); :func:`noisy_agents.envs.make_single_env` wraps it in
:class:`EpisodeCounters`, and the trainer writes each episode's totals as columns of
``episodes.csv``. Nothing in the trainer knows what is counted.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from typing_extensions import override


class EpisodeCounters(gym.Wrapper):
    """Sum ``info[name]`` over each episode for every name in ``names``; every step's ``info``
    holds the running totals in ``info["episode_counters"]``, so the step that ends an episode
    (``final_info`` in a vector env) holds the episode's."""

    def __init__(self, env: gym.Env, names: Sequence[str]) -> None:
        super().__init__(env)
        self.names = tuple(names)
        self._totals = dict.fromkeys(self.names, 0)

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._totals = dict.fromkeys(self.names, 0)
        return obs, {**info, "episode_counters": dict(self._totals)}

    @override
    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        for name in self.names:
            self._totals[name] += info.get(name, 0)
        return obs, reward, terminated, truncated, {**info, "episode_counters": dict(self._totals)}
