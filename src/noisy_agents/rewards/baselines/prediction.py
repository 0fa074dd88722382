"""The base of the prediction-error baselines (ICM, RF, RND, Disagreement): warm-up and training.

:class:`PredictionReward` holds what every baseline does the same way: a warm-up of statistics
on random-action rollouts, Adam training over epochs x minibatches
(:func:`~noisy_agents.nn.train_minibatches`), rewards computed in chunks without gradients,
standardised sound features for the ``*-sound`` variants, and checkpoints.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import NetworkOptions, option
from noisy_agents.intrinsic.protocol import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.nn import RunningMeanStd, RunningStandardizer, autocast, train_minibatches
from noisy_agents.rewards.sound import BatchSoundFeatures

#: Agent steps of random actions that fit the baselines' statistics before their rewards count:
#: about the 10K of large-scale curiosity and RND, and AEP's phase-1 budget (the same warm-up
#: budget for every arm of a comparison).
WARMUP_STEPS = 10_000
#: Rows per forward pass when computing rewards: bounds memory on big rollouts.
REWARD_CHUNK = 512
#: Standardised inputs are clipped to this range, as RND clips its observations.
CLIP = 5.0


def kept(shape: int | tuple[int, ...], keep: float, generator: torch.Generator) -> torch.Tensor:
    """A Bernoulli(``keep``) mask of rows, bool ``shape`` (all True, drawing nothing, when keep
    >= 1): the reference codes train a model on part of each minibatch (RND, Disagreement) by
    zeroing the other rows' losses."""
    if keep >= 1.0:
        return torch.ones(shape, dtype=torch.bool)
    return torch.rand(shape, generator=generator) < keep


def kept_rows(rows: torch.Tensor, keep: float, generator: torch.Generator) -> torch.Tensor:
    """The rows of ``rows`` that :func:`kept` keeps; the others are not computed at all, which
    gives the same gradients as zeroing their losses."""
    return rows if keep >= 1.0 else rows[kept(len(rows), keep, generator)]


def mean_or_zero(losses: torch.Tensor) -> torch.Tensor:
    """The mean of ``losses``, 0 (with no gradient to give) when no row was kept."""
    return losses.mean() if len(losses) else losses.sum()


@dataclass(frozen=True)
class PredictionOptions(NetworkOptions):
    """What every baseline trains with."""

    learning_rate: float = option(1e-4, "Adam step (both reference codes)")
    epochs: int = option(3, "passes over each rollout")
    minibatches: int = option(4, "minibatches per pass (4 of a 1,024-step rollout: PPO's 256)")
    init_steps: int = option(WARMUP_STEPS, "random-action steps that fit the statistics first")

    @override
    def check(self) -> None:
        super().check()
        for name in ("epochs", "minibatches", "init_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise UserError(f"{name} must be a positive integer, got {value}")
        self.positive("learning_rate")


class PredictionReward(IntrinsicReward):
    """Base of the baselines: warm-up, training loop, chunked rewards, sound inputs, checkpoints.

    The rollouts of the first ``init_steps`` agent steps are collected by a uniform random policy
    (:attr:`warming_up`) and only fit normalisation statistics (their rewards are zero), as
    large-scale curiosity and RND initialise their observation statistics from a random agent
    (one rollout is too few: pixels that rarely change get a std near 0 and saturate).
    Subclasses build their networks inside :meth:`seeded`, pass them to :meth:`_setup`, and
    define :meth:`_rewards` and :meth:`_losses` on row indices of a batch.

    When the class sets ``uses_sound``, :meth:`_sound` gives the sound-texture features of each
    transition's clip (the field :attr:`sound_clips` names), standardised by running statistics
    (:class:`~noisy_agents.nn.RunningStandardizer`, updated on every rollout) and clipped.
    """

    #: Which clip a listening module hears: ``"sounds"`` (what the step produced, arriving with
    #: ``s_{t+1}``) or ``"observation_sounds"`` (what arrived with ``s_t``).
    sound_clips: ClassVar[str] = "sounds"
    #: Train on :meth:`Transitions.env_minibatches` (an env's steps together) instead of
    #: shuffled rows.
    env_minibatches: ClassVar[bool] = False

    Options: ClassVar[type[PredictionOptions]] = PredictionOptions

    @property
    def sound_feature_kind(self) -> str:
        """Which sound features (``noisy_agents.audio.SOUND_FEATURES``) a listening module
        hears: the sound textures, unless a subclass's options say otherwise."""
        return "textures"

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        self.warmup_steps = 0
        self.generator = torch.Generator().manual_seed(seed)
        self.statistics: dict[str, RunningMeanStd] = {}
        self.sound_features: BatchSoundFeatures | None = None
        self.sound_statistics: RunningStandardizer | None = None
        self.sound_dim = 0
        if self.uses_sound:
            self.sound_features = BatchSoundFeatures(
                spec, self.sound_feature_kind, clips=self.sound_clips, device=device
            )
            self.sound_dim = self.sound_features.dim
            self.sound_statistics = RunningStandardizer(self.sound_dim)

    @contextmanager
    def seeded(self) -> Iterator[None]:
        """Parameter initialisation drawn from ``seed`` without touching the global RNGs."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            yield

    def _setup(self, networks: dict[str, nn.Module], fixed: tuple[str, ...] = ()) -> None:
        """Move ``networks`` to the device; train all but ``fixed`` with one Adam optimiser."""
        self.networks = nn.ModuleDict(networks).to(self.device)
        for name in fixed:
            self.networks[name].requires_grad_(False)
        trainable = [p for p in self.networks.parameters() if p.requires_grad]
        # fused: one multi-threaded kernel per tensor instead of about ten single-threaded ones;
        # the same update rule (as the PPO optimiser), a fraction of the time (BENCHMARKS.md).
        self.optimizer = torch.optim.Adam(trainable, lr=self.options.learning_rate, fused=True)

    @property
    @override
    def warming_up(self) -> bool:
        """True until ``init_steps`` agent steps have fitted the statistics."""
        return self.warmup_steps < self.options.init_steps

    def _fit_statistics(self, batch: Transitions, warmup: bool) -> None:
        """Fold ``batch`` into the running statistics; ``warmup`` tells if it is a random rollout.

        Sound statistics keep running all along; subclasses add their observation statistics.
        """
        if self.sound_features is not None and self.sound_statistics is not None:
            self.sound_statistics.update(self.sound_features(batch))

    def _sound(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        """Standardised sound features of ``rows``' clips on the device, float32 ``(n, dim)``."""
        assert self.sound_features is not None and self.sound_statistics is not None
        features = self.sound_statistics(self.sound_features(batch)[rows])
        return features.clamp(-CLIP, CLIP).to(self.device)

    def _to_device(self, tensor: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        return tensor.index_select(0, rows).to(self.device)  # much faster than tensor[rows]

    @abstractmethod
    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        """Rewards of ``rows`` on the device (called without gradients), shape ``(n,)``."""

    @abstractmethod
    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        """Scalar losses of minibatch ``rows``; the optimiser minimises their sum."""

    @override
    def compute(self, batch: Transitions) -> torch.Tensor:
        if self.warming_up:
            return torch.zeros(len(batch))
        with torch.no_grad(), autocast(self.device, self.options.precision):
            chunks = [
                self._rewards(batch, rows) for rows in torch.arange(len(batch)).split(REWARD_CHUNK)
            ]
        return torch.cat(chunks).float().cpu()

    @override
    def update(self, batch: Transitions) -> dict[str, float]:
        if self.warming_up:
            self._fit_statistics(batch, warmup=True)
            self.warmup_steps += len(batch)
            return {}
        self._fit_statistics(batch, warmup=False)
        batch_size = math.ceil(len(batch) / self.options.minibatches)

        def minibatches() -> list[torch.Tensor]:
            if self.env_minibatches:
                return batch.env_minibatches(self.options.minibatches, self.generator)
            return batch.minibatches(batch_size, self.generator)

        def losses(rows: torch.Tensor) -> dict[str, torch.Tensor]:
            with autocast(self.device, self.options.precision):
                return self._losses(batch, rows)

        history = train_minibatches(self.optimizer, self.options.epochs, minibatches, losses)
        return {name: values.mean().item() for name, values in history.items()}

    @override
    def state_dict(self) -> dict[str, Any]:
        return {
            "networks": self.networks.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "statistics": {name: s.state_dict() for name, s in self.statistics.items()},
            "sound_statistics": self.sound_statistics.state_dict() if self.sound_statistics else {},
            "warmup_steps": self.warmup_steps,
        }

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.networks.load_state_dict(state["networks"])
        # Checkpoints from before the fused optimiser say fused=None: loaded as saved, they would
        # step unfused (and, on a GPU, keep their step counts on the CPU, where fused Adam fails).
        optimizer = state["optimizer"]
        groups = [{**group, "fused": True} for group in optimizer["param_groups"]]
        self.optimizer.load_state_dict({**optimizer, "param_groups": groups})
        self.generator.set_state(state["generator"].cpu())
        for name, stats in self.statistics.items():
            stats.load_state_dict(state["statistics"][name])
        if self.sound_statistics is not None:
            self.sound_statistics.load_state_dict(state["sound_statistics"])
        self.warmup_steps = int(state["warmup_steps"])
