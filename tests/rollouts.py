"""Helpers shared by the tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from noisy_agents.rewards import IntrinsicReward


class StatelessReward(IntrinsicReward):
    """A test reward module's base: it learns nothing and saves nothing; subclasses define
    ``compute``."""

    def update(self, batch):
        return {}

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


class TinyHearingEnv(gym.Env):
    """A test env observing what ``envs.make``'s do (4 x 84 x 84 uint8 frames, a float clip):
    ``t`` counts the steps since reset; subclasses define ``_obs`` and ``step``."""

    metadata = {"sound_sample_rate": 8000}

    def __init__(self, sound_samples: int = 64, num_actions: int = 2) -> None:
        self.observation_space = spaces.Dict(
            image=spaces.Box(0, 255, (4, 84, 84), np.uint8),
            sound=spaces.Box(-1.0, 1.0, (sound_samples,), np.float32),
        )
        self.action_space = spaces.Discrete(num_actions)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}
