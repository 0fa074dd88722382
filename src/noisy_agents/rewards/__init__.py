"""Intrinsic rewards behind one protocol (:class:`IntrinsicReward`), registered by CLI name."""

# Imported for their @register side effect: each adds its methods to REWARDS.
from noisy_agents.rewards import (  # noqa: F401
    aep,
    audio_visual,
    disagreement,
    icm,
    random_features,
    rnd,
)
from noisy_agents.rewards.base import EnvSpec, IntrinsicReward, NoIntrinsicReward, Transitions
from noisy_agents.rewards.random_rollouts import random_transitions
from noisy_agents.rewards.registry import (
    REWARDS,
    check_reward_options,
    make_reward,
    register,
    reward_class,
    reward_import_root,
    reward_options,
    saved_reward_options,
)

__all__ = [
    "REWARDS",
    "EnvSpec",
    "IntrinsicReward",
    "NoIntrinsicReward",
    "Transitions",
    "check_reward_options",
    "make_reward",
    "random_transitions",
    "register",
    "reward_class",
    "reward_import_root",
    "reward_options",
    "saved_reward_options",
]
