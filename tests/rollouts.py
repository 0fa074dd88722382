"""Helpers shared by the tests."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from noisy_agents.agent.trainer import Trainer
from noisy_agents.config import TrainConfig
from noisy_agents.resolution import create_run
from noisy_agents.rewards import IntrinsicReward
from noisy_agents.runs import RunDirectory

#: The smallest runs that still make real PPO updates: the end-to-end tests' sizes.
TINY = dict(
    num_envs=2,
    rollout_steps=32,
    update_epochs=1,
    num_minibatches=2,
    progress=False,
    torch_threads=1,
)
#: AEP at a tiny size: phase 2 from the second rollout, small networks.
TINY_AEP = {"collect_steps": 64, "encoder_dim": 32, "hidden_dim": 32}


def tiny_config(tmp_path: Path, **overrides) -> TrainConfig:
    """A tiny run of AEP (``overrides`` change it) on Frostbite, in ``tmp_path / "run"``."""
    method = overrides.get("method", "aep")
    values = {
        "env": "Frostbite",
        "method": method,
        "steps": 128,
        "reward_options": TINY_AEP if method == "aep" else {},
        "run_dir": str(tmp_path / "run"),
        **TINY,
        **overrides,
    }
    return TrainConfig(**values)


def train(config: TrainConfig) -> RunDirectory:
    """Train ``config`` in a new run directory, to its last step."""
    run = create_run(config.run_dir, config)
    Trainer(config, run).train()
    return run


# ------------------------------------------------------------------------ PPO pieces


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
