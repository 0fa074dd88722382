"""``noisy-agents sounds``: what an env's sounds mean, on real games and a synthetic env whose
sound follows one action."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from rollouts import tiny_config, train

from noisy_agents.cli import main
from noisy_agents.experiments.sounds import (
    GATE_DB,
    categorise,
    level_db,
    profile_sounds,
    record_sounds,
    record_vector_env,
)


class BeepOnAction(gym.Env):
    """Action 1 of 4 makes a 1 kHz beep in its step's clip; the others are silent. Episodes of
    50 steps, no reward: whatever the sound means, it is the action's doing."""

    metadata = {"sound_sample_rate": 16_000, "sound_clip_seconds": 0.0625}

    def __init__(self) -> None:
        self.observation_space = spaces.Dict(
            image=spaces.Box(0, 255, (4, 84, 84), np.uint8),
            sound=spaces.Box(-1.0, 1.0, (1000,), np.float32),
        )
        self.action_space = spaces.Discrete(4)
        self.t = 0
        self.beep = (0.5 * np.sin(2 * np.pi * 1000 * np.arange(1000) / 16_000)).astype(np.float32)

    def _obs(self, sound: np.ndarray) -> dict[str, np.ndarray]:
        image = self.np_random.integers(0, 255, (4, 84, 84), dtype=np.uint8)
        return {"image": image, "sound": sound}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(np.zeros(1000, dtype=np.float32)), {}

    def step(self, action):
        self.t += 1
        sound = self.beep if action == 1 else np.zeros(1000, dtype=np.float32)
        return self._obs(sound), 0.0, False, self.t >= 50, {}


def test_a_sound_caused_by_one_action_is_action_driven():
    envs = SyncVectorEnv([BeepOnAction] * 4, autoreset_mode=AutoresetMode.SAME_STEP)
    envs.reset(seed=0)
    recording = record_vector_env(envs, "beep", steps=2048)
    profile, labels, centres = profile_sounds(recording)
    assert profile.category == "action-driven", profile.reason
    assert profile.action_information > 0.5
    assert abs(profile.event_share) < 0.1
    assert 0.15 < profile.sound_fraction < 0.35  # a quarter of the actions beep
    # The beep is one class of its own, and that class follows action 1.
    beeps = [c for c in profile.classes if c.level_db > GATE_DB]
    assert len(beeps) >= 1 and all(c.top_action == 1 for c in beeps)
    assert labels.shape == recording.actions.shape and len(centres) == len(profile.classes)


@pytest.fixture(scope="module")
def mspacman():
    return profile_sounds(record_sounds("MsPacman", steps=2048))[0]


@pytest.mark.slow
def test_a_game_whose_sounds_follow_its_rewards_is_event_driven(mspacman):
    """Ms. Pac-Man's pellet sound comes with every pellet's 10 points."""
    assert mspacman.category == "event-driven", mspacman.reason
    assert mspacman.event_share > 0.5
    assert mspacman.reward_steps > 20


@pytest.mark.slow
def test_a_game_with_a_constant_track_is_background():
    """Freeway's traffic hum never stops; no reward comes to a random policy's chicken."""
    profile = profile_sounds(record_sounds("Freeway", steps=2048))[0]
    assert profile.category == "background", profile.reason
    assert profile.sound_fraction > 0.95 and profile.stretch_seconds > 5.0
    assert "continuous track" in profile.reason


def test_rules_in_order(mspacman):
    silent = mspacman.__class__(**{**mspacman.__dict__, "sound_fraction": 0.0})
    assert categorise(silent)[0] == "silent"
    both = mspacman.__class__(
        **{**mspacman.__dict__, "event_share": 0.2, "action_information": 0.5}
    )
    assert categorise(both)[0] == "action-driven"  # the stronger cause wins


def test_level_of_a_full_scale_sine_is_zero_db():
    sine = np.sin(2 * np.pi * 440 * np.arange(4096) / 16_000)[None]
    assert level_db(sine)[0] == pytest.approx(0.0, abs=0.05)
    assert level_db(np.zeros((1, 100)))[0] < GATE_DB


@pytest.mark.slow
def test_command_writes_table_csv_json_and_figures(tmp_path, capsys):
    out = tmp_path / "sounds"
    assert main(["sounds", "Pong", "--steps", "256", "--num-envs", "2", "--out", str(out)]) == 0
    assert "Pong" in capsys.readouterr().out
    table = (out / "sounds.md").read_text().splitlines()
    assert table[0].startswith("| env | category") and table[2].startswith("| Pong |")
    with open(out / "sounds.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert rows[0]["env"] == "Pong" and rows[0]["category"] in (
        "event-driven",
        "action-driven",
        "background",
        "silent",
    )
    details = json.loads((out / "Pong.json").read_text())
    assert details["classes"] and "separation" in details["classes"][0]
    for figure in ("Pong.png", "Pong-classes.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sounds", "Frostbyte"], "unknown environment 'Frostbyte'"),
        (["sounds", "Pong", "--steps", "0"], "--steps"),
        (["sounds", "Pong", "--policy", "/no/such/run"], "/no/such/run"),
    ],
)
def test_bad_input_is_one_error_line(argv, message, capsys, tmp_path):
    try:
        code = main([*argv, "--out", str(tmp_path / "out")])
    except SystemExit as exc:  # argparse's own checks exit from the parser
        code = exc.code
    assert code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("error:") and message in error[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_trained_runs_policy_can_play(tmp_path, capsys):
    run = train(tiny_config(tmp_path, env="Pong", method="ppo", steps=64))
    out = tmp_path / "sounds"
    argv = ["sounds", "Pong", "--policy", str(run.path), "--steps", "128", "--out", str(out)]
    assert main([*argv, "--num-envs", "2"]) == 0
    assert json.loads((out / "Pong.json").read_text())["policy"] == str(run.path)
    assert main(["sounds", "Frostbite", "--policy", str(run.path), "--out", str(out)]) == 2
    assert "acts in 6 actions, Frostbite has 18" in capsys.readouterr().err


def test_the_random_policy_reference_plays_uniform_actions_as_evaluate_does(tmp_path):
    """`sounds --policy RUN` of a `random` run plays what the run played (uniform actions),
    not the untrained network in its checkpoint."""
    run = train(tiny_config(tmp_path, env="Pong", method="random", steps=64))
    played = record_sounds("Pong", steps=64, num_envs=2, seed=3, policy_dir=run.path)
    uniform = record_sounds("Pong", steps=64, num_envs=2, seed=3)
    np.testing.assert_array_equal(played.actions, uniform.actions)
