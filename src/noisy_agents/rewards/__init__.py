"""The intrinsic-reward methods, registered by CLI name, and what a reward's author needs.

The methods live by job: :mod:`~noisy_agents.rewards.aep` (the paper's method and its
ablations) and :mod:`~noisy_agents.rewards.baselines` (the prediction-error curiosity methods).
The protocol they implement and the loop plumbing are one layer down, in
:mod:`noisy_agents.intrinsic`; the names a new reward imports are re-exported here.
"""

# Imported for their @register side effect: each adds its methods to REWARDS.
from noisy_agents.intrinsic.options import RewardOptions, option
from noisy_agents.intrinsic.protocol import EnvSpec, IntrinsicReward, NoIntrinsicReward, Transitions
from noisy_agents.intrinsic.random_rollouts import random_transitions
from noisy_agents.rewards.aep import method  # noqa: F401
from noisy_agents.rewards.baselines import (  # noqa: F401
    audio_visual,
    disagreement,
    icm,
    random_features,
    rnd,
)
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
    "RewardOptions",
    "Transitions",
    "check_reward_options",
    "make_reward",
    "option",
    "random_transitions",
    "register",
    "reward_class",
    "reward_import_root",
    "reward_options",
    "saved_reward_options",
]
