"""The protocol every intrinsic reward implements, so any module plugs into any PPO.

A trainer calls, once per rollout::

    rewards = module.compute(batch)   # (N,) float32, one per transition, before training on it
    metrics = module.update(batch)    # trains the module's own models on the same batch

and checkpoints ``module.state_dict()``. A loop that needs a reward every step may call
``compute`` on each step's transitions and ``update`` on their concatenation every N steps
(``noisy_agents.integrations.vector``); every module supports both. ``module.warming_up``
asks for rollouts of uniformly random actions *before* training starts (a warm-up of
statistics), which every loop runs through
:meth:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline.warm_up` and never charges to the
agent's budget; ``module.acting_randomly`` asks instead that the agent's own, scored steps be
random actions with no PPO update (the random-policy reference, ``aep-random-collection``'s
phase 1). Modelled on rllte's ``compute(samples)``, with our names.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import torch
from typing_extensions import override

from noisy_agents.intrinsic.options import RewardOptions
from noisy_agents.nn import FloatFrames


@dataclass(frozen=True)
class EnvSpec:
    """What a reward module needs to know about the environment to build its models."""

    observation_shape: tuple[int, ...]  #: image shape, ``(4, 84, 84)``
    num_actions: int
    sound_samples: int  #: audio samples per step clip
    sample_rate: int  #: audio sample rate in Hz
    #: The ``info`` counts that say what made a step's sound (:func:`sound_sources`); ``()``
    #: for envs that do not say.
    sound_sources: tuple[str, ...] = ()

    @classmethod
    def of(cls, env: Any) -> EnvSpec:
        """The spec of an env that hears (``envs.make``'s observations), single or vector."""
        observations = getattr(env, "single_observation_space", env.observation_space)
        actions = getattr(env, "single_action_space", env.action_space)
        return cls(
            observation_shape=tuple(observations["image"].shape),
            num_actions=int(actions.n),
            sound_samples=int(observations["sound"].shape[0]),
            sample_rate=int(env.metadata["sound_sample_rate"]),
            sound_sources=sound_sources(env),
        )


def sound_sources(env: Any) -> tuple[str, ...]:
    """What an env says made each step's sound: the ``info`` keys, named in its
    ``metadata["sound_sources"]``, whose per-step counts label the step's clip (Billiard: its
    contact kinds, so that one can see what AEP's event classes hear)."""
    return tuple(env.metadata.get("sound_sources", ()))


@dataclass
class Transitions:
    """A rollout flattened time-major: row ``t * num_envs + e`` is env ``e``'s step ``t``.

    ``sounds[i]`` is the audio that step ``i`` produced (it arrived with ``next_observations[i]``);
    ``observation_sounds[i]`` is the audio that arrived with ``observations[i]`` (the previous
    step's clip; silence at an episode's first step), what an agent has heard when it acts.
    At an episode's end, ``next_observations`` and ``sounds`` hold that episode's true final
    observation. ``sound_sources[i, j]`` counts the env's ``EnvSpec.sound_sources[j]`` in step
    ``i`` (what made its sound: Billiard's contacts of each kind); ``None`` for envs that do
    not say, and from loops that do not record it.
    ``derived`` lets a module compute something once per batch (say, sound features) in
    ``compute`` and reuse it in ``update``; keys are the module's own.
    """

    observations: torch.Tensor  #: uint8 ``(N, 4, 84, 84)``
    actions: torch.Tensor  #: int64 ``(N,)``
    next_observations: torch.Tensor  #: uint8 ``(N, 4, 84, 84)``
    sounds: torch.Tensor  #: float32 ``(N, n_samples)`` in [-1, 1]
    num_envs: int
    observation_sounds: torch.Tensor  #: float32 ``(N, n_samples)`` in [-1, 1]
    sound_sources: torch.Tensor | None = None  #: int16 ``(N, len(EnvSpec.sound_sources))``
    derived: dict[str, Any] = field(default_factory=dict)
    _frames: dict[str, FloatFrames] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return self.actions.shape[0]

    def frames(self, device: torch.device, dtype: torch.dtype | None = None) -> FloatFrames:
        """``observations`` as float frames on ``device``, converted once for every reader of
        the batch (the reward module's passes and the PPO update); in ``dtype`` (bfloat16 for
        mixed-precision networks) if given, cast once from the float32 ones."""
        if str(device) not in self._frames:
            self._frames[str(device)] = FloatFrames(self.observations, device)
        key = f"{device}/{dtype}"
        if key not in self._frames:
            self._frames[key] = self._frames[str(device)].to(dtype)
        return self._frames[key]

    def minibatches(self, batch_size: int, generator: torch.Generator) -> list[torch.Tensor]:
        """Shuffled index tensors that cover the batch once."""
        order = torch.randperm(len(self), generator=generator)
        return list(order.split(batch_size))

    def env_minibatches(self, count: int, generator: torch.Generator) -> list[torch.Tensor]:
        """``count`` index tensors (fewer if there are fewer envs), each every step of a
        shuffled group of envs, time-major: an env's consecutive steps stay together, so a
        frame that is ``s_{t+1}`` of one row and ``s_t`` of the next is encoded once (the
        minibatches of large-scale curiosity)."""
        envs = torch.randperm(self.num_envs, generator=generator)
        steps = torch.arange(len(self) // self.num_envs)[:, None] * self.num_envs
        return [
            (steps + group[None]).reshape(-1) for group in envs.tensor_split(count) if len(group)
        ]

    def next_is_following(self) -> torch.Tensor:
        """Bool ``(N,)``: ``next_observations[i]`` is ``observations[i + num_envs]`` (the same
        env's next row), as everywhere but at a rollout's last step and at episode ends."""
        key = "next_is_following"
        if key not in self.derived:
            shift = self.num_envs
            following = torch.zeros(len(self), dtype=torch.bool)
            following[:-shift] = (
                (self.next_observations[:-shift] == self.observations[shift:]).flatten(1).all(1)
            )
            self.derived[key] = following
        return self.derived[key]

    def distinct_frames(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Every distinct frame of the batch once, and where each row's ``s_{t+1}`` is among them.

        ``frames``: ``observations``, then the ``next_observations`` that are not the same env's
        next row (a rollout's last step, episode ends), uint8 ``(N + extra, 4, 84, 84)``.
        ``next_index[i]``: the row of ``frames`` equal to ``next_observations[i]``, int64
        ``(N,)``. Not cached: the modules keep what they make of the frames instead (a copy of
        the frames themselves would only hold memory).
        """
        following = self.next_is_following()
        ends = ~following
        next_index = torch.arange(len(self)) + self.num_envs
        next_index[ends] = len(self) + torch.arange(int(ends.sum()))
        return torch.cat([self.observations, self.next_observations[ends]]), next_index


class IntrinsicReward(ABC):
    """Base class of intrinsic rewards; subclasses are registered under their CLI name.

    Modules are built as ``(spec, device, seed, **options)``: ``options`` override the fields of
    the class's :attr:`Options` dataclass (a :class:`~noisy_agents.intrinsic.options.RewardOptions`
    with a default and a doc per field, checked when built) and land in ``self.options``.
    ``state_dict`` must hold only tensors, numbers, strings and containers of them, so that
    ``torch.load(weights_only=True)`` can read a checkpoint.
    """

    name: ClassVar[str]
    #: The method's options (none for the base).
    Options: ClassVar[type[RewardOptions]] = RewardOptions
    #: Whether the module listens (reads ``Transitions.sounds``).
    uses_sound: ClassVar[bool] = False
    #: Whether the trainer should also optimise the extrinsic reward (plain PPO does).
    extrinsic_only: ClassVar[bool] = False
    #: Whether the policy learns at all (``random``: uniform actions throughout, no update).
    trains_policy: ClassVar[bool] = True

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        self.spec = spec
        self.device = device
        self.seed = seed
        self.options = self.Options.parse(getattr(self, "name", type(self).__name__), options)

    @classmethod
    def saved_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """A saved run's options (its ``config.json``) as this version of the method takes them:
        a method whose options changed maps an older run's here, so that it resumes and
        reports. The base has nothing to map."""
        return options

    @abstractmethod
    def compute(self, batch: Transitions) -> torch.Tensor:
        """Intrinsic reward of each transition, float32 ``(N,)`` on the CPU."""

    @abstractmethod
    def update(self, batch: Transitions) -> dict[str, float]:
        """Train the module's models on ``batch``; returns losses and other scalars to log."""

    @property
    def warming_up(self) -> bool:
        """True while the module wants random-action rollouts before training starts (its
        warm-up, which :meth:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline.warm_up`
        runs); must become False after finitely many rollouts."""
        return False

    @property
    def acting_randomly(self) -> bool:
        """True while the agent's own steps are uniformly random actions, inside the budget and
        scored, with no PPO update on them: throughout for the random-policy reference
        (``random``), in phase 1 for ``aep-random-collection``. Unlike :attr:`warming_up`,
        these steps are the run's own. Loops that cannot act at random refuse such a module
        (:func:`~noisy_agents.intrinsic.pipeline.require_policy_learning`)."""
        return not self.trains_policy

    @property
    def reward_stage(self) -> int:
        """Which reward the module gives: it changes when the reward becomes another one, with
        another scale (AEP's phase 2), and trainers then restart their reward normaliser."""
        return 0

    def metrics(self) -> dict[str, float]:
        """Scalars describing the module's state (AEP: ``phase``, ``n_events``), logged per
        update as columns of their own; ``update``'s losses go under ``reward/``."""
        return {}

    def save_artifacts(self, directory: Path) -> None:  # noqa: B027 - optional, most have none
        """Write human-facing results (say, event-class centres) under the run's ``events/``."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training exactly, for checkpoints."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""


class NoIntrinsicReward(IntrinsicReward):
    """Plain PPO: no intrinsic reward; the trainer optimises the extrinsic reward."""

    name = "ppo"
    extrinsic_only = True

    @override
    def compute(self, batch: Transitions) -> torch.Tensor:
        return torch.zeros(len(batch))

    @override
    def update(self, batch: Transitions) -> dict[str, float]:
        return {}

    @override
    def state_dict(self) -> dict[str, Any]:
        return {}

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class UniformRandomPolicy(NoIntrinsicReward):
    """The random-policy reference: uniform actions throughout, no learning, the same env
    protocol, budget and seeds as every other arm (the zero of normalised scores)."""

    trains_policy = False
