"""Sound-texture statistics of short clips (McDermott & Simoncelli 2011), batched with torch FFTs.

Pipeline, for a batch of clips of one length:

1. one rfft per clip; the cochlear filters are multiplies on its bins;
2. each channel's analytic subband occupies only its own band of bins, so its Hilbert envelope is
   computed at a low rate: the band's bins are shifted to baseband and inverse-transformed with a
   small FFT (size ``M``, a power of two at least the band's width), whose magnitude is the exact
   envelope at ``M`` instants. Channels with the same ``M`` are transformed together;
3. envelopes are compressed (``^0.3``) and resampled to about ``envelope_rate`` Hz by truncating
   their spectrum;
4. statistics are weighted time averages over the clip.

FFT filtering is circular: it treats a clip as one period of a periodic sound, and a steady tone
whose period does not divide the clip gets a click where its end wraps onto its start. That click
spreads energy into every channel and made the same steady sound, clipped at another phase, land
as far away as a different sound. So the clip's mean is removed and it is faded in and out (a
Tukey window over a ``taper`` fraction of it), and the statistics weight the envelope with a Tukey
window twice as wide, which down-weights the faded ends. The fade costs a little: the first and
last ``taper / 2`` of a clip count less (a click on its very first sample is not heard), and a
steady tone's envelope moments carry the fade's fixed, phase-independent signature.

All statistics but the energy are multiplied by a level gate: 0 below ``gate_db - gate_width_db``
dBFS, 1 above ``gate_db``, linear in dB between (Atari audio is 8-bit: nothing below about -45
dBFS is signal), and likewise relative to the clip's loudest channel (``gate_relative_db``, the
toolbox's ``sig_sub_cutoff_db``), so channels that hold only quantisation noise or leakage
contribute zeros instead of noise. The per-channel log energy keeps the loudness; it is floored at
the bottom of the gate so silence is one finite point.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal
import torch

from noisy_agents.audio._batch import ArrayLike, as_clip_batch
from noisy_agents.audio.filterbank import channel_centres, cochlear_filterbank
from noisy_agents.errors import UserError

#: Statistic groups, in the order they appear in the feature vector.
STATISTICS: tuple[str, ...] = (
    "energy",
    "env_mean",
    "env_cv",
    "env_skew",
    "env_kurtosis",
    "env_corr",
    "mod_power",
)
#: Channel offsets of the toolbox's envelope correlations (``P.C_offsets_to_impose``).
TOOLBOX_CORR_OFFSETS: tuple[int, ...] = (1, 2, 3, 5, 8, 11, 16, 21)

# Envelope fluctuations smaller than this fraction of the envelope mean count as no fluctuation:
# without it, skew and kurtosis of a steady tone are ratios of rounding errors.
_RELATIVE_STD_FLOOR = 0.01
_TINY = 1e-20
_CPU = torch.device("cpu")


@dataclass(frozen=True)
class _EnvelopeGroup:
    """Channels whose analytic subbands fit in the same small inverse-FFT size."""

    channels: torch.Tensor  # (c,) channel indices
    bins: torch.Tensor  # (c, size) rfft bins, shifted to baseband; n_bins points at a zero bin
    weights: torch.Tensor  # (c, size) filter x analytic factor x ifft rescaling
    size: int

    def to(self, device: torch.device) -> _EnvelopeGroup:
        return _EnvelopeGroup(
            self.channels.to(device), self.bins.to(device), self.weights.to(device), self.size
        )


@dataclass(frozen=True)
class _Plan:
    """Everything that depends on the clip length, computed once per (rate, length, options)."""

    groups: tuple[_EnvelopeGroup, ...]
    unsort: torch.Tensor  # (n_channels,) position of each channel in the concatenated groups
    taper: torch.Tensor  # (n_samples,) fade-in/out applied to the clip
    power_weights: torch.Tensor  # (n_bins, n_channels): |X|^2 @ it = subband mean square
    n_env: int
    time_weights: torch.Tensor  # (n_env,) summing to one: weights of the envelope statistics
    mod_weights: torch.Tensor  # (n_mod, n_env // 2 + 1) squared modulation filters

    def to(self, device: torch.device) -> _Plan:
        return _Plan(
            tuple(group.to(device) for group in self.groups),
            self.unsort.to(device),
            self.taper.to(device),
            self.power_weights.to(device),
            self.n_env,
            self.time_weights.to(device),
            self.mod_weights.to(device),
        )


def _modulation_centres(low_hz: float, high_hz: float, bands_per_octave: float) -> np.ndarray:
    n_bands = int(np.floor(np.log2(high_hz / low_hz) * bands_per_octave + 1e-9)) + 1
    return high_hz * 2.0 ** (-np.arange(n_bands) / bands_per_octave)


@functools.lru_cache(maxsize=32)
def _plan(
    sample_rate: int,
    n_samples: int,
    n_filters: int,
    low_hz: float,
    high_hz: float,
    envelope_rate: float,
    mod_centres: tuple[float, ...],
    bands_per_octave: float,
    taper: float,
) -> _Plan:
    bank = cochlear_filterbank(sample_rate, n_samples, n_filters, low_hz, high_hz)
    n_bins = n_samples // 2 + 1
    # An odd envelope length has no Nyquist bin, so truncating its spectrum is exact.
    n_env = max(5, 2 * int(round(envelope_rate * n_samples / sample_rate / 2)) + 1)
    analytic = np.full(n_bins, 2.0)
    analytic[0] = 0.0  # no DC (see _envelopes)
    if n_samples % 2 == 0:
        analytic[-1] = 1.0

    by_size: dict[int, list[int]] = {}
    spans = []
    for k, response in enumerate(bank.responses):
        nonzero = np.flatnonzero(response)
        # A clip too short for a low channel leaves it no bins: one zero-weight bin keeps it finite.
        first, width = (0, 1)
        if nonzero.size:
            first, width = int(nonzero[0]), int(nonzero[-1] - nonzero[0]) + 1
        spans.append((first, width))
        size = 1 << int(np.ceil(np.log2(max(width, n_env))))
        by_size.setdefault(size, []).append(k)

    groups = []
    for size, channels in sorted(by_size.items()):
        bins = np.full((len(channels), size), n_bins, dtype=np.int64)
        weights = np.zeros((len(channels), size))
        for row, k in enumerate(channels):
            first, width = spans[k]
            idx = np.arange(first, first + width)
            bins[row, :width] = idx
            weights[row, :width] = bank.responses[k, idx] * analytic[idx] * (size / n_samples)
        groups.append(
            _EnvelopeGroup(
                torch.tensor(channels),
                torch.from_numpy(bins),
                torch.from_numpy(weights.astype(np.float32)),
                size,
            )
        )
    order = torch.cat([g.channels for g in groups])
    unsort = torch.empty_like(order)
    unsort[order] = torch.arange(order.numel())

    fade = scipy.signal.windows.tukey(n_samples, taper, sym=False)
    # Normalised by the fade's mean square, so the energy is that of the unfaded clip.
    power = (bank.responses**2 * analytic / n_samples**2).T / np.mean(fade**2)
    time_weights = scipy.signal.windows.tukey(n_env, min(1.0, 2.0 * taper), sym=False)
    mod_freqs = np.arange(n_env // 2 + 1) * (sample_rate / n_samples)
    mod = np.zeros((len(mod_centres), mod_freqs.size))
    with np.errstate(divide="ignore"):
        octaves = np.log2(mod_freqs[None, 1:] / np.asarray(mod_centres)[:, None])
    inside = np.abs(octaves * bands_per_octave) < 1.0
    # Squared half-cosines in log frequency, neighbours power-complementary; the factor 2 counts
    # the negative frequencies of the real envelope.
    mod[:, 1:] = np.where(inside, 2.0 * np.cos(np.pi / 2 * octaves * bands_per_octave) ** 2, 0.0)
    return _Plan(
        tuple(groups),
        unsort,
        torch.from_numpy(fade.astype(np.float32)),
        torch.from_numpy(power.astype(np.float32)),
        n_env,
        torch.from_numpy((time_weights / time_weights.sum()).astype(np.float32)),
        torch.from_numpy(mod.astype(np.float32)),
    )


class SoundTextures:
    """Batched McDermott–Simoncelli texture statistics of short sound clips.

    ``SoundTextures(sample_rate)(clips)`` maps float clips ``(batch, n_samples)`` in [-1, 1] (numpy
    or torch) to float32 numpy features ``(batch, dim)``. ``dim`` depends on the options, not on
    the clip length; filters are built once per clip length and cached. ``feature_names`` names
    every column and ``slices`` maps each statistic group to its columns.

    Options: ``stats`` (groups to include, from :data:`STATISTICS`), ``n_filters`` (band-pass
    filters; two more channels are the low- and high-pass), ``low_hz``/``high_hz`` (filterbank
    range, capped at Nyquist), ``envelope_rate`` (Hz), ``compression`` (envelope exponent),
    ``gate_db``/``gate_width_db`` (absolute level gate, dBFS re a full-scale sine),
    ``gate_relative_db`` (gate below the loudest channel; ``None`` disables), ``corr_offsets``
    (channel distances of envelope correlations),
    ``mod_low_hz``/``mod_high_hz``/``mod_bands_per_octave`` (modulation band centres),
    ``taper`` (faded fraction of the clip; 0 keeps the clip circular).
    """

    def __init__(
        self,
        sample_rate: int,
        *,
        stats: Sequence[str] = STATISTICS,
        n_filters: int = 30,
        low_hz: float = 20.0,
        high_hz: float = 10_000.0,
        envelope_rate: float = 400.0,
        compression: float = 0.3,
        gate_db: float = -45.0,
        gate_width_db: float = 10.0,
        gate_relative_db: float | None = 30.0,
        corr_offsets: Sequence[int] = TOOLBOX_CORR_OFFSETS,
        mod_low_hz: float = 20.0,
        mod_high_hz: float = 200.0,
        mod_bands_per_octave: float = 1.0,
        taper: float = 0.2,
    ) -> None:
        unknown = sorted(set(stats) - set(STATISTICS))
        if unknown or not stats:
            raise UserError(
                f"unknown or empty texture statistics {unknown}; choose from"
                f" {', '.join(STATISTICS)}"
            )
        if sample_rate <= 0 or envelope_rate <= 0 or compression <= 0 or gate_width_db <= 0:
            raise UserError(
                "sample_rate, envelope_rate, compression and gate_width_db must be positive"
            )
        if not 0.0 <= taper <= 0.5:
            raise UserError(f"taper is the faded fraction of a clip, in [0, 0.5]; got {taper}")
        if not 0 < mod_low_hz <= mod_high_hz or mod_bands_per_octave <= 0:
            raise UserError(
                f"modulation bands need 0 < mod_low_hz <= mod_high_hz and mod_bands_per_octave > 0,"
                f" got {mod_low_hz}, {mod_high_hz}, {mod_bands_per_octave}"
            )
        self.sample_rate = int(sample_rate)
        self.stats = tuple(s for s in STATISTICS if s in set(stats))
        self.n_filters = int(n_filters)
        self.low_hz, self.high_hz = float(low_hz), float(high_hz)
        self.envelope_rate = float(envelope_rate)
        self.compression = float(compression)
        self.taper = float(taper)
        self.gate_db, self.gate_width_db = float(gate_db), float(gate_width_db)
        self.gate_relative_db = None if gate_relative_db is None else float(gate_relative_db)
        self.centres_hz = channel_centres(self.sample_rate, self.n_filters, low_hz, high_hz)
        self.n_channels = int(self.centres_hz.size)
        offsets = sorted({int(o) for o in corr_offsets if 0 < int(o) < self.n_channels})
        self.corr_offsets = tuple(offsets)
        self._pair_a = torch.tensor(
            [k for o in offsets for k in range(self.n_channels - o)], dtype=torch.long
        )
        self._pair_b = torch.tensor(
            [k + o for o in offsets for k in range(self.n_channels - o)], dtype=torch.long
        )
        self.mod_centres_hz = _modulation_centres(mod_low_hz, mod_high_hz, mod_bands_per_octave)
        self.mod_bands_per_octave = float(mod_bands_per_octave)
        self.feature_names = self._names()
        self.dim = len(self.feature_names)
        self.slices = {}
        for name in self.stats:
            cols = [i for i, n in enumerate(self.feature_names) if n.startswith(name + "[")]
            self.slices[name] = slice(cols[0], cols[-1] + 1)
        self._device_plans: dict[tuple[int, torch.device], _Plan] = {}

    def _names(self) -> list[str]:
        names: list[str] = []
        channels = range(self.n_channels)
        for stat in self.stats:
            if stat == "env_corr":
                names += [
                    f"env_corr[{a},{b}]"
                    for a, b in zip(self._pair_a.tolist(), self._pair_b.tolist(), strict=True)
                ]
            elif stat == "mod_power":
                names += [
                    f"mod_power[{k},{fc:.3g}Hz]" for k in channels for fc in self.mod_centres_hz
                ]
            else:
                names += [f"{stat}[{k}]" for k in channels]
        return names

    def _plan(self, n_samples: int, device: torch.device = _CPU) -> _Plan:
        """The plan of clips of ``n_samples``, its tensors on ``device``."""
        key = (n_samples, device)
        if key not in self._device_plans:
            self._device_plans[key] = self._cpu_plan(n_samples).to(device)
        return self._device_plans[key]

    def _cpu_plan(self, n_samples: int) -> _Plan:
        return _plan(
            self.sample_rate,
            n_samples,
            self.n_filters,
            self.low_hz,
            self.high_hz,
            self.envelope_rate,
            tuple(float(f) for f in self.mod_centres_hz),
            self.mod_bands_per_octave,
            self.taper,
        )

    def __call__(self, clips: ArrayLike) -> np.ndarray:
        """Texture statistics ``(batch, dim)`` of float clips ``(batch, n_samples)``."""
        return self.features(as_clip_batch(clips)).numpy()

    def features(self, clips: torch.Tensor) -> torch.Tensor:
        """Texture statistics ``(batch, dim)``, float32, of a tensor of clips, computed on its
        device (a GPU's, when the clips are there)."""
        batch = as_clip_batch(clips, clips.device)
        with torch.no_grad():
            return self._features(batch)

    def envelopes(self, clips: ArrayLike) -> np.ndarray:
        """Compressed cochlear envelopes ``(batch, n_channels, n_env)`` at about
        ``envelope_rate`` Hz, faded at the ends like the clip: what the statistics are computed
        from, before their time weighting (for plots and checks)."""
        batch = as_clip_batch(clips)
        with torch.inference_mode():
            return self._envelopes(batch)[1].numpy()

    def _envelopes(self, batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Subband mean squares ``(batch, channels)`` and envelopes ``(batch, channels, n_env)``."""
        plan = self._plan(batch.shape[1], batch.device)
        n_clips = batch.shape[0]
        # DC is inaudible, and ALE's output is unipolar: its large offset, faded by the taper,
        # would turn into a low-frequency bump, so it goes before the fade.
        centred = batch - batch.mean(dim=1, keepdim=True)
        spectrum = torch.fft.rfft(centred * plan.taper, dim=1)
        power = (spectrum.real**2 + spectrum.imag**2) @ plan.power_weights
        padded = torch.cat([spectrum, spectrum.new_zeros(n_clips, 1)], dim=1)
        n_keep = plan.n_env // 2 + 1
        parts = []
        for group in plan.groups:
            band = padded[:, group.bins] * group.weights
            envelope = torch.fft.ifft(band, dim=-1).abs().pow(self.compression)
            parts.append(torch.fft.rfft(envelope, dim=-1)[..., :n_keep] * (plan.n_env / group.size))
        env_spectrum = torch.cat(parts, dim=1)[:, plan.unsort]
        return power, torch.fft.irfft(env_spectrum, n=plan.n_env, dim=-1)

    def _features(self, batch: torch.Tensor) -> torch.Tensor:
        n_clips = batch.shape[0]
        plan = self._plan(batch.shape[1], batch.device)
        power, env = self._envelopes(batch)
        level_db = 10.0 * torch.log10(2.0 * power + _TINY)
        gate = ((level_db - self.gate_db) / self.gate_width_db + 1.0).clamp(0.0, 1.0)
        if self.gate_relative_db is not None:
            loudest = level_db.max(dim=1, keepdim=True).values
            relative = level_db - (loudest - self.gate_relative_db)
            gate = torch.minimum(gate, (relative / self.gate_width_db + 1.0).clamp(0.0, 1.0))
        weights = plan.time_weights
        mean = env @ weights
        dev = env - mean[..., None]
        dev2 = dev * dev
        var = dev2 @ weights
        floor_var = (_RELATIVE_STD_FLOOR * mean) ** 2 + _TINY
        reg_var = var + floor_var

        out = []
        for stat in self.stats:
            if stat == "energy":
                floor = 10.0 ** ((self.gate_db - self.gate_width_db) / 10.0)
                out.append(torch.log10(2.0 * power + floor))
            elif stat == "env_mean":
                out.append(gate * mean)
            elif stat == "env_cv":
                out.append(gate * var.sqrt() / (mean + 1e-12))
            elif stat == "env_skew":
                out.append(gate * ((dev2 * dev) @ weights) / reg_var.pow(1.5))
            elif stat == "env_kurtosis":
                out.append(gate * ((dev2 * dev2) @ weights) / reg_var.pow(2))
            elif stat == "env_corr":
                a, b = self._pair_a.to(batch.device), self._pair_b.to(batch.device)
                cov = (dev[:, a] * dev[:, b]) @ weights
                out.append(cov * (gate[:, a] * gate[:, b] / (reg_var[:, a] * reg_var[:, b])).sqrt())
            else:
                # Band powers of the windowed envelope over its total power (Parseval), so the
                # bands share the envelope's variance; the floor keeps a flat envelope's rounding
                # noise from reading as modulation.
                windowed = torch.fft.rfft(dev * weights, dim=-1)
                band = (windowed.real**2 + windowed.imag**2) @ plan.mod_weights.T
                total = plan.n_env * (dev2 @ weights**2 + floor_var * (weights**2).sum())
                out.append((gate[..., None] * band / total[..., None]).reshape(n_clips, -1))
        return torch.cat(out, dim=1).to(torch.float32)
