"""Auditory Event Prediction: phase 1 clustering, K-means, phase 2 event classifier."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from rollouts import TinyHearingEnv, tiny_config
from scipy.io import wavfile

from noisy_agents.agent.trainer import Trainer
from noisy_agents.cli import main
from noisy_agents.config import TrainConfig
from noisy_agents.envs.atari import ATARI_SAMPLE_RATE
from noisy_agents.errors import UserError
from noisy_agents.resolution import create_run, resolve_config
from noisy_agents.rewards import (
    EnvSpec,
    Transitions,
    check_reward_options,
    make_reward,
    random_transitions,
    reward_options,
)
from noisy_agents.rewards.aep.clusters import NoveltyCollection
from noisy_agents.rewards.aep.method import COLLECT, PREDICT, AEPFamily, AEPOptions, DeafPhaseError
from noisy_agents.runs import RunDirectory

CPU = torch.device("cpu")
SPEC = EnvSpec(
    observation_shape=(4, 84, 84), num_actions=3, sound_samples=2048, sample_rate=ATARI_SAMPLE_RATE
)


def action_sounds(actions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Action 0 is silent, action 1 a 440 Hz tone, action 2 a noise burst (8-bit quantised)."""
    t = np.arange(2048) / ATARI_SAMPLE_RATE
    tone = 0.5 * np.sin(2 * np.pi * 440 * t)
    clips = np.zeros((len(actions), 2048))
    clips[actions == 1] = tone
    clips[actions == 2] = rng.uniform(-0.5, 0.5, ((actions == 2).sum(), 2048))
    return (np.round(clips * 128) / 128).astype(np.float32)


def synthetic_batch(rng: np.random.Generator, n: int = 128) -> Transitions:
    actions = rng.integers(0, 3, n)
    # One image for all: the next event depends on the action alone.
    images = torch.full((n, 4, 84, 84), 100, dtype=torch.uint8)
    return Transitions(
        observations=images,
        actions=torch.from_numpy(actions),
        next_observations=images,
        sounds=torch.from_numpy(action_sounds(actions, rng)),
        num_envs=8,
        observation_sounds=torch.zeros(n, 2048),
    )


@pytest.mark.slow
def test_classifier_learns_events_caused_by_actions_and_its_reward_falls():
    rng = np.random.default_rng(0)
    aep = make_reward(
        "aep",
        SPEC,
        CPU,
        seed=0,
        collect_steps=256,
        max_events=3,
        epochs=4,
        minibatches=2,
        learning_rate=1e-2,
        encoder_dim=32,
        hidden_dim=32,
    )
    for _ in range(2):
        batch = synthetic_batch(rng)
        novelty = aep.compute(batch)
        assert novelty.shape == (128,) and novelty.dtype == torch.float32
        aep.update(batch)
    assert aep.metrics() == {"phase": float(PREDICT), "n_events": 3.0}
    first_reward = aep.compute(synthetic_batch(rng)).mean().item()
    rewards, accuracy = [], 0.0
    for _ in range(6):
        batch = synthetic_batch(rng)
        rewards.append(aep.compute(batch).mean().item())
        accuracy = aep.update(batch)["accuracy"]
    assert accuracy > 0.95
    assert rewards[-1] < 0.2 * first_reward


def test_novelty_is_high_for_a_new_sound_and_low_for_a_known_one():
    rng = np.random.default_rng(1)
    novelty = make_reward("sound-novelty", SPEC, CPU, seed=0)
    silent_and_tone = synthetic_batch(rng)
    keep = silent_and_tone.actions < 2
    known = Transitions(
        silent_and_tone.observations[keep],
        silent_and_tone.actions[keep],
        silent_and_tone.next_observations[keep],
        silent_and_tone.sounds[keep],
        8,
        silent_and_tone.observation_sounds[keep],
    )
    for _ in range(3):
        novelty.compute(known)
        novelty.update(known)
    familiar = novelty.compute(known).mean().item()
    noise_actions = np.full(16, 2)
    noise = Transitions(
        known.observations[:16],
        torch.from_numpy(noise_actions),
        known.observations[:16],
        torch.from_numpy(action_sounds(noise_actions, rng)),
        8,
        torch.zeros(16, 2048),
    )
    new = novelty.compute(noise)
    assert new[0].item() > 5 * max(familiar, 1e-3)
    assert novelty.metrics()["phase"] == COLLECT  # sound-novelty never switches


@pytest.fixture(scope="module")
def frostbite_batches() -> list[Transitions]:
    """Three consecutive-seed batches of 4 envs x 256 random steps of Frostbite."""
    return [random_transitions("Frostbite", 256, seed=seed, num_envs=4)[0] for seed in range(3)]


@pytest.mark.slow
def test_phase_switch_and_kmeans_on_real_game_clips(frostbite_batches, tmp_path):
    spec = EnvSpec((4, 84, 84), 18, 2048, ATARI_SAMPLE_RATE)
    aep = make_reward("aep", spec, CPU, seed=0, collect_steps=2048, encoder_dim=32, hidden_dim=32)
    for batch in frostbite_batches[:2]:
        aep.compute(batch)
        aep.update(batch)
    metrics = aep.metrics()
    assert metrics["phase"] == PREDICT
    assert 2 <= metrics["n_events"] <= 16
    batch = frostbite_batches[2]
    rewards = aep.compute(batch)
    assert torch.isfinite(rewards).all() and rewards.mean() > 0
    # Silence is one class of its own: every silent clip gets it, and no clearly audible clip
    # does (faint clips, below -30 dBFS RMS, may join it: the features gate quiet channels).
    labels = batch.derived["aep/targets"]
    level = batch.sounds.std(dim=1)  # a constant level is silence: the features drop DC
    silent = level == 0
    assert silent.any() and (~silent).any()
    silence_class = labels[silent].unique()
    assert len(silence_class) == 1
    assert not (labels[level > 10 ** (-30 / 20)] == silence_class).any()
    aep.save_artifacts(tmp_path)
    centres = np.load(tmp_path / "centres.npy")
    assert centres.shape == (metrics["n_events"], aep.sound_features.dim)
    assert (tmp_path / "examples.npz").exists()
    # A few clips per class as WAV files at the game's rate, the very samples it heard.
    clips = sorted((tmp_path / "clips").glob("*.wav"))
    heard = {int(path.stem.split("_")[1]) for path in clips}
    assert heard == set(labels.unique().tolist()) and len(clips) <= 3 * len(heard)
    rate, pcm = wavfile.read(clips[0])
    event, index = (int(part) for part in clips[0].stem.split("_")[1:])
    original = aep.target.examples[event][index][1]
    assert rate == ATARI_SAMPLE_RATE and pcm.dtype == np.int16 and pcm.shape == original.shape
    np.testing.assert_allclose(pcm / 32767, original, atol=1 / 32767)


def test_state_dict_round_trip_through_a_weights_only_checkpoint(frostbite_batches, tmp_path):
    spec = EnvSpec((4, 84, 84), 18, 2048, ATARI_SAMPLE_RATE)
    aep = make_reward("aep", spec, CPU, seed=0, collect_steps=1024, encoder_dim=32, hidden_dim=32)
    aep.compute(frostbite_batches[0])
    aep.update(frostbite_batches[0])
    torch.save(aep.state_dict(), tmp_path / "aep.pt")
    restored = make_reward(
        "aep", spec, CPU, seed=5, collect_steps=1024, encoder_dim=32, hidden_dim=32
    )
    restored.load_state_dict(torch.load(tmp_path / "aep.pt", weights_only=True))
    batch = frostbite_batches[1]
    torch.testing.assert_close(aep.compute(batch), restored.compute(batch))


def test_a_bfloat16_classifier_rewards_as_a_float32_one_does(frostbite_batches):
    """The same phase 1 (float32 sound features), the same event classes, then a classifier
    under bfloat16 autocast whose rewards agree with the float32 one's."""
    spec = EnvSpec((4, 84, 84), 18, 2048, ATARI_SAMPLE_RATE)
    modules = [
        make_reward(
            "aep", spec, CPU, 0, collect_steps=1024, encoder_dim=32, hidden_dim=32, precision=p
        )
        for p in ("float32", "bfloat16")
    ]

    def fresh(batch: Transitions) -> Transitions:  # without another module's caches
        return dataclasses.replace(batch, derived={}, _frames={})

    for module in modules:
        for batch in frostbite_batches[:2]:
            module.compute(fresh(batch))
            module.update(fresh(batch))
    assert modules[0].metrics() == modules[1].metrics()
    assert torch.equal(modules[0].target.event_centres, modules[1].target.event_centres)
    rewards = [m.compute(fresh(frostbite_batches[2])) for m in modules]
    assert rewards[1].dtype == torch.float32
    assert torch.corrcoef(torch.stack(rewards))[0, 1] > 0.99
    assert (rewards[1] - rewards[0]).abs().mean() < 0.03 * rewards[0].abs().mean()
    assert not torch.equal(*rewards)


def test_random_collection_acts_at_random_in_phase_one_only_and_warms_up_nothing():
    rng = np.random.default_rng(2)
    module = make_reward("aep-random-collection", SPEC, CPU, seed=0, collect_steps=128)
    assert module.acting_randomly and not module.warming_up
    batch = synthetic_batch(rng)
    module.compute(batch)
    module.update(batch)
    assert module.metrics()["phase"] == PREDICT and not module.acting_randomly
    aep = make_reward("aep", SPEC, CPU)
    assert not aep.acting_randomly and not aep.warming_up


class SilentRoom(TinyHearingEnv):
    """Images that change with every step and never a sound: a phase 1 that hears nothing."""

    def _obs(self) -> dict[str, np.ndarray]:
        image = np.full((4, 84, 84), self.t % 256, dtype=np.uint8)
        return {"image": image, "sound": np.zeros(64, dtype=np.float32)}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 50, {}


@pytest.mark.parametrize("method", ["aep", "aep-random-collection", "sound-regression"])
def test_aep_refuses_to_go_on_deaf_after_a_silent_phase_one(tmp_path, method):
    """One event class would make the reward 0 for the rest of the run: the run stops at the
    end of phase 1 with one error line, and keeps its last checkpoint."""
    envs = SyncVectorEnv(
        [lambda: gym.wrappers.RecordEpisodeStatistics(SilentRoom())] * 2,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    config = tiny_config(tmp_path, method=method, steps=256, checkpoint_every=1)
    config.reward_options = {"collect_steps": 128, "encoder_dim": 32, "hidden_dim": 32}
    run = create_run(config.run_dir, config)
    with pytest.raises(DeafPhaseError, match=r"heard 1 distinct sound\(s\) in its 128 phase-1"):
        Trainer(config, run, envs=envs).train()
    assert issubclass(DeafPhaseError, UserError)  # the command line prints it as one line
    assert int(run.load_checkpoint()["update"]) == 1  # the update before the switch


def test_a_phase_one_that_hears_two_sounds_goes_on():
    rng = np.random.default_rng(3)
    module = make_reward("aep", SPEC, CPU, seed=0, collect_steps=128)
    batch = synthetic_batch(rng)
    module.compute(batch)
    module.update(batch)
    assert module.metrics() == {"phase": PREDICT, "n_events": 3.0}


# ------------------------------------------------------------------ the family's parts
#: What each method's parts read: phase 1's clustering; phase 2's budget and network; the
#: event classes' count.
CLUSTERING = {"novelty_threshold", "max_clusters", "max_collected", "features"}
PHASE_TWO = {"collect_steps", "patience_steps", "encoder_dim", "hidden_dim", "learning_rate"}
PHASE_TWO |= {"epochs", "minibatches", "precision"}
EVENT_CLASSES = {"max_events", "event_count"}


def test_each_method_of_the_family_takes_the_options_of_its_parts_and_no_other():
    assert set(reward_options("aep")) == CLUSTERING | PHASE_TWO | EVENT_CLASSES
    assert set(reward_options("aep-random-collection")) == CLUSTERING | PHASE_TWO | EVENT_CLASSES
    assert set(reward_options("sound-regression")) == CLUSTERING | PHASE_TWO
    assert set(reward_options("sound-novelty")) == CLUSTERING


@pytest.mark.parametrize(
    ("method", "unused"),
    [("sound-regression", "max_events"), ("sound-novelty", "collect_steps")],
)
def test_an_ablation_refuses_an_option_it_does_not_use(method, unused, capsys):
    with pytest.raises(UserError, match=f"method '{method}' has no option {unused}; its opt"):
        make_reward(method, SPEC, CPU, **{unused: 4})
    assert main(["train", "--method", method, "--help-options"]) == 0
    listed = capsys.readouterr().out
    assert "novelty_threshold" in listed and unused not in listed


def test_a_method_whose_options_are_not_its_parts_options_is_refused():
    with pytest.raises(TypeError, match="Options must hold its parts' options and no other"):

        class NoveltyWithABudget(AEPFamily):  # would accept AEP's options, using phase 1's
            Options = AEPOptions
            phase_one = NoveltyCollection
            phase_two = None


@pytest.mark.parametrize("method", ["sound-regression", "sound-novelty"])
def test_an_ablation_run_from_before_the_split_loads_and_resumes(method, tmp_path):
    """Until the family was split into parts, every method saved all of AEP's options in its
    config.json and checkpoints; such a run still resolves to the options it now takes, and
    resumes from its checkpoint."""
    config = tiny_config(tmp_path, method=method, steps=128, checkpoint_every=1)
    run = create_run(config.run_dir, config)
    Trainer(config, run).train()
    saved = resolve_config(config).to_dict()
    older = {**saved, "reward_options": {**AEPOptions.defaults(), **saved["reward_options"]}}
    assert older["reward_options"] != saved["reward_options"]
    run.config_path.write_text(json.dumps(older))
    state = torch.load(run.checkpoints / "update_000001.pt", weights_only=False)
    torch.save({**state, "config": older}, run.latest_checkpoint)
    (run.checkpoints / "update_000002.pt").unlink()

    loaded = TrainConfig.load(run.config_path)  # as saved; resolving maps it to today's options
    assert resolve_config(loaded).reward_options == saved["reward_options"]
    with pytest.raises(UserError, match="has no option"):  # a new run asking for them
        check_reward_options(method, older["reward_options"])
    resumed = Trainer(loaded, RunDirectory.open(run.path), resume=True)
    assert resumed.update == 1
    resumed.train()
    assert resumed.global_step == 128
