"""ERB-spaced half-cosine cochlear filterbank (McDermott & Simoncelli 2011), in frequency domain.

The filters are defined on the rfft bins of one clip length, so a clip is filtered by one multiply.
Neighbouring filters overlap by half their width and, with the low- and high-pass filters at the
ends, their squared responses sum to one at every frequency (the toolbox's perfect-reconstruction
property), so the subband energies add up to the clip's energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from noisy_agents.errors import UserError


def hz_to_erb(freq_hz: np.ndarray | float) -> np.ndarray:
    """Glasberg & Moore ERB-number (Cams) of a frequency in Hz."""
    return 9.265 * np.log1p(np.asarray(freq_hz, dtype=np.float64) / (24.7 * 9.265))


def erb_to_hz(erb: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`hz_to_erb`."""
    return 24.7 * 9.265 * np.expm1(np.asarray(erb, dtype=np.float64) / 9.265)


@dataclass(frozen=True)
class CochlearFilterbank:
    """Squared-sum-to-one filters on the rfft bins of an ``n_samples`` clip.

    ``responses`` is ``(n_channels, n_samples // 2 + 1)``: channel 0 is the low-pass, channels
    ``1..n_filters`` the half-cosine band-passes, the last the high-pass. ``centres_hz`` holds each
    channel's peak (for the low- and high-pass, the edge of their flat part).
    """

    sample_rate: int
    n_samples: int
    responses: np.ndarray
    centres_hz: np.ndarray

    @property
    def n_channels(self) -> int:
        """Number of filters (rows of ``responses``)."""
        return int(self.responses.shape[0])


def channel_centres(sample_rate: int, n_filters: int, low_hz: float, high_hz: float) -> np.ndarray:
    """Peak frequencies of the ``n_filters + 2`` channels, which are also the band edges: channel
    ``k`` spans ``centres[k - 1]..centres[k + 1]``. They depend on the rate, not the clip length."""
    high = min(float(high_hz), sample_rate / 2.0)
    if not 0.0 < low_hz < high:
        raise UserError(
            f"filterbank range must satisfy 0 < low_hz < min(high_hz, Nyquist), got low_hz={low_hz}"
            f" and high_hz={high}; lower low_hz or raise high_hz"
        )
    if n_filters < 1:
        raise UserError(f"n_filters must be at least 1, got {n_filters}")
    return erb_to_hz(np.linspace(hz_to_erb(low_hz), hz_to_erb(high), n_filters + 2))


def cochlear_filterbank(
    sample_rate: int,
    n_samples: int,
    n_filters: int = 30,
    low_hz: float = 20.0,
    high_hz: float = 10_000.0,
) -> CochlearFilterbank:
    """Build the filterbank for one clip length; ``high_hz`` is capped at the Nyquist frequency."""
    cutoffs = channel_centres(sample_rate, n_filters, low_hz, high_hz)
    freqs = np.arange(n_samples // 2 + 1) * (sample_rate / n_samples)
    erb = hz_to_erb(freqs)
    cutoff_erb = hz_to_erb(cutoffs)
    responses = np.zeros((n_filters + 2, freqs.size))
    for k in range(n_filters):
        lo, hi = cutoff_erb[k], cutoff_erb[k + 2]
        inside = (erb > lo) & (erb < hi)
        responses[k + 1, inside] = np.cos((erb[inside] - (lo + hi) / 2) / (hi - lo) * np.pi)
    # The end filters complete the first and last band-pass to a power-complementary pair, so
    # they are flat below the first peak / above the last peak and no energy is lost.
    below = freqs < cutoffs[1]
    responses[0, below] = np.sqrt(np.clip(1.0 - responses[1, below] ** 2, 0.0, 1.0))
    above = freqs > cutoffs[-2]
    responses[-1, above] = np.sqrt(np.clip(1.0 - responses[-2, above] ** 2, 0.0, 1.0))
    return CochlearFilterbank(sample_rate, n_samples, responses, cutoffs)
