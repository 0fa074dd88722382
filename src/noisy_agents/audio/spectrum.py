"""Spectral sound features: log band powers, and the max-pooled FFT magnitudes of Dean et al.

:class:`LogSpectrum` pools the power spectrum into ``n_bands`` mel-spaced bands whose edges are
in Hz: ``dim`` then depends only on the options, and every band receives the fraction of each
bin that overlaps it, so bands narrower than a bin still get a value. :class:`PeakSpectrum` is
the feature "See, Hear, Explore" (Dean et al. 2020) computed: the largest FFT magnitude in each
of ``n_bins`` runs of neighbouring bins, unwindowed and linear, as its reference code does.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from noisy_agents.audio._batch import ArrayLike, as_clip_batch
from noisy_agents.errors import UserError


def _hz_to_mel(freq_hz: np.ndarray | float) -> np.ndarray:
    return 2595.0 * np.log10(1.0 + np.asarray(freq_hz, dtype=np.float64) / 700.0)


def _mel_to_hz(mel: np.ndarray | float) -> np.ndarray:
    return 700.0 * (10.0 ** (np.asarray(mel, dtype=np.float64) / 2595.0) - 1.0)


@functools.lru_cache(maxsize=32)
def _pooling(
    sample_rate: int, n_samples: int, edges_hz: tuple[float, ...]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hann window and the ``(n_bins, n_bands)`` matrix from |X|^2 to band power (dBFS scale)."""
    window = np.hanning(n_samples + 1)[:-1] if n_samples > 2 else np.ones(n_samples)
    df = sample_rate / n_samples
    centres = np.arange(n_samples // 2 + 1) * df
    lo = np.clip(centres - df / 2, 0.0, None)[:, None]
    hi = np.minimum(centres + df / 2, sample_rate / 2)[:, None]
    edges = np.asarray(edges_hz)
    overlap = np.clip(np.minimum(hi, edges[None, 1:]) - np.maximum(lo, edges[None, :-1]), 0.0, None)
    one_sided = np.full(centres.size, 2.0)
    one_sided[0] = 1.0
    if n_samples % 2 == 0:
        one_sided[-1] = 1.0
    # Bin power normalised so a full-scale sine sums to 0 dB (x2 for the sine reference).
    scale = 2.0 * one_sided / (n_samples * np.sum(window**2))
    pooling = overlap / df * scale[:, None]
    return torch.from_numpy(window.astype(np.float32)), torch.from_numpy(pooling.astype(np.float32))


class LogSpectrum:
    """Log band powers of Hann-windowed clips: a cheaper alternative to :class:`SoundTextures`.

    ``LogSpectrum(sample_rate)(clips)`` maps float clips ``(batch, n_samples)`` (numpy or torch)
    to float32 numpy ``(batch, dim)`` with ``dim == n_bands``: ``log10`` of each band's power in
    dBFS/10 (a full-scale sine's band reads about 0), floored at ``floor_db`` so silence is finite.
    Options: ``n_bands``, ``low_hz``/``high_hz`` (band range, capped at Nyquist), ``floor_db``.
    """

    def __init__(
        self,
        sample_rate: int,
        *,
        n_bands: int = 64,
        low_hz: float = 20.0,
        high_hz: float = 16_000.0,
        floor_db: float = -60.0,
    ) -> None:
        high = min(float(high_hz), sample_rate / 2.0)
        if n_bands < 1 or not 0.0 <= low_hz < high:
            raise UserError(
                f"LogSpectrum needs n_bands >= 1 and 0 <= low_hz < min(high_hz, Nyquist), got"
                f" n_bands={n_bands}, low_hz={low_hz}, high_hz={high}"
            )
        self.sample_rate = int(sample_rate)
        self.dim = int(n_bands)
        self.floor_db = float(floor_db)
        edges = _mel_to_hz(np.linspace(_hz_to_mel(low_hz), _hz_to_mel(high), n_bands + 1))
        self.edges_hz = tuple(float(e) for e in edges)
        self.feature_names = [
            f"log_power[{a:.0f}-{b:.0f}Hz]" for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]

    def __call__(self, clips: ArrayLike) -> np.ndarray:
        """Log-spectrum features ``(batch, dim)`` of float clips ``(batch, n_samples)``."""
        return self.features(as_clip_batch(clips)).numpy()

    def features(self, clips: torch.Tensor) -> torch.Tensor:
        """Log-spectrum features ``(batch, dim)``, float32, of a tensor of clips, computed on
        its device."""
        batch = as_clip_batch(clips, clips.device)
        window, pooling = (
            part.to(batch.device)
            for part in _pooling(self.sample_rate, batch.shape[1], self.edges_hz)
        )
        with torch.no_grad():
            # Without its mean: ALE's unipolar output has a large DC offset whose window leakage
            # would otherwise fill the lowest bands.
            centred = batch - batch.mean(dim=1, keepdim=True)
            spectrum = torch.fft.rfft(centred * window, dim=1)
            band_power = (spectrum.real**2 + spectrum.imag**2) @ pooling
            return torch.log10(band_power + 10.0 ** (self.floor_db / 10.0))


class PeakSpectrum:
    """Max-pooled FFT magnitudes: the audio features of See, Hear, Explore (Dean et al. 2020).

    As the reference's ``get_audio_features``: the orthonormal real FFT of the clip (in 16-bit
    units, as Gym Retro's audio is), its DC bin dropped, the next ``n_bins * k`` bins
    (``k = (n_samples // 2) // n_bins``) grouped into ``n_bins`` runs of ``k`` neighbours, the
    largest magnitude of each run, divided by ``scale`` (the reference's 50,000). No window and
    no log: the reference's. A 2,048-sample Atari clip has 1,024 bins past DC: ``k = 2``; a
    clip shorter than ``2 * n_bins`` samples is zero-padded to that length (``k = 1``).
    """

    #: Clip samples per unit: the reference's clips were int16.
    FULL_SCALE = 32_768.0

    def __init__(self, sample_rate: int, *, n_bins: int = 512, scale: float = 50_000.0) -> None:
        if n_bins < 1 or not scale > 0:
            raise UserError(f"PeakSpectrum needs n_bins >= 1 and scale > 0, got {n_bins}, {scale}")
        self.sample_rate = int(sample_rate)
        self.dim = int(n_bins)
        self.scale = float(scale)
        self.feature_names = [f"peak_magnitude[{i}]" for i in range(self.dim)]

    def __call__(self, clips: ArrayLike) -> np.ndarray:
        """Peak-magnitude features ``(batch, dim)`` of float clips ``(batch, n_samples)``."""
        return self.features(as_clip_batch(clips)).numpy()

    def features(self, clips: torch.Tensor) -> torch.Tensor:
        """Peak-magnitude features ``(batch, dim)``, float32, computed on the clips' device."""
        batch = as_clip_batch(clips, clips.device)
        # A clip of fewer than 2 x n_bins samples is zero-padded to that length (its spectrum
        # interpolated), so that any env's clips give n_bins features.
        length = max(batch.shape[1], 2 * self.dim)
        group = (length // 2) // self.dim
        with torch.no_grad():
            spectrum = torch.fft.rfft(batch * self.FULL_SCALE, n=length, dim=1, norm="ortho")
            magnitudes = spectrum.abs()
            runs = magnitudes[:, 1 : 1 + self.dim * group].reshape(len(batch), self.dim, group)
            return runs.amax(dim=2) / self.scale
