"""Sound features of short clips: texture statistics, log spectra, and running standardisation."""

from noisy_agents.audio.features import SOUND_FEATURES, make_sound_features
from noisy_agents.audio.spectrum import LogSpectrum, PeakSpectrum
from noisy_agents.audio.textures import STATISTICS, SoundTextures

# Standardising the features is the last step of the audio pipeline (docs/sound-features.md);
# the class lives with the other running statistics.
from noisy_agents.nn import RunningStandardizer

__all__ = [
    "SOUND_FEATURES",
    "STATISTICS",
    "LogSpectrum",
    "PeakSpectrum",
    "RunningStandardizer",
    "SoundTextures",
    "make_sound_features",
]
