"""Sound features (textures, log spectrum, standardizer) on synthetic and real game audio."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import torch

from noisy_agents.audio import (
    STATISTICS,
    LogSpectrum,
    RunningStandardizer,
    SoundTextures,
    make_sound_features,
)
from noisy_agents.audio.filterbank import cochlear_filterbank
from noisy_agents.errors import UserError

ATARI_RATE = 31_400
ATARI_CLIP = 2048
# (sample rate, clip length): Atari's 65 ms clip and the physics world's ~50 ms clips.
RATES = [(ATARI_RATE, ATARI_CLIP), (22_050, 1102), (44_100, 2205)]


def _tone(freq: float, rate: int = ATARI_RATE, n: int = ATARI_CLIP, amp: float = 0.5) -> np.ndarray:
    return (amp * np.sin(2 * np.pi * freq * np.arange(n) / rate)).astype(np.float32)


def _synthetic_sounds(rate: int = ATARI_RATE, n: int = ATARI_CLIP) -> dict[str, np.ndarray]:
    """Clips that stress the features: steady, noisy, impulsive, quantised, clipped, silent."""
    rng = np.random.default_rng(0)
    t = np.arange(n) / rate
    clicks = np.zeros(n)
    clicks[:: n // 8] = 0.9
    click = np.zeros(n)
    click[n // 3] = 1.0
    square = 0.3 * np.sign(np.sin(2 * np.pi * 440 * t))
    burst = rng.standard_normal(n) * np.exp(-t / 0.01) * 0.5
    sounds = {
        "silence": np.zeros(n),
        "tone_440": _tone(440, rate, n),
        "tone_3000": _tone(3000, rate, n, 0.2),
        "noise": rng.standard_normal(n) * 0.2,
        "click_train": clicks,
        "one_click": click,
        "square_8bit": np.round(square * 128) / 128,
        "clipped_tone": np.clip(_tone(220, rate, n, 3.0), -1, 1),
        "chirp": 0.4 * scipy.signal.chirp(t, 200, t[-1], 6000),
        "burst": burst,
        "am_tone": _tone(1000, rate, n) * (1 + np.sin(2 * np.pi * 60 * t)) / 2,
    }
    return {k: np.asarray(v, dtype=np.float32) for k, v in sounds.items()}


def _record(game: str, frames: int = 480, seed: int = 0) -> np.ndarray:
    """Random play with ale-py directly; every 4 frames' 512-sample sound make one 2048 clip."""
    from ale_py.env import AtariEnv

    env = AtariEnv(
        game=game, obs_type="grayscale", frameskip=1, sound_obs=True, repeat_action_probability=0.0
    )
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    chunks, action = [], 0
    for frame in range(frames):
        if frame % 4 == 0:
            action = int(rng.integers(env.action_space.n))
        obs, _, terminated, truncated, _ = env.step(action)
        chunks.append(obs["sound"])
        if terminated or truncated:
            env.reset()
    env.close()
    audio = (np.concatenate(chunks).astype(np.float32) - 128.0) / 128.0
    return audio.reshape(-1, ATARI_CLIP)


@pytest.fixture(scope="module")
def game_clips() -> dict[str, np.ndarray]:
    """Distinct sounding clips from two games (8-bit, 31.4 kHz)."""
    clips = {}
    for game in ("frostbite", "assault"):
        audio = _record(game)
        audio = audio[audio.std(axis=1) > 1e-3]  # a constant level is silence too
        _, first = np.unique(audio, axis=0, return_index=True)
        clips[game] = audio[np.sort(first)]
        assert len(clips[game]) >= 10, f"{game}: too few distinct sounding clips recorded"
    return clips


@pytest.fixture(scope="module")
def textures() -> SoundTextures:
    return SoundTextures(ATARI_RATE)


# --- filterbank -----------------------------------------------------------------------------


@pytest.mark.parametrize(("rate", "n"), RATES + [(16_000, 800)])
def test_filterbank_is_power_complementary(rate: int, n: int) -> None:
    bank = cochlear_filterbank(rate, n)
    assert bank.n_channels == 32
    np.testing.assert_allclose((bank.responses**2).sum(axis=0), 1.0, atol=1e-9)
    assert bank.centres_hz[0] == pytest.approx(20.0)
    assert bank.centres_hz[-1] == pytest.approx(min(10_000.0, rate / 2))


def test_envelopes_match_full_rate_hilbert(textures: SoundTextures) -> None:
    """The small baseband inverse FFT gives the exact Hilbert envelope at its instants."""
    x = np.random.default_rng(3).standard_normal(ATARI_CLIP) * 0.1
    x -= x.mean()  # the features ignore DC; the reference would not
    bank = cochlear_filterbank(ATARI_RATE, ATARI_CLIP)
    spectrum = torch.fft.rfft(torch.tensor(x))
    padded = torch.cat([spectrum, spectrum.new_zeros(1)])
    for group in textures._plan(ATARI_CLIP).groups:
        for row, channel in enumerate(group.channels.tolist()):
            subband = np.fft.irfft(np.fft.rfft(x) * bank.responses[channel], ATARI_CLIP)
            reference = np.abs(scipy.signal.hilbert(subband))[:: ATARI_CLIP // group.size]
            band = padded[group.bins[row]] * group.weights[row].double()
            fast = torch.fft.ifft(band).abs().numpy()
            np.testing.assert_allclose(fast, reference, atol=1e-6 * reference.max() + 1e-12)


def test_envelopes_and_modulation_power_mean_what_they_say(textures: SoundTextures) -> None:
    t = np.arange(ATARI_CLIP) / ATARI_RATE
    # Whole numbers of cycles per clip, so nothing depends on where the clip cuts the waveform:
    # a 997 Hz carrier, a 61.3 Hz modulation.
    carrier, rate = 65 * ATARI_RATE / ATARI_CLIP, 4 * ATARI_RATE / ATARI_CLIP
    steady = _tone(carrier)
    modulated = steady * (1 + np.sin(2 * np.pi * rate * t)) / 2
    env = textures.envelopes(np.stack([steady, modulated]))
    channel = int(np.argmin(np.abs(textures.centres_hz - 1000)))
    assert env.shape == (2, textures.n_channels, 27)
    middle = slice(7, 20)  # clear of the faded ends (taper 0.2, statistics window twice as wide)
    assert env[0, channel, middle].std() < 1e-3 * env[0, channel, middle].mean()
    assert env[1, channel, middle].std() > 0.1 * env[1, channel, middle].mean()
    mod = textures([modulated])[0, textures.slices["mod_power"]].reshape(textures.n_channels, -1)
    assert textures.mod_centres_hz[mod[channel].argmax()] == 50.0
    # The fade's edges give a steady tone some modulation power too, but much less.
    steady_mod = textures([steady])[0, textures.slices["mod_power"]].reshape(mod.shape)
    assert mod[channel, 2] > 4 * steady_mod[channel, 2]


# --- contract: shapes, types, rates, batching ---------------------------------------------------


@pytest.mark.parametrize("kind", ["textures", "spectrum"])
@pytest.mark.parametrize(("rate", "n"), RATES)
def test_shape_dtype_and_batch_consistency(kind: str, rate: int, n: int) -> None:
    features = make_sound_features(kind, rate)
    clips = np.stack(list(_synthetic_sounds(rate, n).values()))
    batched = features(clips)
    assert batched.shape == (len(clips), features.dim) and batched.dtype == np.float32
    assert np.isfinite(batched).all()
    one_by_one = np.concatenate([features(c[None]) for c in clips])
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-4, atol=1e-4)
    from_torch = features(torch.from_numpy(clips.astype(np.float64)))
    np.testing.assert_allclose(batched, from_torch, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kind", ["textures", "spectrum"])
def test_features_of_a_tensor_stay_on_its_device_and_can_be_trained_on(kind: str) -> None:
    """``features`` is what the reward modules call with clips on the run's device; its result
    feeds networks that learn, so it must not be an inference-mode tensor."""
    features = make_sound_features(kind, 16_000)
    clips = torch.from_numpy(np.stack(list(_synthetic_sounds(16_000, 1024).values())))
    on_device = features.features(clips)
    assert on_device.device == clips.device and on_device.dtype == torch.float32
    np.testing.assert_array_equal(on_device.numpy(), features(clips.numpy()))
    layer = torch.nn.Linear(features.dim, 1)
    layer(on_device).sum().backward()
    assert layer.weight.grad is not None


def test_dim_depends_on_options_not_rate_or_length() -> None:
    dims = {SoundTextures(rate).dim for rate, _ in RATES}
    assert dims == {477}
    layout = SoundTextures(ATARI_RATE).slices
    assert [layout[s].stop - layout[s].start for s in STATISTICS] == [32, 32, 32, 32, 32, 189, 128]
    short = SoundTextures(ATARI_RATE)(np.stack([_tone(500, n=512), _tone(500, n=512)]))
    assert short.shape == (2, 477) and np.isfinite(short).all()
    assert LogSpectrum(22_050, n_bands=40).dim == 40


def test_options_choose_statistics_and_filters() -> None:
    small = SoundTextures(ATARI_RATE, stats=("energy", "env_corr"), n_filters=14, corr_offsets=(1,))
    assert small.dim == 16 + 15
    assert small(_synthetic_sounds()["noise"][None]).shape == (1, small.dim)
    assert small.feature_names[16] == "env_corr[0,1]"
    with pytest.raises(UserError, match="env_mean"):
        SoundTextures(ATARI_RATE, stats=("loudness",))


def test_make_sound_features_errors() -> None:
    with pytest.raises(UserError, match="valid kinds: fft, spectrum, textures"):
        make_sound_features("mfcc", ATARI_RATE)
    with pytest.raises(UserError, match="bad option"):
        make_sound_features("textures", ATARI_RATE, n_filter=30)
    assert isinstance(make_sound_features("spectrum", 22_050), LogSpectrum)


def test_rejects_wrong_shape(textures: SoundTextures) -> None:
    with pytest.raises(ValueError, match="batch, n_samples"):
        textures(np.zeros(2048, dtype=np.float32))


# --- robustness and meaning --------------------------------------------------------------------


@pytest.mark.parametrize(("rate", "n"), RATES)
def test_tone_excites_nearest_channel(rate: int, n: int) -> None:
    features = SoundTextures(rate)
    centres = features.centres_hz
    channels = [3, 8, 14, 20, 26]
    # Tones on exact bins, near the chosen channels' centres, so leakage does not blur the test.
    tones = np.stack([_tone(round(centres[c] * n / rate) * rate / n, rate, n) for c in channels])
    energy = features(tones)[:, features.slices["energy"]]
    for row, channel in enumerate(channels):
        freq = round(centres[channel] * n / rate) * rate / n
        nearest = np.argmin(np.abs(np.log(centres / freq)))
        assert energy[row].argmax() == nearest
        # -6 dBFS, less what the fade's spectral smearing moves into the neighbours
        assert energy[row, nearest] == pytest.approx(np.log10(0.25), abs=0.1)


def test_log_spectrum_tone_lands_in_its_band() -> None:
    spectrum = LogSpectrum(ATARI_RATE)
    bands = spectrum(np.stack([_tone(1000.0), np.zeros(ATARI_CLIP, np.float32)]))
    low, high = spectrum.edges_hz[bands[0].argmax()], spectrum.edges_hz[bands[0].argmax() + 1]
    assert low <= 1000.0 <= high
    assert np.all(bands[1] == pytest.approx(-6.0))  # silence: the -60 dB floor


def test_robust_inputs_are_finite_and_silence_is_distinct(textures: SoundTextures) -> None:
    sounds = _synthetic_sounds()
    feats = textures(np.stack(list(sounds.values())))
    assert np.isfinite(feats).all()
    names = list(sounds)
    silence = feats[names.index("silence")]
    energy = textures.slices["energy"]
    assert np.all(silence[energy] == pytest.approx(-5.5))
    assert np.all(silence[energy.stop :] == 0.0)
    others = np.delete(feats, names.index("silence"), axis=0)
    assert np.linalg.norm(others - silence, axis=1).min() > 1.0


@pytest.mark.parametrize("kind", ["textures", "spectrum"])
def test_dc_offset_is_ignored(kind: str) -> None:
    """ALE's output is unipolar: a sound's DC offset must not count as low-frequency energy."""
    features = make_sound_features(kind, ATARI_RATE)
    clips = np.stack(list(_synthetic_sounds().values()))
    np.testing.assert_allclose(features(clips * 0.5 + 0.5), features(clips * 0.5), atol=2e-3)


def test_loudness_is_kept_and_quiet_channels_are_gated(textures: SoundTextures) -> None:
    burst = np.roll(_synthetic_sounds()["burst"], ATARI_CLIP // 4)  # starts inside the clip
    burst = 0.9 * burst / np.abs(burst).max()
    loud, soft, faint = textures(np.stack([burst, burst * 10 ** (-10 / 20), burst * 1e-3]))
    energy, shape = textures.slices["energy"], slice(textures.slices["env_cv"].start, None)
    heard = soft[energy] > -4.0  # channels above -40 dBFS even in the soft version
    assert heard.sum() >= 5
    np.testing.assert_allclose(loud[energy][heard] - soft[energy][heard], 1.0, atol=0.02)  # 10 dB
    # Same sound 10 dB softer: where heard, its scale-invariant statistics are unchanged ...
    for stat in ("env_cv", "env_skew", "env_kurtosis"):
        np.testing.assert_allclose(
            loud[textures.slices[stat]][heard], soft[textures.slices[stat]][heard], rtol=1e-3
        )
    # ... and 60 dB down nothing is signal: they are gated to exactly zero.
    assert np.all(faint[shape] == 0.0)


def _distances(features, clips: np.ndarray, noise_db: float = -40.0):
    """Standardised distances: clip vs itself plus noise, and between all pairs of clips."""
    rng = np.random.default_rng(1)
    rms = np.sqrt((clips**2).mean(axis=1, keepdims=True))
    noise = rng.standard_normal(clips.shape).astype(np.float32)
    noisy = clips + noise * rms * 10 ** (noise_db / 20)
    clean = features(clips)
    scaler = RunningStandardizer(features.dim)
    scaler.update(clean)
    z, zn = scaler(clean), scaler(features(noisy))
    to_noisy = np.linalg.norm(z - zn, axis=1)
    pairs = np.linalg.norm(z[:, None] - z[None], axis=2)[np.triu_indices(len(z), 1)]
    return to_noisy, pairs


def test_stable_under_noise_40db_down_synthetic(textures: SoundTextures) -> None:
    sounds = _synthetic_sounds()
    del sounds["silence"]
    to_noisy, pairs = _distances(textures, np.stack(list(sounds.values())))
    assert to_noisy.max() < 0.25 * pairs.min()


def test_log_spectrum_is_less_robust_but_stable_on_average() -> None:
    """No level gate: noise fills the empty bands between harmonics, so only typical clips are
    stable; the worst case (an 8-bit square wave) moves about as far as two similar sounds."""
    sounds = _synthetic_sounds()
    del sounds["silence"]
    to_noisy, pairs = _distances(LogSpectrum(ATARI_RATE), np.stack(list(sounds.values())))
    assert np.median(to_noisy) < 0.05 * np.median(pairs)


def test_stable_under_noise_40db_down_game_audio(
    textures: SoundTextures, game_clips: dict[str, np.ndarray]
) -> None:
    clips = np.concatenate(list(game_clips.values()))
    to_noisy, pairs = _distances(textures, clips)
    assert np.median(to_noisy) < 0.1 * np.median(pairs)
    assert to_noisy.max() < 0.5 * np.median(pairs)


def test_steady_sound_clipped_at_any_phase_stays_itself(textures: SoundTextures) -> None:
    """8-bit square waves whose periods do not divide the clip, cut at random offsets: the clip
    edges (faded, not wrapped) must move the features less than a change of pitch does."""
    rng = np.random.default_rng(0)
    t = np.arange(ATARI_CLIP * 8) / ATARI_RATE
    clips, labels = [], []
    for label, freq in enumerate([173.0, 311.0, 523.0, 877.0, 1333.0]):
        wave = np.round(0.4 * (np.sign(np.sin(2 * np.pi * freq * t)) + 1) * 127) / 128
        clips += [wave[o : o + ATARI_CLIP] for o in rng.integers(0, ATARI_CLIP * 6, 6)]
        labels += [label] * 6
    feats, labels = textures(np.stack(clips)), np.array(labels)
    scaler = RunningStandardizer(textures.dim)
    scaler.update(feats)
    z = scaler(feats)
    dist = np.linalg.norm(z[:, None] - z[None], axis=2)
    same = labels[:, None] == labels[None]
    assert dist[same].max() < dist[~same].min()


def test_game_audio_features(textures: SoundTextures, game_clips: dict[str, np.ndarray]) -> None:
    feats = {game: textures(clips) for game, clips in game_clips.items()}
    for game, f in feats.items():
        assert np.isfinite(f).all(), game
        one_by_one = np.concatenate([textures(c[None]) for c in game_clips[game][:8]])
        np.testing.assert_allclose(f[:8], one_by_one, rtol=1e-4, atol=1e-4)
    # 8-bit game audio is well above the gate: some scale-invariant statistics are live.
    assert (feats["frostbite"][:, textures.slices["env_kurtosis"]] > 0).any()
    # The two games sound different: most clips are nearer their own game's mean feature.
    scaler = RunningStandardizer(textures.dim)
    scaler.update(np.concatenate(list(feats.values())))
    zf, za = scaler(feats["frostbite"]), scaler(feats["assault"])
    centres = np.stack([zf.mean(axis=0), za.mean(axis=0)])
    labels = np.concatenate([np.zeros(len(zf)), np.ones(len(za))])
    nearest = np.linalg.norm(np.concatenate([zf, za])[:, None] - centres, axis=2).argmin(axis=1)
    assert (nearest == labels).mean() > 0.8


# --- standardizer ------------------------------------------------------------------------------


def test_standardizer_chunked_equals_whole_and_standardizes() -> None:
    rng = np.random.default_rng(2)
    data = rng.standard_normal((500, 6)) * [1, 2, 3, 4, 5, 0] + [0, 1, -1, 5, 100, 7]
    whole, chunked = RunningStandardizer(6), RunningStandardizer(6)
    whole.update(data)
    for chunk in np.array_split(data, [1, 7, 100, 333]):
        chunked.update(chunk)
    chunked.update(data[:0])
    torch.testing.assert_close(whole.mean, chunked.mean)
    torch.testing.assert_close(whole.var, chunked.var)
    np.testing.assert_allclose(whole.var.numpy(), data.var(axis=0), rtol=1e-10, atol=1e-12)
    z = whole(data)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z[:, :5].mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(z[:, :5].std(0), 1, atol=1e-4)
    assert np.all(z[:, 5] == pytest.approx(0.0, abs=1e-6))  # constant feature: floored std
    assert isinstance(whole.transform(torch.from_numpy(data)), torch.Tensor)
    assert whole(data[0]).shape == (6,)
    assert np.array_equal(RunningStandardizer(6)(data), data.astype(np.float32))


def test_standardizer_state_dict_loads_with_weights_only(tmp_path) -> None:
    scaler = RunningStandardizer(4, min_std=0.1)
    scaler.update(np.random.default_rng(0).standard_normal((50, 4)))
    state = scaler.state_dict()
    assert all(isinstance(v, torch.Tensor | int | float) for v in state.values())
    torch.save(state, tmp_path / "s.pt")
    restored = RunningStandardizer(4)
    restored.load_state_dict(torch.load(tmp_path / "s.pt", weights_only=True))
    x = np.ones((3, 4), dtype=np.float32)
    np.testing.assert_array_equal(restored(x), scaler(x))
    assert restored.count == 50 and restored.min_std == 0.1
    with pytest.raises(ValueError, match="dim"):
        RunningStandardizer(5).load_state_dict(state)
