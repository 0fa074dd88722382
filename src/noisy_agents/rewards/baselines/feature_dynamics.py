"""Forward models in a conv encoder's feature space (ICM, RF, Disagreement), as large-scale
curiosity runs them.

:class:`ResidualForwardModel` is the forward dynamics model of the large-scale-curiosity code;
:class:`FeatureDynamicsReward` encodes frames, trains such models on them and gives each
subclass their errors and predictions to make its reward of.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn
from torch.nn import functional as F
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import option
from noisy_agents.intrinsic.protocol import EnvSpec, Transitions
from noisy_agents.nn import (
    FRAME_DTYPES,
    ConvEncoder,
    EnsembleLinear,
    FloatFrames,
    RunningMeanStd,
    TFLeakyReLU,
    channels_last_float,
    glorot_init_,
)
from noisy_agents.rewards.baselines.prediction import (
    REWARD_CHUNK,
    PredictionOptions,
    PredictionReward,
)

#: Numbers the modules, to key their entries in ``Transitions.derived``.
_instances = itertools.count()


@dataclass(frozen=True)
class FeatureOptions(PredictionOptions):
    """ICM's, RF's and Disagreement's: large-scale curiosity's sizes."""

    feature_dim: int = option(512, "encoder features")
    hidden_dim: int = option(512, "forward (and inverse) models' width")

    @override
    def check(self) -> None:
        super().check()
        if self.feature_dim < 1 or self.hidden_dim < 1:
            raise UserError(
                f"feature_dim and hidden_dim must be positive, got {self.feature_dim}, "
                f"{self.hidden_dim}"
            )


class ResidualForwardModel(nn.Module):
    """The forward model of large-scale curiosity (``dynamics.py``): predicts next features.

    ``[x, a] -> 512``, four residual blocks ``h + W2[W1[h, a], a]``, then ``[h, a] -> out_dim``;
    every layer sees the one-hot action again, so the action cannot be washed out.
    ``ensemble_size`` independent models (Disagreement's ensemble; one for ICM and RF) run as
    one batched product per layer (:class:`~noisy_agents.nn.EnsembleLinear`).
    """

    def __init__(
        self,
        in_dim: int,
        num_actions: int,
        out_dim: int,
        hidden_dim: int = 512,
        blocks: int = 4,
        ensemble_size: int = 1,
    ) -> None:
        super().__init__()
        self.num_actions = num_actions
        self.ensemble_size = ensemble_size
        width = hidden_dim + num_actions
        self.inp = EnsembleLinear(ensemble_size, in_dim + num_actions, hidden_dim)
        self.blocks = nn.ModuleList(
            nn.ModuleList(
                [
                    EnsembleLinear(ensemble_size, width, hidden_dim),
                    EnsembleLinear(ensemble_size, width, hidden_dim),
                ]
            )
            for _ in range(blocks)
        )
        self.out = EnsembleLinear(ensemble_size, width, out_dim)
        self.activation = TFLeakyReLU()

    def forward(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Every model's prediction, ``(ensemble_size, N, out_dim)``, of inputs and actions all
        models share (``x`` float ``(N, in_dim)``, ``actions`` int64 ``(N,)``) or each model's own
        (``(ensemble_size, N, in_dim)`` and ``(ensemble_size, N)``)."""
        a = F.one_hot(actions, self.num_actions).to(x.dtype)
        h = self.activation(self.inp(torch.cat([x, a], -1)))
        a = a.expand(self.ensemble_size, *a.shape[-2:])
        for first, second in self.blocks:
            residual = self.activation(first(torch.cat([h, a], -1)))
            h = h + second(torch.cat([residual, a], -1))
        return self.out(torch.cat([h, a], -1))


class FeatureDynamicsReward(PredictionReward):
    """Forward models in the feature space of a ConvEncoder, as in large-scale curiosity.

    Frames are normalised the reference's way: minus a per-pixel mean, divided by one scalar
    std (the mean of per-pixel stds), both fitted on the warm-up rollouts and then frozen. The
    encoder (leaky-ReLU convs, linear last layer, no batch- or layer-norm) stays random unless
    the class sets ``learns_features`` and adds networks that train it
    (:meth:`_feature_learners`). ``ensemble_size`` forward models predict the next features from
    ``[features, sound features if uses_sound, one-hot action]``; features enter them with their
    gradient stopped, and the targets too. Their loss: squared error, mean over features; each
    subclass says in :meth:`_rewards` what its reward makes of their predictions.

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
            networks = {"encoder": encoder, **self._models(feature_dim, hidden_dim)}
            for network in networks.values():  # after building all: the reference's draws
                glorot_init_(network)
            networks.update(self._feature_learners(feature_dim, hidden_dim))
        self._setup(networks, fixed=() if self.learns_features else ("encoder",))
        # Unique per module: two modules (say, two seeds) may score the same batch.
        self._cache_key = f"{type(self).__name__}/features/{next(_instances)}"

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "dynamics.0.inp.weight" in state["networks"]:
            state = self._with_stacked_models(state)
        super().load_state_dict(state)

    def _with_stacked_models(self, state: dict[str, Any]) -> dict[str, Any]:
        """A checkpoint from before the batched ensemble, whose ``dynamics`` were
        ``ensemble_size`` separate models, in this module's layout: each layer's weights, biases
        and Adam moments stacked over the models, the optimiser's entries renumbered."""
        members = range(self.ensemble_size)
        trainable = [name for name, p in self.networks.named_parameters() if p.requires_grad]
        stacked = [name for name in trainable if name.startswith("dynamics.")]

        def separate(name: str) -> list[str]:
            """The separate models' names of tensor ``name``."""
            if not name.startswith("dynamics."):
                return [name]
            return [name.replace("dynamics.", f"dynamics.{m}.", 1) for m in members]

        def convert(name: str, tensors: list[torch.Tensor]) -> torch.Tensor:
            """Tensor ``name`` from the separate models' (``nn.Linear`` weights are ``(out,
            in)``, stacked ones ``(models, in, out)``); also their Adam moments."""
            if not name.startswith("dynamics."):
                return tensors[0]
            return torch.stack([t.T if name.endswith("weight") else t for t in tensors])

        networks = {
            name: convert(name, [state["networks"][old] for old in separate(name)])
            for name in self.networks.state_dict()
        }
        # The separate models' parameters came model after model; the stacked ones come layer
        # after layer, where the models' came.
        first = trainable.index(stacked[0])
        models = [separate(name)[m] for m in members for name in stacked]
        old_order = [*trainable[:first], *models, *trainable[first + len(stacked) :]]
        index = {name: i for i, name in enumerate(old_order)}
        old_moments, moments = state["optimizer"]["state"], {}
        for i, name in enumerate(trainable):
            olds = [old_moments[index[old]] for old in separate(name) if index[old] in old_moments]
            if olds:  # none in a checkpoint of the warm-up, before the first step
                moments[i] = {
                    key: olds[0][key] if key == "step" else convert(name, [o[key] for o in olds])
                    for key in olds[0]
                }
        groups = [
            {**group, "params": list(range(len(trainable)))}
            for group in state["optimizer"]["param_groups"]
        ]
        return {
            **state,
            "networks": networks,
            "optimizer": {"state": moments, "param_groups": groups},
        }

    def _models(self, feature_dim: int, hidden_dim: int) -> dict[str, nn.Module]:
        """The networks that read the features (Glorot-initialised by the caller): the
        forward models, ``dynamics``."""
        dynamics = ResidualForwardModel(
            feature_dim + self.sound_dim,
            self.spec.num_actions,
            feature_dim,
            hidden_dim,
            ensemble_size=self.ensemble_size,
        )
        return {"dynamics": dynamics}

    def _feature_learners(self, feature_dim: int, hidden_dim: int) -> dict[str, nn.Module]:
        """Networks whose losses train the encoder; none, so the features stay random."""
        return {}

    def _fit_statistics(self, batch: Transitions, warmup: bool) -> None:
        super()._fit_statistics(batch, warmup)
        if warmup:
            self.statistics["observations"].update(batch.observations)

    def _normalised(self, frames: torch.Tensor) -> torch.Tensor:
        """Frames as the encoder reads them: minus the per-pixel mean, over one scalar std (the
        mean of the per-pixel ones), float32 in channels-last memory on the device.

        The values of ``(frames.float() - mean) / std``, made by one converting copy and two
        in-place passes instead of two temporaries and then the encoder's channels-last copy;
        the mean is made channels-last too, so that the subtraction reads both alike.
        """
        stats = self.statistics["observations"]
        std = stats.var.sqrt().mean().float()
        mean = stats.mean.float()[None].contiguous(memory_format=torch.channels_last)
        converted = channels_last_float(frames.to(self.device), torch.float32)
        return converted.sub_(mean).div_(std)

    def _features(self, frames: torch.Tensor) -> torch.Tensor:
        """The encoder's features of raw frames."""
        return self.networks["encoder"](self._normalised(frames))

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
        The frames come normalised from :meth:`_frame_pool`.
        """
        pool, next_index = self._frame_pool(batch)
        n = len(rows)
        position = torch.full((len(pool),), -1, dtype=torch.long)
        position[rows] = torch.arange(n)
        partner = position[next_index[rows]]
        reuse = partner >= 0
        extra = next_index[rows[~reuse]]
        encoded = self.networks["encoder"](pool.rows(torch.cat([rows, extra])))
        order = torch.empty(n, dtype=torch.long)
        order[reuse] = partner[reuse]
        order[~reuse] = n + torch.arange(len(extra))
        return encoded[:n], encoded.index_select(0, order.to(encoded.device))

    def _frame_pool(self, batch: Transitions) -> tuple[FloatFrames, torch.Tensor]:
        """The batch's :meth:`~Transitions.distinct_frames`, normalised once for ``compute``
        and every minibatch of ``update`` (the statistics are frozen after the warm-up; each
        pass normalising its own copy cost a fifth of ICM's update), and ``next_index``."""
        key = f"{self._cache_key}/frames"
        if key not in batch.derived:
            frames, next_index = batch.distinct_frames()
            pool = FloatFrames(self._normalised(frames)).to(FRAME_DTYPES[self.options.precision])
            batch.derived[key] = (pool, next_index)
        return batch.derived[key]

    def _fixed_features(self, batch: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        """Random features of the whole batch, computed once: ``compute`` and every epoch of
        ``update`` see the same frozen encoder and statistics, and encoding dominates the cost.

        Each distinct frame is encoded once (:meth:`Transitions.distinct_frames`):
        ``next_observations[i]`` is ``observations[i + num_envs]`` but at a rollout's last step
        and where an episode ended, so about 1 frame in 128 is encoded beside the observations.
        """
        if self._cache_key not in batch.derived:
            frames, next_index = batch.distinct_frames()
            with torch.no_grad():
                encoded = self._encode_frames(frames)
            next_features = encoded.index_select(0, next_index.to(encoded.device))
            batch.derived[self._cache_key] = (encoded[: len(batch)], next_features)
        return batch.derived[self._cache_key]

    def _encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        return torch.cat(
            [self._features(part.to(self.device)) for part in frames.split(REWARD_CHUNK)]
        )

    def _predictions(self, inputs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Every forward model's prediction of the next features, ``(ensemble, n, feature_dim)``."""
        return self.networks["dynamics"](inputs, actions)

    @staticmethod
    def _errors(predictions: torch.Tensor, next_features: torch.Tensor) -> torch.Tensor:
        """Squared errors, mean over features, ``(ensemble, n)``, in float32 whatever the
        networks' precision; the targets get no gradient."""
        return (predictions.float() - next_features.detach().float()).square().mean(-1)

    def _forward_error(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        """The forward model's squared error predicting the features of ``rows``' ``s_{t+1}``,
        mean over features, ``(n,)``: the reward of ICM and RF."""
        inputs, _, next_features = self._encode(batch, rows)
        predictions = self._predictions(inputs, self._to_device(batch.actions, rows))
        return self._errors(predictions, next_features)[0]

    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"forward_loss": self._forward_error(batch, rows).mean()}
