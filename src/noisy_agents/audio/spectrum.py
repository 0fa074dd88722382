"""Log power spectrum pooled into a fixed number of bands: the cheap feature of Dean et al. (2020).

"See, Hear, Explore" used log-magnitude FFT bins of the clip. Raw bins depend on the clip length, so
here they are pooled into ``n_bands`` mel-spaced bands whose edges are in Hz: ``dim`` then depends
only on the options, and every band receives the fraction of each bin that overlaps it, so bands
narrower than a bin still get a value.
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
