"""Pieces shared by the prediction-error baselines (ICM, RF, RND, Disagreement, sound regression).

:class:`PredictionReward` holds what every baseline does the same way: a warm-up of statistics
on random-action rollouts, Adam training over epochs x minibatches, rewards computed in chunks
without gradients, standardised sound features for the ``*-sound`` variants, and checkpoints.
:class:`ResidualForwardModel` is the forward dynamics model of the large-scale-curiosity code;
:class:`FeatureDynamicsReward` runs such models in a ConvEncoder's feature space (ICM, RF,
Disagreement).
"""

from __future__ import annotations

import itertools
import math
from abc import abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F

from noisy_agents.audio import RunningStandardizer
from noisy_agents.errors import UserError
from noisy_agents.rewards.base import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.rewards.networks import ConvEncoder
from noisy_agents.rewards.options import RewardOptions, option
from noisy_agents.rewards.sound import BatchSoundFeatures

#: Agent steps of random actions that fit the baselines' statistics before their rewards count:
#: about the 10K of large-scale curiosity and RND, and AEP's phase-1 budget (the same warm-up
#: budget for every arm of a comparison).
WARMUP_STEPS = 10_000
#: Rows per forward pass when computing rewards: bounds memory on big rollouts.
REWARD_CHUNK = 512
#: Standardised inputs are clipped to this range, as RND clips its observations.
CLIP = 5.0
#: Numbers the modules, to key their entries in ``Transitions.derived``.
_instances = itertools.count()


class TFLeakyReLU(nn.LeakyReLU):
    """``tf.nn.leaky_relu``, the reference code's activation: slope 0.2, not PyTorch's 0.01."""

    def __init__(self) -> None:
        super().__init__(negative_slope=0.2)


def glorot_init_(module: nn.Module) -> nn.Module:
    """TensorFlow's default initialisation (Glorot-uniform weights, zero biases), in place."""
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.Conv2d)):
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)
    return module


def orthogonal_init_(module: nn.Module, gain: float = math.sqrt(2)) -> nn.Module:
    """RND's initialisation (orthogonal weights with ``gain``, zero biases), in place."""
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.Conv2d)):
            nn.init.orthogonal_(layer.weight, gain)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)
    return module


class ResidualForwardModel(nn.Module):
    """The forward model of large-scale curiosity (``dynamics.py``): predicts next features.

    ``[x, a] -> 512``, four residual blocks ``h + W2[W1[h, a], a]``, then ``[h, a] -> out_dim``;
    every layer sees the one-hot action again, so the action cannot be washed out.
    """

    def __init__(
        self, in_dim: int, num_actions: int, out_dim: int, hidden_dim: int = 512, blocks: int = 4
    ) -> None:
        super().__init__()
        self.num_actions = num_actions
        width = hidden_dim + num_actions
        self.inp = nn.Linear(in_dim + num_actions, hidden_dim)
        self.blocks = nn.ModuleList(
            nn.ModuleList([nn.Linear(width, hidden_dim), nn.Linear(width, hidden_dim)])
            for _ in range(blocks)
        )
        self.out = nn.Linear(width, out_dim)
        self.activation = TFLeakyReLU()

    def forward(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``x`` float ``(N, in_dim)``, ``actions`` int64 ``(N,)`` -> ``(N, out_dim)``."""
        a = F.one_hot(actions, self.num_actions).to(x.dtype)
        h = self.activation(self.inp(torch.cat([x, a], 1)))
        for first, second in self.blocks:
            residual = self.activation(first(torch.cat([h, a], 1)))
            h = h + second(torch.cat([residual, a], 1))
        return self.out(torch.cat([h, a], 1))


class RunningMeanStd:
    """Per-element mean and variance of everything passed to :meth:`update` (Chan et al.)."""

    def __init__(self, shape: tuple[int, ...], device: torch.device) -> None:
        self.mean = torch.zeros(shape, dtype=torch.float64, device=device)
        self.var = torch.ones(shape, dtype=torch.float64, device=device)
        self.count = 0

    def update(self, x: torch.Tensor) -> None:
        """Fold in the rows of ``x`` ``(n, *shape)``, chunk by chunk to bound memory."""
        for part in x.split(REWARD_CHUNK):
            part = part.to(self.mean.device, torch.float32)
            n = part.shape[0]
            mean = part.mean(0).double()
            var = part.var(0, unbiased=False).double()
            total = self.count + n
            delta = mean - self.mean
            m2 = self.var * self.count + var * n + delta.square() * (self.count * n / total)
            self.mean = self.mean + delta * (n / total)
            self.var = m2 / total
            self.count = total

    def standardise(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / std`` clipped to ``[-CLIP, CLIP]``, float32."""
        std = (self.var + 1e-8).sqrt().float()
        return ((x.float() - self.mean.float()) / std).clamp(-CLIP, CLIP)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean = state["mean"].to(self.mean.device, torch.float64)
        self.var = state["var"].to(self.var.device, torch.float64)
        self.count = int(state["count"])


def masked_mean(losses: torch.Tensor, keep: float, generator: torch.Generator) -> torch.Tensor:
    """Mean of ``losses`` over a Bernoulli(``keep``) subset of rows (all rows when keep >= 1)."""
    if keep >= 1.0:
        return losses.mean()
    mask = (torch.rand(losses.shape[0], generator=generator) < keep).to(losses)
    return (mask * losses).sum() / mask.sum().clamp(min=1.0)


@dataclass(frozen=True)
class PredictionOptions(RewardOptions):
    """What every baseline trains with."""

    learning_rate: float = option(1e-4, "Adam step (both reference codes)")
    epochs: int = option(3, "passes over each rollout")
    minibatches: int = option(4, "minibatches per pass (4 of a 1,024-step rollout: PPO's 256)")
    init_steps: int = option(WARMUP_STEPS, "random-action steps that fit the statistics first")

    def check(self) -> None:
        for name in ("epochs", "minibatches", "init_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise UserError(f"{name} must be a positive integer, got {value}")
        self.positive("learning_rate")


@dataclass(frozen=True)
class FeatureOptions(PredictionOptions):
    """ICM's, RF's and Disagreement's: large-scale curiosity's sizes."""

    feature_dim: int = option(512, "encoder features")
    hidden_dim: int = option(512, "forward (and inverse) models' width")

    def check(self) -> None:
        super().check()
        if self.feature_dim < 1 or self.hidden_dim < 1:
            raise UserError(
                f"feature_dim and hidden_dim must be positive, got {self.feature_dim}, "
                f"{self.hidden_dim}"
            )


class PredictionReward(IntrinsicReward):
    """Base of the baselines: warm-up, training loop, chunked rewards, sound inputs, checkpoints.

    The rollouts of the first ``init_steps`` agent steps are collected by a uniform random policy
    (:attr:`random_actions`) and only fit normalisation statistics (their rewards are zero), as
    large-scale curiosity and RND initialise their observation statistics from a random agent
    (one rollout is too few: pixels that rarely change get a std near 0 and saturate).
    Subclasses build their networks inside :meth:`seeded`, pass them to :meth:`_setup`, and
    define :meth:`_rewards` and :meth:`_losses` on row indices of a batch.

    When the class sets ``uses_sound``, :meth:`_sound` gives the sound-texture features of each
    transition's clip (the field :attr:`sound_clips` names), standardised by running statistics
    (:class:`~noisy_agents.audio.RunningStandardizer`, updated on every rollout) and clipped.
    """

    #: Which clip a listening module hears: ``"sounds"`` (what the step produced, arriving with
    #: ``s_{t+1}``) or ``"observation_sounds"`` (what arrived with ``s_t``).
    sound_clips: ClassVar[str] = "sounds"
    #: Train on :meth:`Transitions.env_minibatches` (an env's steps together) instead of
    #: shuffled rows.
    env_minibatches: ClassVar[bool] = False

    Options: ClassVar[type[PredictionOptions]] = PredictionOptions

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        self.warmup_steps = 0
        self.generator = torch.Generator().manual_seed(seed)
        self.statistics: dict[str, RunningMeanStd] = {}
        self.sound_features: BatchSoundFeatures | None = None
        self.sound_statistics: RunningStandardizer | None = None
        self.sound_dim = 0
        if self.uses_sound:
            self.sound_features = BatchSoundFeatures(spec, clips=self.sound_clips)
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
        self.optimizer = torch.optim.Adam(trainable, lr=self.options.learning_rate)

    @property
    def warming_up(self) -> bool:
        """True until ``init_steps`` agent steps have fitted the statistics."""
        return self.warmup_steps < self.options.init_steps

    @property
    def random_actions(self) -> bool:
        return self.warming_up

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

    def compute(self, batch: Transitions) -> torch.Tensor:
        if self.warming_up:
            return torch.zeros(len(batch))
        with torch.no_grad():
            chunks = [
                self._rewards(batch, rows) for rows in torch.arange(len(batch)).split(REWARD_CHUNK)
            ]
        return torch.cat(chunks).float().cpu()

    def update(self, batch: Transitions) -> dict[str, float]:
        if self.warming_up:
            self._fit_statistics(batch, warmup=True)
            self.warmup_steps += len(batch)
            return {}
        self._fit_statistics(batch, warmup=False)
        batch_size = math.ceil(len(batch) / self.options.minibatches)
        history: list[dict[str, torch.Tensor]] = []
        for _ in range(self.options.epochs):
            minibatches = (
                batch.env_minibatches(self.options.minibatches, self.generator)
                if self.env_minibatches
                else batch.minibatches(batch_size, self.generator)
            )
            for rows in minibatches:
                losses = self._losses(batch, rows)
                self.optimizer.zero_grad(set_to_none=True)
                sum(losses.values()).backward()
                self.optimizer.step()
                history.append({key: value.detach() for key, value in losses.items()})
        # One device-to-host copy per loss, not one per step.
        return {key: torch.stack([h[key] for h in history]).mean().item() for key in history[0]}

    def state_dict(self) -> dict[str, Any]:
        return {
            "networks": self.networks.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "statistics": {name: s.state_dict() for name, s in self.statistics.items()},
            "sound_statistics": self.sound_statistics.state_dict() if self.sound_statistics else {},
            "warmup_steps": self.warmup_steps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.networks.load_state_dict(state["networks"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"].cpu())
        for name, stats in self.statistics.items():
            stats.load_state_dict(state["statistics"][name])
        if self.sound_statistics is not None:
            self.sound_statistics.load_state_dict(state["sound_statistics"])
        self.warmup_steps = int(state["warmup_steps"])


class FeatureDynamicsReward(PredictionReward):
    """Forward models in the feature space of a ConvEncoder, as in large-scale curiosity.

    Frames are normalised the reference's way: minus a per-pixel mean, divided by one scalar
    std (the mean of per-pixel stds), both fitted on the warm-up rollouts and then frozen. The
    encoder (leaky-ReLU convs, linear last layer, no batch- or layer-norm) stays random unless
    the class sets ``learns_features`` and adds networks that train it
    (:meth:`_feature_learners`). ``ensemble_size`` forward models predict the next features from
    ``[features, sound features if uses_sound, one-hot action]``; features enter them with their
    gradient stopped, and the targets too. Reward and loss: squared error, mean over features.

    The sound they hear is the clip that arrived with ``s_t`` (the paper's supplement: the
    current state's visual and sound features predict the next embedding). The clip the action
    produced arrives with ``s_{t+1}``: fed as input it would leak the outcome, and lower the
    error exactly on sound events.
    """

    sound_clips: ClassVar[str] = "observation_sounds"

    #: Whether the encoder is trained (by the networks of :meth:`_feature_learners`).
    learns_features: ClassVar[bool] = False

    @property
    def ensemble_size(self) -> int:
        """Forward models (one; Disagreement's option sets more)."""
        return 1

    Options: ClassVar[type[FeatureOptions]] = FeatureOptions

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        feature_dim, hidden_dim = self.options.feature_dim, self.options.hidden_dim
        self.statistics["observations"] = RunningMeanStd(spec.observation_shape, device)
        with self.seeded():
            encoder = ConvEncoder(spec.observation_shape[0], feature_dim, activation=TFLeakyReLU)
            dynamics = nn.ModuleList(
                ResidualForwardModel(
                    feature_dim + self.sound_dim, spec.num_actions, feature_dim, hidden_dim
                )
                for _ in range(self.ensemble_size)
            )
            networks = {"encoder": glorot_init_(encoder), "dynamics": glorot_init_(dynamics)}
            networks.update(self._feature_learners(feature_dim, hidden_dim))
        self._setup(networks, fixed=() if self.learns_features else ("encoder",))
        # Unique per module: two modules (say, two seeds) may score the same batch.
        self._cache_key = f"{type(self).__name__}/features/{next(_instances)}"

    def _feature_learners(self, feature_dim: int, hidden_dim: int) -> dict[str, nn.Module]:
        """Networks whose losses train the encoder; none, so the features stay random."""
        return {}

    def _fit_statistics(self, batch: Transitions, warmup: bool) -> None:
        super()._fit_statistics(batch, warmup)
        if warmup:
            self.statistics["observations"].update(batch.observations)

    def _features(self, observations: torch.Tensor) -> torch.Tensor:
        stats = self.statistics["observations"]
        std = stats.var.sqrt().mean().float()
        return self.networks["encoder"]((observations.float() - stats.mean.float()) / std)

    def _encode(
        self, batch: Transitions, rows: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Features of ``s_t`` and ``s_{t+1}`` (with gradients) and the forward models' input."""
        if self.learns_features:
            features, next_features = self._trained_features(batch, rows)
        else:
            features, next_features = (f[rows] for f in self._fixed_features(batch))
        inputs = features.detach()
        if self.uses_sound:
            inputs = torch.cat([inputs, self._sound(batch, rows)], 1)
        return inputs, features, next_features

    def _trained_features(
        self, batch: Transitions, rows: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Features of ``rows``' ``s_t`` and ``s_{t+1}`` in one encoder pass, with gradients.

        Where ``s_{t+1}`` is the ``s_t`` of another row of the minibatch (the same env's next
        step: with :meth:`Transitions.env_minibatches`, all but an env's last step and episode
        ends), its features are that row's: about one frame encoded per row instead of two.
        """
        n, shift = len(rows), batch.num_envs
        position = torch.full((len(batch),), -1, dtype=torch.long)
        position[rows] = torch.arange(n)
        following = rows + shift
        partner = torch.full((n,), -1, dtype=torch.long)
        inside = following < len(batch)
        partner[inside] = position[following[inside]]
        reuse = (partner >= 0) & batch.next_is_following()[rows]
        extra = rows[~reuse]
        frames = torch.cat(
            [
                self._to_device(batch.observations, rows),
                self._to_device(batch.next_observations, extra),
            ]
        )
        encoded = self._features(frames)
        features = encoded[:n]
        order = torch.empty(n, dtype=torch.long)
        order[reuse] = partner[reuse]
        order[~reuse] = n + torch.arange(len(extra))
        return features, encoded.index_select(0, order.to(encoded.device))

    def _fixed_features(self, batch: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        """Random features of the whole batch, computed once: ``compute`` and every epoch of
        ``update`` see the same frozen encoder and statistics, and encoding dominates the cost.

        ``next_observations[i]`` is ``observations[i + num_envs]`` (the same env's next row)
        except at a rollout's last step and where an episode ended: only those are encoded
        again, about one frame in 128 instead of every one.
        """
        if self._cache_key not in batch.derived:
            with torch.no_grad():
                features = self._encode_frames(batch.observations)
                shift = batch.num_envs
                reused = batch.next_is_following()
                next_features = torch.empty_like(features)
                on_device = reused.to(features.device)
                next_features[on_device] = features[shift:][on_device[:-shift]]
                if not reused.all():
                    next_features[~on_device] = self._encode_frames(
                        batch.next_observations[~reused]
                    )
                batch.derived[self._cache_key] = (features, next_features)
        return batch.derived[self._cache_key]

    def _encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        return torch.cat(
            [self._features(part.to(self.device)) for part in frames.split(REWARD_CHUNK)]
        )

    def _predictions(self, inputs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Every forward model's prediction of the next features, ``(ensemble, n, feature_dim)``."""
        return torch.stack([model(inputs, actions) for model in self.networks["dynamics"]])

    @staticmethod
    def _errors(predictions: torch.Tensor, next_features: torch.Tensor) -> torch.Tensor:
        """Squared errors, mean over features, ``(ensemble, n)``; the targets get no gradient."""
        return (predictions - next_features.detach()).square().mean(-1)

    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        inputs, _, next_features = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        return self._errors(predictions, next_features)[0]

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        inputs, _, next_features = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        return {"forward_loss": self._errors(predictions, next_features)[0].mean()}
