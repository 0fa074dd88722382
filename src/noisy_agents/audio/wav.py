"""Mono clips in [-1, 1] as 16-bit PCM WAV files, and back: AEP's event clips, the clips of a
``sounds`` analysis and a video's sound track are written here, and read back here by
TensorBoard's audio and the web report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.io import wavfile

#: The PCM value of a full-scale sample (1.0), in both directions.
FULL_SCALE = 32767


def write_wav(path: str | Path, samples: np.ndarray, sample_rate: int) -> None:
    """Write ``samples`` (clipped to [-1, 1]) to ``path`` as a mono 16-bit PCM WAV file."""
    clipped = np.clip(np.asarray(samples, dtype=np.float32).reshape(-1), -1.0, 1.0)
    wavfile.write(path, int(sample_rate), np.round(clipped * FULL_SCALE).astype(np.int16))


def read_wav(path: str | Path) -> tuple[int, np.ndarray]:
    """The sample rate and float32 samples of a 16-bit WAV file that :func:`write_wav` wrote."""
    sample_rate, pcm = wavfile.read(path)
    return int(sample_rate), pcm.astype(np.float32) / FULL_SCALE
