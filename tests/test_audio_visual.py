"""See, Hear, Explore's audio-visual association: the discriminator, its pairs, its reward."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from test_aep import SPEC, action_sounds

from noisy_agents.audio import PeakSpectrum
from noisy_agents.rewards import Transitions, make_reward, random_transitions
from noisy_agents.rewards.baselines.audio_visual import PROBABILITY_RANGE, other_rows

CPU = torch.device("cpu")
SMALL = {"init_steps": 128, "feature_dim": 64, "hidden_dim": 64, "learning_rate": 1e-3}


def heard_batch(rng: np.random.Generator, n: int = 256, swap: bool = False) -> Transitions:
    """Random frames (they say nothing about the sound) and actions; action 0 is silent, 1 a
    tone, 2 a noise burst, or with ``swap`` 1 the noise and 2 the tone: a new pairing."""
    actions = rng.integers(0, 3, n)
    heard = np.where(actions == 0, 0, 3 - actions) if swap else actions
    images = torch.from_numpy(rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8))
    return Transitions(
        observations=images,
        actions=torch.from_numpy(actions),
        next_observations=images,
        sounds=torch.from_numpy(action_sounds(heard, rng)),
        num_envs=8,
        observation_sounds=torch.zeros(n, 2048),
    )


def association_accuracy(module, batch: Transitions) -> float:
    """How often the discriminator says yes to each row's own clip and no to another row's
    clip of another kind of sound (the silent, tone and noise clips differ)."""
    rows = torch.arange(len(batch))
    visual, actions, audio = module._inputs(batch, rows)
    discriminator = module.networks["discriminator"]
    kinds = torch.as_tensor(
        np.select([batch.sounds.std(1) == 0, batch.sounds.abs().amax(1) > 0.49], [0, 1], 2)
    )
    other = torch.roll(rows, 1)
    differ = kinds != kinds[other]
    with torch.no_grad():
        own = discriminator(visual, actions, audio) > 0
        foreign = discriminator(visual, actions, audio[other]) > 0
    return 0.5 * (own.float().mean().item() + (~foreign[differ]).float().mean().item())


@pytest.mark.parametrize(
    ("audio_features", "updates", "accuracy", "falls_to", "novelty"),
    [
        ("fft", 12, 0.8, 0.5, 3.0),
        # The ~500 standardised texture statistics are slower to learn from (measured: accuracy
        # 0.57 after 8 updates, 0.87 after 32), and 10x costlier to compute.
        pytest.param("textures", 16, 0.55, 0.8, 1.5, marks=pytest.mark.slow),
    ],
)
def test_the_discriminator_learns_which_sound_follows_which_action(
    audio_features, updates, accuracy, falls_to, novelty
):
    rng = np.random.default_rng(0)
    module = make_reward("audio-visual", SPEC, CPU, seed=0, audio_features=audio_features, **SMALL)
    module.update(heard_batch(rng))  # the warm-up: frame statistics only
    assert not module.warming_up
    probe = heard_batch(rng)
    first_reward = module.compute(probe).mean().item()
    for _ in range(updates):
        module.update(heard_batch(rng))
    assert association_accuracy(module, heard_batch(rng)) > accuracy  # chance is 0.5
    # The known pairing stops being surprising; a new one (the tone after action 2) is.
    known = module.compute(probe).mean().item()
    novel = module.compute(heard_batch(rng, swap=True)).mean().item()
    assert known < falls_to * first_reward
    assert novel > novelty * known
    low, high = PROBABILITY_RANGE
    assert -np.log(high) <= known and novel <= -np.log(low)


def test_shuffled_pairs_are_never_a_transitions_own_sound():
    generator = torch.Generator().manual_seed(0)
    for n in (2, 3, 7, 256):
        for _ in range(50):
            partner = other_rows(n, generator)
            assert sorted(partner.tolist()) == list(range(n))
            assert (partner != torch.arange(n)).all()


def test_a_checkpoint_restores_the_module_exactly():
    batch, spec = random_transitions("Frostbite", 64, num_envs=4)
    options = {"init_steps": 64, "feature_dim": 32, "hidden_dim": 32}
    module = make_reward("audio-visual", spec, CPU, seed=1, **options)
    module.update(batch)
    module.update(batch)
    buffer = io.BytesIO()  # through a file's bytes, as a checkpoint: no tensor is shared
    torch.save(module.state_dict(), buffer)
    buffer.seek(0)
    restored = make_reward("audio-visual", spec, CPU, seed=7, **options)
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    assert torch.equal(restored.compute(batch), module.compute(batch))
    assert restored.update(batch) == module.update(batch)
    for mine, theirs in zip(
        module.networks.parameters(), restored.networks.parameters(), strict=True
    ):
        assert torch.equal(mine, theirs)


def test_peak_spectrum_is_the_references_max_pooled_fft():
    """The reference's get_audio_features on an int16 clip, written out with numpy."""
    rng = np.random.default_rng(4)
    clips = np.round(rng.uniform(-0.5, 0.5, (3, 2048)) * 128) / 128
    features = PeakSpectrum(31_400)(clips.astype(np.float32))
    for clip, feature in zip(clips, features, strict=True):
        fft = np.fft.rfft(clip * 32_768, norm="ortho")
        group = len(fft) // 512
        expected = np.abs(fft[1 : 512 * group + 1]).reshape(512, group).max(1) / 50_000
        np.testing.assert_allclose(feature, expected, rtol=1e-4, atol=1e-5)
