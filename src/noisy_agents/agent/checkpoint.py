"""What a checkpoint holds besides the models (every RNG, where the envs stand), and the checks
that it belongs to the run resuming from it.

A resume is exact when the RNGs continue where they were and the envs replay their recent
history (``envs/replay.py``) to the observation they stood at; :func:`restore_envs` checks that
by digests and otherwise starts fresh episodes, saying why.
"""

from __future__ import annotations

import hashlib
import random
import warnings
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents.config import TrainConfig
from noisy_agents.envs import env_seeds
from noisy_agents.envs.replay import is_record
from noisy_agents.errors import UserError
from noisy_agents.resolution import config_differences

#: What a resume that cannot replay its envs still continues.
RESUMED_EPISODES = (
    "resuming with fresh episodes ({reason}): the model, optimiser, reward module and RNGs "
    "continue exactly, the episodes do not"
)


def check_same_config(config: TrainConfig, state: dict[str, Any]) -> None:
    """Refuse a checkpoint made with another config than the resuming run's."""
    try:
        changed = config_differences(config, TrainConfig.from_dict(state["config"]))
    except (UserError, TypeError):
        changed = ["(unreadable)"]
    if changed:
        raise UserError(
            f"the checkpoint was made with another config (differs in: {', '.join(changed)}); "
            "resume with the run's own config.json"
        )


def load_models(state: dict[str, Any], **models: Any) -> None:
    """Load each of ``models`` (``policy=``, ``optimizer=``, ``rewards=``: anything with a
    ``load_state_dict``) from ``state[name]``; a checkpoint that does not fit them is one
    error."""
    try:
        for name, model in models.items():
            model.load_state_dict(state[name])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise UserError(f"the checkpoint does not fit this run's models ({exc})") from None


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators (all devices)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state(generator: torch.Generator, action_rng: np.random.Generator) -> dict[str, Any]:
    """Every generator a run draws from: the global ones, PPO's minibatch ``generator`` and the
    random policy's ``action_rng`` (plain values and tensors only)."""
    name, keys, position, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        # Action sampling on a GPU draws from the CUDA generators.
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "generator": generator.get_state(),
        "numpy": [name, keys.tolist(), int(position), int(has_gauss), float(cached)],
        "python": random.getstate(),
        "actions": action_rng.bit_generator.state,
    }


def restore_rng(
    state: dict[str, Any], generator: torch.Generator, action_rng: np.random.Generator
) -> None:
    """Continue every generator from :func:`rng_state`'s ``state``."""
    torch.set_rng_state(state["torch"])
    # A GPU run resumed on a CPU-only machine has no use for them (and the reverse has none).
    if torch.cuda.is_available():
        for index, cuda_state in enumerate(state.get("cuda", [])[: torch.cuda.device_count()]):
            torch.cuda.set_rng_state(cuda_state, index)
    generator.set_state(state["generator"])
    name, keys, position, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), position, has_gauss, cached))
    random.setstate(state["python"])
    action_rng.bit_generator.state = state["actions"]


def observation_digests(images: torch.Tensor, sounds: torch.Tensor) -> list[str]:
    """A short hash of each env's observation (image and sound bytes)."""
    return [
        hashlib.blake2b(
            image.numpy().tobytes() + sound.numpy().tobytes(), digest_size=16
        ).hexdigest()
        for image, sound in zip(images, sounds, strict=True)
    ]


def env_state(
    envs: VectorEnv, observation: tuple[torch.Tensor, torch.Tensor]
) -> dict[str, list[Any]]:
    """What an exact resume needs of the envs: each one's replay record, and a digest of the
    ``observation`` it stands at, by which the resume checks the replay."""
    try:
        records = list(envs.get_attr("replay_record"))
    except AttributeError:  # envs given to the trainer, without ReplayableEpisodes
        records = [None] * envs.num_envs
    return {"records": records, "digests": observation_digests(*observation)}


def restore_envs(
    envs: VectorEnv, saved: dict[str, list[Any]] | None, seed: int, update: int
) -> tuple[dict[str, np.ndarray], str | None]:
    """Replay ``envs`` to where they stood at the checkpoint (``saved``: :func:`env_state`);
    where that is not possible, start fresh episodes (seeded by the update) and say why.
    Returns the observation the envs stand at, and the reason (``None``: replayed)."""
    num_envs, num_actions = envs.num_envs, int(envs.single_action_space.n)
    malformed = "the checkpoint's env records are malformed"
    known = saved if isinstance(saved, dict) else {}
    records, digests = known.get("records"), known.get("digests")
    if saved is None:
        reason = "the checkpoint predates replay records"
    elif not (
        isinstance(records, list)
        and isinstance(digests, list)
        and len(records) == len(digests) == num_envs
    ):
        reason = malformed
    elif None in records:
        reason = envs.metadata.get("not_replayable", "these envs keep no replay record")
    elif not all(is_record(record, num_actions) for record in records):
        reason = malformed
    else:
        envs.set_attr("replay_record", records)
        observation = envs.reset()[0]
        replayed = observation_digests(
            torch.from_numpy(observation["image"]), torch.from_numpy(observation["sound"])
        )
        differ = [i for i, digest in enumerate(digests) if digest != replayed[i]]
        if not differ:
            return observation, None
        reason = f"env(s) {', '.join(map(str, differ))} replayed to other observations"
    warnings.warn(RESUMED_EPISODES.format(reason=reason), stacklevel=4)
    return envs.reset(seed=env_seeds(seed, num_envs, update))[0], reason
