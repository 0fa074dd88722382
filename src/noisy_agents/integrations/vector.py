"""A Gymnasium vector wrapper that adds a registry method's intrinsic reward to every step."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv, VectorWrapper
from typing_extensions import override

from noisy_agents.integrations import extrinsic_flag
from noisy_agents.intrinsic.pipeline import (
    IntrinsicRewardPipeline,
    combine,
    logged_scalars,
    require_policy_learning,
)
from noisy_agents.intrinsic.protocol import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.intrinsic.recorder import TransitionRecorder, concatenate
from noisy_agents.rewards import make_reward


class IntrinsicRewardVectorWrapper(VectorWrapper):
    """Each step's intrinsic reward, for loops that act step by step (DQN-style, or an agent of
    one's own) on a vector env that hears (:func:`noisy_agents.envs.make`'s observations,
    autoreset SAME_STEP).

    Every step the module scores the step's transitions; every ``learn_every`` steps it trains
    on the transitions since its last update. Warm-up, normalisation and its restart when the
    module's reward changes kind are our trainer's
    (:class:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline`; the first :meth:`reset`
    runs the warm-up, ``learn_every`` steps a rollout, before the caller's first step, then
    resets the envs with the seeds ``make(env, num_envs, seed)`` gives them, as our trainer
    does, so that the caller's episodes start where they would without a warm-up).
    ``info["intrinsic_reward"]`` holds the normalised rewards, and the returned reward is
    :func:`~noisy_agents.intrinsic.pipeline.combine`'s: ``int_coef`` times them, plus, with
    ``extrinsic`` (the trainer's flag and meaning; default ``False``, the intrinsic reward
    alone), the clipped extrinsic reward. ``info["intrinsic_metrics"]``, on the steps it
    learned, holds the module's state and losses under the trainer's names (``phase``,
    ``reward/<loss>``: :func:`~noisy_agents.intrinsic.pipeline.logged_scalars`). To save the
    module and its normaliser, keep the ``rewards`` pipeline's ``state_dict()``, the format
    every loop saves (the steps scored since the last update are not in it).
    ``intrinsic_only`` is deprecated, the opposite of ``extrinsic`` (warns; goes in the next
    release).

    Scored step by step, each reward is normalised by the statistics so far (a rollout loop
    divides a rollout by those after it), and a module whose reward depends on what it scored
    before (AEP's phase-1 novelty) scores otherwise than a rollout at a time.
    """

    def __init__(
        self,
        env: VectorEnv,
        method: str = "aep",
        learn_every: int = 128,
        int_coef: float = 1.0,
        *,
        extrinsic: bool = False,
        gamma: float = 0.99,
        seed: int = 0,
        device: str = "cpu",
        reward_options: dict[str, Any] | None = None,
        intrinsic_only: bool | None = None,
    ) -> None:
        super().__init__(env)
        self.extrinsic = extrinsic_flag(extrinsic, intrinsic_only, type(self).__name__)
        if learn_every < 1:
            raise ValueError(f"learn_every must be a positive integer, got {learn_every}")
        module = make_reward(
            method, EnvSpec.of(env), torch.device(device), seed, **dict(reward_options or {})
        )
        require_policy_learning(module, "a step-by-step loop")
        self.rewards = IntrinsicRewardPipeline(module, env.num_envs, gamma)
        self.learn_every = learn_every
        self.int_coef = int_coef
        self.seed = seed
        self._recorder = TransitionRecorder.for_env(env)
        self._pending: list[Transitions] = []
        self._started = False

    @property
    def module(self) -> IntrinsicReward:
        """The method's reward module."""
        return self.rewards.module

    @override
    def reset(self, **kwargs: Any):
        rng = np.random.default_rng(self.seed)
        self.rewards.warm_up(self.env, self.learn_every, rng, env_seed=self.seed)
        obs, info = self.env.reset(**kwargs)
        self._recorder.start(obs)
        self._started = True
        return obs, info

    @override
    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(actions)
        step = self._recorder.record(actions, obs, terminated, truncated, info)
        _, intrinsic = self.rewards.rewards(step)
        intrinsic = intrinsic[0].numpy()
        self._pending.append(step)

        info = dict(info)
        info["intrinsic_reward"] = intrinsic
        if len(self._pending) >= self.learn_every:
            batch, self._pending = concatenate(self._pending), []
            info["intrinsic_metrics"] = logged_scalars(self.module, self.rewards.learn(batch))
        total = combine(intrinsic, np.asarray(reward), self.extrinsic, self.int_coef)
        return obs, total, terminated, truncated, info
