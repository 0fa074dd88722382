"""Choose a sound feature by name, as configs and the command line spell it."""

from __future__ import annotations

from typing import Any

from noisy_agents.audio.spectrum import LogSpectrum, PeakSpectrum
from noisy_agents.audio.textures import SoundTextures
from noisy_agents.errors import UserError

SOUND_FEATURES = {"spectrum": LogSpectrum, "textures": SoundTextures, "fft": PeakSpectrum}


def make_sound_features(
    kind: str, sample_rate: int, **options: Any
) -> SoundTextures | LogSpectrum | PeakSpectrum:
    """``SoundTextures`` (``kind="textures"``), ``LogSpectrum`` (``"spectrum"``) or
    ``PeakSpectrum`` (``"fft"``: See, Hear, Explore's) with options."""
    if kind not in SOUND_FEATURES:
        raise UserError(
            f"unknown sound feature kind {kind!r}; valid kinds: {', '.join(sorted(SOUND_FEATURES))}"
        )
    try:
        return SOUND_FEATURES[kind](sample_rate, **options)
    except TypeError as exc:
        raise UserError(f"bad option for sound features {kind!r}: {exc}") from None
