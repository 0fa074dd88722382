"""Rollouts of uniformly random actions: a reward module's warm-up, or transitions to try one on.

:func:`warm_up` runs the random-action prefix a module asks for (a baseline's observation
statistics, ``aep-random-collection``'s clips) *before* a training loop's step 0, as the
reference implementations (large-scale curiosity, RND, CleanRL's ``ppo_rnd_envpool.py``) do: it
is never charged to the agent's budget, never scored, and no policy update happens during it.
Every training loop (our trainer, the SB3 callback, the vector wrapper) calls it, so every arm
of a comparison makes the same number of policy updates on the same policy steps.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.rewards.base import EnvSpec, Transitions

if TYPE_CHECKING:
    from noisy_agents.rewards.base import IntrinsicReward


def random_rollout(
    envs: VectorEnv, steps: int, rng: np.random.Generator, observation: dict[str, np.ndarray]
) -> tuple[Transitions, dict[str, np.ndarray]]:
    """``steps`` uniformly random steps of every env of ``envs`` (observing ``image`` and
    ``sound``, autoreset SAME_STEP), starting at ``observation``; the transitions, flattened
    time-major, and the observation the envs stand at after them.

    At episode ends ``next_observations`` and ``sounds`` hold the true final observation, and
    ``observation_sounds`` is the clip that arrived with each observation, as the trainer gives
    them.
    """
    num_envs, num_actions = envs.num_envs, int(envs.single_action_space.n)
    images, actions, next_images, sounds, observation_sounds = [], [], [], [], []
    for _ in range(steps):
        action = rng.integers(0, num_actions, size=num_envs)
        following, _, terminated, truncated, info = envs.step(action)
        next_image, sound = following["image"].copy(), following["sound"].copy()
        for i in np.flatnonzero(np.logical_or(terminated, truncated)):
            next_image[i] = info["final_obs"][i]["image"]
            sound[i] = info["final_obs"][i]["sound"]
        images.append(observation["image"])
        observation_sounds.append(observation["sound"])
        actions.append(action)
        next_images.append(next_image)
        sounds.append(sound)
        observation = following

    def rows(x: list[np.ndarray]) -> torch.Tensor:
        stacked = torch.from_numpy(np.stack(x))
        return stacked.reshape(-1, *stacked.shape[2:])

    batch = Transitions(
        observations=rows(images),
        actions=rows(actions).long(),
        next_observations=rows(next_images),
        sounds=rows(sounds),
        num_envs=num_envs,
        observation_sounds=rows(observation_sounds),
    )
    return batch, observation


def warm_up(
    module: IntrinsicReward, envs: VectorEnv, rollout_steps: int, rng: np.random.Generator
) -> int:
    """Feed ``module`` random-action rollouts of ``rollout_steps`` steps per env (``compute``
    then ``update``, as in training) for as long as its :attr:`~IntrinsicReward.random_actions`
    asks for them; returns the agent steps this took (0 for a module that needs none).

    The envs are left wherever the warm-up took them: callers reset them, so that the scored
    episodes start afresh.
    """
    steps = 0
    if not module.random_actions:
        return steps
    observation, _ = envs.reset()
    while module.random_actions:
        batch, observation = random_rollout(envs, rollout_steps, rng, observation)
        module.compute(batch)
        module.update(batch)
        steps += len(batch)
    return steps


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
