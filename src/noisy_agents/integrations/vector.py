"""A Gymnasium vector wrapper that adds a registry method's intrinsic reward to every step."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv, VectorWrapper
from typing_extensions import override

from noisy_agents.agent.normalization import IntrinsicRewardNormalizer
from noisy_agents.rewards import EnvSpec, Transitions, make_reward
from noisy_agents.rewards.random_rollouts import warm_up


class IntrinsicRewardVectorWrapper(VectorWrapper):
    """Each step's intrinsic reward, for loops that act step by step (DQN-style, or an agent of
    one's own) on a vector env that hears (:func:`noisy_agents.envs.make`'s observations,
    autoreset SAME_STEP).

    Every step the module scores the step's transitions (``compute``); every ``learn_every``
    steps it trains on the transitions since its last update (``update``). Rewards are
    normalised as our trainer does (running std of the per-env discounted intrinsic return;
    statistics restart when the module's reward changes kind, as AEP's phase switch), then
    ``info["intrinsic_reward"]`` holds them, and the returned reward is ``int_coef`` times them
    (``intrinsic_only``) or the extrinsic reward plus that. ``info["intrinsic_metrics"]`` holds
    the module's losses on the steps it learned. The first :meth:`reset` runs the random-action
    rollouts the module asks for (a baseline's warm-up:
    :func:`~noisy_agents.rewards.random_rollouts.warm_up`, ``learn_every`` steps each) before
    the caller's first step, as our trainer does.
    """

    def __init__(
        self,
        env: VectorEnv,
        method: str = "aep",
        learn_every: int = 128,
        int_coef: float = 1.0,
        intrinsic_only: bool = True,
        gamma: float = 0.99,
        seed: int = 0,
        device: str = "cpu",
        reward_options: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(env)
        if learn_every < 1:
            raise ValueError(f"learn_every must be a positive integer, got {learn_every}")
        spec = EnvSpec.of(env)
        self.module = make_reward(
            method, spec, torch.device(device), seed, **dict(reward_options or {})
        )
        self.learn_every = learn_every
        self.int_coef = int_coef
        self.intrinsic_only = intrinsic_only
        self.gamma = gamma
        self.seed = seed
        self.normalizer = IntrinsicRewardNormalizer(env.num_envs, gamma)
        self._stage = self.module.reward_stage
        self._pending: list[Transitions] = []
        self._last_obs: dict[str, np.ndarray] | None = None

    @override
    def reset(self, **kwargs: Any):
        warm_up(self.module, self.env, self.learn_every, np.random.default_rng(self.seed))
        obs, info = self.env.reset(**kwargs)
        self._last_obs = {"image": obs["image"], "sound": np.zeros_like(obs["sound"])}
        return obs, info

    @override
    def step(self, actions):
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(actions)
        ended = np.logical_or(terminated, truncated)
        next_images, sounds = obs["image"].copy(), obs["sound"].copy()
        for e in np.flatnonzero(ended):
            next_images[e] = info["final_obs"][e]["image"]
            sounds[e] = info["final_obs"][e]["sound"]
        step = Transitions(
            observations=torch.from_numpy(self._last_obs["image"]),
            actions=torch.as_tensor(np.asarray(actions), dtype=torch.long),
            next_observations=torch.from_numpy(next_images),
            sounds=torch.from_numpy(sounds),
            num_envs=self.num_envs,
            observation_sounds=torch.from_numpy(self._last_obs["sound"]),
        )
        raw = self.module.compute(step)
        intrinsic = self.normalizer(raw[None])[0].numpy()
        self._pending.append(step)
        # The next observation arrived with this step's clip, or with silence after a reset.
        heard = np.where(ended[:, None], 0.0, sounds).astype(np.float32)
        self._last_obs = {"image": obs["image"], "sound": heard}

        info = dict(info)
        info["intrinsic_reward"] = intrinsic
        if len(self._pending) >= self.learn_every:
            info["intrinsic_metrics"] = self._learn()
        extrinsic = np.asarray(reward, dtype=np.float64)
        total = self.int_coef * intrinsic + (0.0 if self.intrinsic_only else extrinsic)
        return obs, total, terminated, truncated, info

    def _learn(self) -> dict[str, float]:
        batch = Transitions(
            observations=torch.cat([t.observations for t in self._pending]),
            actions=torch.cat([t.actions for t in self._pending]),
            next_observations=torch.cat([t.next_observations for t in self._pending]),
            sounds=torch.cat([t.sounds for t in self._pending]),
            num_envs=self.num_envs,
            observation_sounds=torch.cat([t.observation_sounds for t in self._pending]),
        )
        self._pending = []
        metrics = {**self.module.update(batch), **self.module.metrics()}
        if self.module.reward_stage != self._stage:  # another reward: its own statistics
            self._stage = self.module.reward_stage
            self.normalizer = IntrinsicRewardNormalizer(self.num_envs, self.gamma)
        return metrics
