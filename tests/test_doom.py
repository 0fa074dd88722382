"""ViZDoom scenarios that hear: real games with OpenAL, through envs.make and the trainer."""

from __future__ import annotations

import numpy as np
import pytest
from rollouts import TINY, train
from test_billiard import audio_track

from noisy_agents.agent.trainer import Trainer
from noisy_agents.cli import main
from noisy_agents.config import TrainConfig
from noisy_agents.envs import doom, make, make_single_env
from noisy_agents.errors import UserError
from noisy_agents.experiments.spec import load_sweep
from noisy_agents.runs import RunDirectory

NOOP = 0


def rms(sound: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(sound, dtype=np.float64))))


def button_action(env, button: str) -> int:
    """The Discrete action that presses only ``button`` (ViZDoom orders its combinations)."""
    game_env = env.unwrapped
    names = [b.name for b in game_env.game.get_available_buttons()]
    for action, pressed in enumerate(game_env.button_map):
        if list(pressed).count(1) == 1 and names[int(np.argmax(pressed))] == button:
            return action
    raise AssertionError(f"no action presses {button}")


def test_a_shot_is_heard_and_silence_is_silent():
    env = make_single_env("Doom/Basic")
    attack = button_action(env, "ATTACK")
    for seed in range(10):  # a shot that kills the monster ends the episode before it is heard
        env.reset(seed=seed)
        before = [rms(env.step(NOOP)[0]["sound"]) for _ in range(3)]
        obs, _, terminated, truncated, _ = env.step(attack)
        after = [rms(obs["sound"])]
        for _ in range(3):
            if terminated or truncated:
                break
            obs, _, terminated, truncated, _ = env.step(NOOP)
            after.append(rms(obs["sound"]))
        if not terminated:
            break
    assert max(before) < 1e-3, f"nothing sounds while the player waits, got RMS {before}"
    assert max(after) > 0.1, f"the pistol shot must be heard, got RMS {after}"
    env.close()


def test_observation_contract_and_episode_ends():
    envs = make("Doom/DefendTheCenter", num_envs=2, seed=0, max_episode_steps=30)
    assert envs.single_observation_space["image"].shape == (4, 84, 84)
    assert envs.single_observation_space["sound"].shape == (2520,)  # 4 tics at 22,050 Hz
    assert envs.metadata["sound_sample_rate"] == 22_050
    obs, _ = envs.reset()
    assert obs["image"].dtype == np.uint8 and obs["sound"].dtype == np.float32
    heard = 0.0
    for _ in range(30):
        obs, _, terminated, truncated, info = envs.step(envs.action_space.sample())
        heard = max(heard, float(np.abs(obs["sound"]).max()))
        assert np.abs(obs["sound"]).max() <= 1.0
    # Step 30 is the time limit: a truncation, not a game over, with a real last image.
    assert truncated.all() and not terminated.any()
    assert (info["final_info"]["episode"]["l"] == 30).all()
    assert all(final["image"].any() for final in info["final_obs"])
    assert heard > 0.05, "monsters and shots are audible in defend_the_center"
    envs.close()


def test_a_scenario_time_out_is_a_truncation():
    env = make_single_env("Doom/Basic")  # 300 tics: 75 agent steps, the monster never shoots
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, _ = env.step(NOOP)
        steps += 1
    assert (steps, terminated, truncated) == (75, False, True)
    assert obs["image"].any(), "the last image is kept, not ViZDoom's zeros"
    env.close()


def test_same_seed_and_actions_repeat_images_and_sound():
    runs = []
    for _ in range(2):
        env = make_single_env("Doom/DefendTheCenter")
        obs, _ = env.reset(seed=5)
        images, sounds = [obs["image"]], [obs["sound"]]
        for action in [3, 1, 3, 2, 0, 3] * 4:
            obs, *_ = env.step(action)
            images.append(obs["image"])
            sounds.append(obs["sound"])
        runs.append((np.stack(images), np.stack(sounds)))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize(
    ("name", "options", "message"),
    [
        ("Doom/DefendTheCentre", {}, "unknown Doom scenario 'DefendTheCentre'; use one of Doom/D"),
        ("Doom/Basic", {"sample_rate": 16000}, "sample_rate must be one of 11025, 22050, 44100"),
        ("Doom/Basic", {"frame_skip": 0}, "frame_skip must be a positive integer"),
        ("Doom/Basic", {"skill": 9}, "skill must be an integer from 1 to 5"),
        ("Doom/Basic", {"weapons": 3}, "bad option for environment 'Doom/Basic'"),
    ],
)
def test_bad_doom_names_and_options(name, options, message):
    with pytest.raises(UserError, match=message):
        make_single_env(name, **options)


def test_missing_openal_is_one_error_line_naming_the_package(monkeypatch, tmp_path, capsys):
    # The runtime is installed here (.ci/run installs it); a library name that cannot load
    # stands for a machine without it.
    monkeypatch.setattr(doom, "OPENAL_LIBRARY", "libopenal-not-installed.so.1")
    code = main(["train", "--env", "Doom/Basic", "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not (tmp_path / "run").exists()
    assert len(err) == 1 and "apt-get install libopenal1" in err[0]


@pytest.mark.parametrize("method", ["aep", "rnd", "icm-sound", "audio-visual"])
def test_methods_train_on_doom(method, tmp_path):
    reward_options = {"collect_steps": 64, "encoder_dim": 32, "hidden_dim": 32}
    config = TrainConfig(
        env="Doom/DefendTheCenter",
        method=method,
        steps=128,
        reward_options=reward_options if method == "aep" else {"init_steps": 64},
        run_dir=str(tmp_path / "run"),
        **{**TINY, "vectorization": "sync"},
    )
    run = train(config)
    rows = run.metrics_log().rows()
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert all(np.isfinite(float(r["intrinsic_reward_mean"])) for r in rows)


def test_a_resumed_doom_run_says_why_its_episodes_start_afresh(tmp_path):
    """A replayed ViZDoom game sounds a little different (its OpenAL mixer keeps state across
    episodes), so the resume does not pretend to be exact."""
    config = TrainConfig(
        env="Doom/Basic",
        method="ppo",
        steps=128,
        checkpoint_every=1,
        run_dir=str(tmp_path / "run"),
        **{**TINY, "vectorization": "sync"},
    )
    run = train(config)
    (run.checkpoints / "update_000001.pt").replace(run.latest_checkpoint)
    with pytest.warns(UserWarning, match=r"fresh episodes \(ViZDoom's OpenAL mixer carries"):
        Trainer(config, RunDirectory.open(run.path), resume=True).train()
    assert [int(row["update"]) for row in run.metrics_log().rows()] == [1, 2]


def test_record_writes_the_doom_sound_track(tmp_path):
    run_dir = tmp_path / "run"
    config = TrainConfig(env="Doom/Basic", method="ppo", steps=64, run_dir=str(run_dir), **TINY)
    train(config)
    out = tmp_path / "doom.mp4"
    assert main(["record", str(run_dir), "--out", str(out), "--steps", "40"]) == 0
    audio = audio_track(str(out), sample_rate=22_050)
    assert abs(audio.shape[0] / 22_050 - 40 * 4 / 35) < 0.2


def test_sweeps_keep_doom_runs_in_a_plain_directory():
    sweep = load_sweep("cpu-doom")
    assert [run.name for run in sweep.runs][:2] == [
        "Doom-DefendTheCenter/aep/seed0",
        "Doom-DefendTheCenter/aep/seed1",
    ]
    assert sweep.runs[0].config.env == "Doom/DefendTheCenter"
