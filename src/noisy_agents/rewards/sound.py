"""Sound features of a rollout, computed once per batch for the modules that listen."""

from __future__ import annotations

from typing import Any

import torch

from noisy_agents.intrinsic.protocol import EnvSpec, Transitions

#: The clips of a transition: what its step produced, or what arrived with its observation.
SOUND_CLIPS = ("sounds", "observation_sounds")


class BatchSoundFeatures:
    """Sound features (``noisy_agents.audio``) of one field of a batch's clips (``"sounds"``, the
    clips the steps produced, or ``"observation_sounds"``, those heard before acting), cached
    in ``batch.derived``.

    ``compute`` and ``update`` of one module see the same batch, so the features are computed
    once per rollout, on ``device`` (a run's GPU, say), and handed back on the CPU, where the
    batch's clips and the modules' statistics are.
    """

    def __init__(
        self,
        spec: EnvSpec,
        kind: str = "textures",
        clips: str = "sounds",
        device: torch.device | None = None,
        **options: Any,
    ) -> None:
        from noisy_agents.audio import make_sound_features

        if clips not in SOUND_CLIPS:
            raise ValueError(f"clips must be one of {SOUND_CLIPS}, got '{clips}'")
        self.extractor = make_sound_features(kind, spec.sample_rate, **options)
        self.dim: int = self.extractor.dim
        self.feature_names: list[str] = list(self.extractor.feature_names)
        self.clips = clips
        self.device = torch.device("cpu") if device is None else device
        self._key = f"sound_features/{clips}/{kind}/{sorted(options.items())}"

    def __call__(self, batch: Transitions) -> torch.Tensor:
        """Float32 ``(N, dim)`` features of each transition's clip."""
        if self._key not in batch.derived:
            clips = getattr(batch, self.clips).to(self.device, non_blocking=True)
            # Float32 even inside a bfloat16 network's autocast: the filterbank's products in
            # bfloat16 would change the textures, which cluster and label the events.
            with torch.autocast(self.device.type, enabled=False):
                batch.derived[self._key] = self.extractor.features(clips).cpu()
        return batch.derived[self._key]
