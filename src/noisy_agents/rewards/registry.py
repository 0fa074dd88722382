"""Intrinsic rewards by CLI name: ``register`` adds a class, ``make_reward`` builds one."""

from __future__ import annotations

import difflib
from collections.abc import Callable
from typing import Any, TypeVar

import torch

from noisy_agents.errors import UserError
from noisy_agents.rewards.base import (
    EnvSpec,
    IntrinsicReward,
    NoIntrinsicReward,
    UniformRandomPolicy,
)

RewardClass = TypeVar("RewardClass", bound=type[IntrinsicReward])

REWARDS: dict[str, type[IntrinsicReward]] = {}


def register(name: str) -> Callable[[RewardClass], RewardClass]:
    """Class decorator: make ``cls`` available as ``--method name``."""

    def add(cls: RewardClass) -> RewardClass:
        if name in REWARDS:
            raise ValueError(f"intrinsic reward '{name}' is registered twice")
        cls.name = name
        REWARDS[name] = cls
        return cls

    return add


register("ppo")(NoIntrinsicReward)
register("random")(UniformRandomPolicy)


def reward_options(name: str) -> dict[str, Any]:
    """The options of method ``name`` with their defaults."""
    return reward_class(name).Options.defaults()


def reward_class(name: str) -> type[IntrinsicReward]:
    """The class registered as ``name``; unknown names raise :class:`UserError`."""
    if name not in REWARDS:
        close = difflib.get_close_matches(name, list(REWARDS), n=3)
        hint = f"did you mean {', '.join(close)}?" if close else f"known: {', '.join(REWARDS)}"
        raise UserError(f"unknown method '{name}'; {hint}")
    return REWARDS[name]


def make_reward(
    name: str, spec: EnvSpec, device: str | torch.device, seed: int = 0, **options: Any
) -> IntrinsicReward:
    """Build method ``name`` on ``device`` (``"cpu"``, ``"cuda:0"`` or a ``torch.device``);
    ``options`` must be among :func:`reward_options` of it."""
    check_reward_options(name, options)
    # Modules read ``device.type`` (autocast, generators), which a string lacks.
    return reward_class(name)(spec, torch.device(device), seed, **options)


def check_reward_options(name: str, options: dict[str, Any]) -> None:
    """Raise :class:`UserError` if ``name`` is unknown, or ``options`` has a key it does not take,
    a value of another type than the option's default (an int where a float is expected is
    fine; floats must be finite) or out of the method's ranges."""
    reward_class(name).Options.parse(name, options)
