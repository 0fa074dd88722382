"""Real transitions of a game under uniformly random actions, to try a reward module on."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from noisy_agents.rewards.base import EnvSpec, Transitions


def random_transitions(
    game: str, steps: int, seed: int = 0, num_envs: int = 2, **options: Any
) -> tuple[Transitions, EnvSpec]:
    """``steps`` random-action steps of ``num_envs`` envs of ``game`` (``options`` as
    :func:`noisy_agents.envs.make` takes them), flattened time-major, and the envs' spec.

    At episode ends ``next_observations`` and ``sounds`` hold the true final observation, and
    ``observation_sounds`` is the clip that arrived with each observation, as the trainer gives
    them.
    """
    from noisy_agents.envs import make

    envs = make(game, num_envs=num_envs, seed=seed, **options)
    rng = np.random.default_rng(seed)
    n_actions = int(envs.single_action_space.n)
    obs, _ = envs.reset()
    images, actions, next_images, sounds, observation_sounds = [], [], [], [], []
    for _ in range(steps):
        action = rng.integers(0, n_actions, size=num_envs)
        nxt, _, terminated, truncated, info = envs.step(action)
        next_image, sound = nxt["image"].copy(), nxt["sound"].copy()
        for i in np.flatnonzero(terminated | truncated):
            next_image[i] = info["final_obs"][i]["image"]
            sound[i] = info["final_obs"][i]["sound"]
        images.append(obs["image"])
        observation_sounds.append(obs["sound"])
        actions.append(action)
        next_images.append(next_image)
        sounds.append(sound)
        obs = nxt
    spec = EnvSpec.of(envs)
    envs.close()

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
    return batch, spec
