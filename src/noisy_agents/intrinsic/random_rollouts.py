"""Rollouts of uniformly random actions: a reward module's warm-up, or transitions to try one on.

A module's warm-up (a baseline's observation statistics) is made of these rollouts, run
*before* a training loop's step 0 as the reference implementations (large-scale curiosity, RND,
CleanRL's ``ppo_rnd_envpool.py``) do: never charged to the agent's budget, never scored, with
no policy update during it
(:meth:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline.warm_up`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.intrinsic.actors import UniformActor
from noisy_agents.intrinsic.protocol import EnvSpec, Transitions
from noisy_agents.intrinsic.recorder import TransitionRecorder, concatenate


def random_rollout(
    envs: VectorEnv, steps: int, rng: np.random.Generator, observation: dict[str, np.ndarray]
) -> tuple[Transitions, dict[str, np.ndarray]]:
    """``steps`` uniformly random steps (a :class:`UniformActor` drawing from ``rng``) of every
    env of ``envs`` (observing ``image`` and ``sound``, autoreset SAME_STEP), starting at
    ``observation``; the transitions, flattened time-major, and the observation the envs stand
    at after them."""
    actor = UniformActor(int(envs.single_action_space.n), rng)
    recorder = TransitionRecorder.for_env(envs)
    recorder.start(observation)
    recorded = []
    for _ in range(steps):
        action = actor.act(torch.from_numpy(recorder.observation["image"])).actions.numpy()
        following, _, terminated, truncated, info = envs.step(action)
        recorded.append(recorder.record(action, following, terminated, truncated, info))
    return concatenate(recorded), recorder.observation


def random_transitions(
    game: str, steps: int, seed: int = 0, num_envs: int = 2, **options: Any
) -> tuple[Transitions, EnvSpec]:
    """``steps`` random-action steps of ``num_envs`` envs of ``game`` (``options`` as
    :func:`noisy_agents.envs.make` takes them), flattened time-major, and the envs' spec."""
    from noisy_agents.envs import make

    envs = make(game, num_envs=num_envs, seed=seed, **options)
    try:
        batch, _ = random_rollout(envs, steps, np.random.default_rng(seed), envs.reset()[0])
        return batch, EnvSpec.of(envs)
    finally:
        envs.close()
