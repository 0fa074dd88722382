"""See, Hear, Explore (Dean, Tulsiani and Gupta, NeurIPS 2020): curiosity about whether a sound
goes with a sight.

A discriminator reads the random features of ``s_t`` (gradient stopped), the one-hot action and
the audio features of the clip the step produced, and learns with binary cross-entropy to tell
the transition's own clip from a clip of another transition of the batch (half of the rows each).
The intrinsic reward is ``-log D(s_t, a_t, own clip)``, ``D`` clipped to [1e-4, 0.9999]: high
where the discriminator does not yet expect this sound after this sight and action.

Reproduced from the reference (``vdean/audio-curiosity``: ``intrinsic_model.py``, ``run.py``,
``cppo_agent.py``; TensorFlow 1 on Gym Retro, built on large-scale curiosity), not ported; the
differences and their reasons are in ``docs/audio-visual.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn
from torch.nn import functional as F
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import option
from noisy_agents.intrinsic.protocol import Transitions
from noisy_agents.nn import TFLeakyReLU
from noisy_agents.rewards.baselines.feature_dynamics import FeatureDynamicsReward, FeatureOptions
from noisy_agents.rewards.registry import register

#: The reference clips ``D`` to this range before the log: rewards lie in [1e-4, 9.21].
PROBABILITY_RANGE = (1e-4, 0.9999)
#: The reference's noise std per unit of ``noise_multiplier``: on the visual features, on audio.
VISUAL_NOISE, AUDIO_NOISE = 15.0, 0.2
AUDIO_FEATURES = ("fft", "textures")


@dataclass(frozen=True)
class AudioVisualOptions(FeatureOptions):
    """See, Hear, Explore's options, each from the reference (``run.py``'s flags unless said).

    Inherited: ``feature_dim`` 512 (``--feat_dim``: the random features' size, and the FFT
    features'), ``hidden_dim`` 512 (the discriminator's two hidden layers, ``dense(512)`` in
    ``get_discriminator_predictions``), ``learning_rate`` 1e-4 (``--lr``: the reference trains
    the discriminator with PPO's optimiser), ``epochs`` 3 (``--nepochs``), ``minibatches`` 4 (the
    reference's 8 of 128 envs x 128 steps are 2,048 rows each; 4 of our 1,024-step rollouts are
    256, PPO's minibatch here), ``init_steps`` 10,000 (the frame statistics: large-scale
    curiosity's ``random_agent_ob_mean_std``).
    """

    audio_features: str = option(
        "fft", "fft (the reference's max-pooled FFT magnitudes) or textures (AEP's, standardised)"
    )
    weighted: bool = option(
        True, "weight shuffled pairs' loss by their audio distance (the README's command)"
    )
    noise_multiplier: float = option(
        0.0, "Gaussian noise std on the inputs, x15 visual, x0.2 audio (--noise_multiplier)"
    )

    @override
    def check(self) -> None:
        super().check()
        if self.audio_features not in AUDIO_FEATURES:
            known = ", ".join(AUDIO_FEATURES)
            raise UserError(f"audio_features must be one of {known}, got '{self.audio_features}'")
        if self.noise_multiplier < 0:
            raise UserError(f"noise_multiplier must be >= 0, got {self.noise_multiplier}")


class AudioVisualDiscriminator(nn.Module):
    """``[visual features, one-hot action, audio features]`` -> 512 -> 512 -> one logit, leaky
    ReLUs (TensorFlow's slope 0.2): the logit that the audio belongs to the sight and action."""

    def __init__(self, visual_dim: int, num_actions: int, audio_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.num_actions = num_actions
        self.layers = nn.Sequential(
            nn.Linear(visual_dim + num_actions + audio_dim, hidden_dim),
            TFLeakyReLU(),
            nn.Linear(hidden_dim, hidden_dim),
            TFLeakyReLU(),
            nn.Linear(hidden_dim, 1),
        )

    @override
    def forward(
        self, visual: torch.Tensor, actions: torch.Tensor, audio: torch.Tensor
    ) -> torch.Tensor:
        action = F.one_hot(actions, self.num_actions).to(visual.dtype)
        return self.layers(torch.cat([visual, action, audio.to(visual.dtype)], -1)).squeeze(-1)


def other_rows(n: int, generator: torch.Generator) -> torch.Tensor:
    """A random permutation of ``range(n)`` with no fixed point (for ``n >= 2``): each row's
    "shuffled" partner is always another row. The rows in a random order, each paired with the
    next (a random ``n``-cycle); the reference's ``tf.random.shuffle`` paired a row with itself
    about once per batch, teaching the discriminator that a true pair is false."""
    order = torch.randperm(n, generator=generator)
    partner = torch.empty(n, dtype=torch.long)
    partner[order] = order.roll(1)
    return partner


@register("audio-visual")
class AudioVisualAssociation(FeatureDynamicsReward):
    """See, Hear, Explore's audio-visual association reward; options:
    :class:`AudioVisualOptions`.

    The visual features are the random ConvEncoder of ``rf`` (large-scale curiosity's
    ``feat_learning=none``, the reference's default: frozen, frames normalised by statistics of
    the random warm-up), shared with ICM, RF and Disagreement; the audio features are those of
    the clip the step produced (``Transitions.sounds``).
    """

    Options: ClassVar[type[AudioVisualOptions]] = AudioVisualOptions
    uses_sound = True
    sound_clips: ClassVar[str] = "sounds"

    @property
    @override
    def sound_feature_kind(self) -> str:
        return self.options.audio_features

    @override
    def _models(self, feature_dim: int, hidden_dim: int) -> dict[str, nn.Module]:
        discriminator = AudioVisualDiscriminator(
            feature_dim, self.spec.num_actions, self.sound_dim, hidden_dim
        )
        return {"discriminator": discriminator}

    def _inputs(
        self, batch: Transitions, rows: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Visual features of ``rows``' ``s_t``, their actions and their clips' audio features
        (the reference's scaled FFT magnitudes as they are; textures standardised), with the
        reference's input noise when ``noise_multiplier`` is set."""
        visual = self._fixed_features(batch)[0][rows]
        if self.options.audio_features == "fft":
            audio = self._to_device(self.sound_features(batch), rows)
        else:
            audio = self._sound(batch, rows)
        noise = self.options.noise_multiplier
        if noise > 0:
            visual = visual + VISUAL_NOISE * noise * torch.randn_like(visual)
            audio = audio + AUDIO_NOISE * noise * torch.randn_like(audio)
        return visual, self._to_device(batch.actions, rows), audio

    @override
    def _rewards(self, batch: Transitions, rows: torch.Tensor) -> torch.Tensor:
        logits = self.networks["discriminator"](*self._inputs(batch, rows))
        return -torch.sigmoid(logits.float()).clamp(*PROBABILITY_RANGE).log()

    @override
    def _losses(self, batch: Transitions, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        visual, actions, audio = self._inputs(batch, rows)
        aligned = torch.rand(len(rows), generator=self.generator) < 0.5
        shuffled = audio[other_rows(len(rows), self.generator).to(audio.device)]
        aligned = aligned.to(audio.device)
        paired = torch.where(aligned[:, None], audio, shuffled)
        logits = self.networks["discriminator"](visual, actions, paired).float()
        losses = F.binary_cross_entropy_with_logits(logits, aligned.float(), reduction="none")
        if self.options.weighted:
            # A shuffled clip much like the true one (two silences) is no evidence either way.
            distance = (audio - shuffled).float().norm(dim=1)
            weight = distance / distance.mean().clamp_min(1e-8)
            losses = torch.where(aligned, losses, weight * losses)
        return {"discriminator_loss": losses.mean()}
