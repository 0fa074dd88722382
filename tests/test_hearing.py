"""Any Gymnasium env that hears: the hearing() wrapper, registered ids through make and train,
an env family of one's own, and the guide's example env (docs/hearing-envs.md) trained end to
end."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from noisy_agents.agent.trainer import Trainer
from noisy_agents.cli import main
from noisy_agents.config import TrainConfig
from noisy_agents.envs import (
    ENV_FAMILIES,
    EnvFamily,
    make,
    make_single_env,
    register_env_family,
    resolve_env_name,
    resolved_env_options,
)
from noisy_agents.envs.families import canonical
from noisy_agents.envs.hearing import HearingObservation, audio_to_float, hearing
from noisy_agents.errors import UserError
from noisy_agents.resolution import create_run
from noisy_agents.runs import RunDirectory

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "wall_beep.py"
LEFT, RIGHT, STAY = 3, 4, 0


@pytest.fixture(scope="module")
def wall_beep():
    spec = importlib.util.spec_from_file_location("wall_beep", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules["wall_beep"] = module
    spec.loader.exec_module(module)  # registers WallBeep-v0
    yield module
    gym.registry.pop("WallBeep-v0")
    del sys.modules["wall_beep"]


def dominant_hz(clip: np.ndarray, sample_rate: int) -> float:
    spectrum = np.abs(np.fft.rfft(clip))
    return float(np.fft.rfftfreq(clip.shape[0], 1.0 / sample_rate)[spectrum.argmax()])


def test_rgb_image_and_stereo_int16_sound_become_the_standard_observation(wall_beep):
    env = hearing(wall_beep.WallBeepEnv(), image_key="pixels", sound_key="audio")
    assert env.observation_space["image"].shape == (4, 84, 84)
    assert env.observation_space["sound"].shape == (wall_beep.CLIP_SAMPLES,)
    assert env.metadata["sound_sample_rate"] == wall_beep.SAMPLE_RATE
    obs, _ = env.reset(seed=0)
    assert obs["image"].dtype == np.uint8 and obs["sound"].dtype == np.float32
    assert obs["image"].shape == (4, 84, 84) and not obs["sound"].any()
    # Drive left until the left wall beeps: 440 Hz, only in the left channel, so the mono mix
    # peaks at half the tone's 0.5 amplitude.
    for _ in range(30):
        obs, _, _, _, info = env.step(LEFT)
        if info["walls_touched"]:
            break
    assert info["walls_touched"] == 1
    assert dominant_hz(obs["sound"], wall_beep.SAMPLE_RATE) == pytest.approx(440, abs=20)
    assert np.abs(obs["sound"]).max() == pytest.approx(0.25, abs=0.01)
    quiet, *_ = env.step(RIGHT)
    assert not quiet["sound"].any()
    # The dot moved: the newest frame differs from the oldest in the stack.
    assert (quiet["image"][-1] != quiet["image"][0]).any()
    for _ in range(40):
        obs, _, _, _, info = env.step(RIGHT)
        if info["walls_touched"]:
            break
    assert dominant_hz(obs["sound"], wall_beep.SAMPLE_RATE) == pytest.approx(660, abs=20)


def test_audio_conversions():
    np.testing.assert_allclose(audio_to_float(np.array([-32768, 0, 16384], np.int16)), [-1, 0, 0.5])
    np.testing.assert_allclose(audio_to_float(np.array([0, 128, 192], np.uint8)), [-1, 0, 0.5])
    floats = np.array([0.1, -0.2], np.float32)
    assert audio_to_float(floats) is floats  # ALE's clips are not copied


def test_channel_first_gray_image_and_sound(wall_beep):
    class ChannelFirst(gym.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.observation_space = gym.spaces.Dict(
                view=gym.spaces.Box(0, 255, (1, 64, 64), np.uint8),
                noise=gym.spaces.Box(-1.0, 1.0, (2, wall_beep.CLIP_SAMPLES), np.float64),
            )

        def observation(self, obs):
            gray = obs["pixels"].mean(axis=2).astype(np.uint8)[None]
            return {"view": gray, "noise": obs["audio"].T / 32768.0}

    env = hearing(ChannelFirst(wall_beep.WallBeepEnv()), image_key="view", sound_key="noise")
    obs, _ = env.reset(seed=1)
    assert obs["image"].shape == (4, 84, 84) and obs["sound"].shape == (wall_beep.CLIP_SAMPLES,)
    assert obs["sound"].dtype == np.float32


def test_registered_id_through_make_with_its_keys(wall_beep):
    envs = make("WallBeep-v0", num_envs=2, seed=0, image_key="pixels", sound_key="audio")
    obs, _ = envs.reset()
    assert obs["image"].shape == (2, 4, 84, 84) and obs["sound"].shape == (2, 800)
    assert envs.metadata["sound_sample_rate"] == 16_000
    ended = False
    for _ in range(201):
        obs, _, terminated, truncated, info = envs.step(np.array([LEFT, STAY]))
        ended |= bool(truncated.any())
    assert ended, "the registration's 200-step time limit ends the episodes"
    envs.close()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({}, "no image entry 'image' in the observation (it has pixels, audio)"),
        ({"image_key": "pixels"}, "no sound entry 'sound'"),
        ({"image_key": "audio", "sound_key": "pixels"}, "the image entry must be a uint8 Box"),
        ({"image_key": "pixels", "sound_key": "audio", "frame_stack": 0}, "frame_stack must be"),
    ],
)
def test_bad_keys_are_one_line_errors(wall_beep, options, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_single_env("WallBeep-v0", **options)


def test_unknown_sample_rate_is_an_error(wall_beep):
    env = wall_beep.WallBeepEnv()
    env.metadata = {}
    with pytest.raises(UserError, match="sample_rate=<Hz>"):
        hearing(env, image_key="pixels", sound_key="audio")


def test_cli_refuses_an_env_without_its_keys_before_creating_anything(wall_beep, tmp_path, capsys):
    run_dir = tmp_path / "run"
    small = ["--steps", "64", "--num-envs", "1", "--rollout-steps", "64"]
    code = main(["train", "--env", "WallBeep-v0", *small, "--run-dir", str(run_dir)])
    assert code == 2 and not run_dir.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no image entry 'image'")


@pytest.fixture
def beep_rooms(wall_beep):
    """The guide's room as an env family of its own, ``BeepRoom``, with one option of its own;
    unregistered after the test."""

    def make_room(name: str, *, max_episode_steps: int = 50) -> gym.Env:
        room = gym.wrappers.TimeLimit(wall_beep.WallBeepEnv(), max_episode_steps)
        return hearing(room, image_key="pixels", sound_key="audio")

    family = EnvFamily(
        kind="beep-rooms",
        resolve=lambda name: "BeepRoom" if canonical(name) == "beeproom" else None,
        build=make_room,
        names=lambda: ["BeepRoom"],
    )
    register_env_family(family)
    yield family
    del ENV_FAMILIES[family.kind]
    gym.registry.pop("noisy_agents/BeepRoom-v0")


def test_a_family_of_ones_own_is_made_checked_and_registered_as_the_built_in_ones(beep_rooms):
    assert resolve_env_name("beep_room") == ("beep-rooms", "BeepRoom")
    assert resolve_env_name("Pong") == ("atari", "pong")  # asked after the built-in families
    assert resolved_env_options("BeepRoom", {}) == {"max_episode_steps": 50}  # build's defaults
    with pytest.raises(UserError, match="max_episode_steps of 'BeepRoom' takes an integer"):
        resolved_env_options("BeepRoom", {"max_episode_steps": "long"})
    with pytest.raises(UserError, match="bad option for environment 'BeepRoom'"):
        make_single_env("BeepRoom", walls=3)
    with pytest.raises(UserError, match="unknown environment 'BeepRom'; did you mean .*BeepRoom"):
        resolve_env_name("BeepRom")

    envs = make("BeepRoom", num_envs=2, seed=0, max_episode_steps=10)
    obs, _ = envs.reset()
    assert obs["image"].shape == (2, 4, 84, 84) and obs["sound"].shape == (2, 800)
    assert envs.metadata["sound_sample_rate"] == 16_000
    for step in range(10):
        obs, _, terminated, truncated, info = envs.step(np.array([LEFT, STAY]))
        assert truncated.all() == (step == 9)  # the family's own option
    envs.close()

    env = gym.make("noisy_agents/BeepRoom-v0", max_episode_steps=5)
    assert env.reset(seed=0)[0]["image"].shape == (4, 84, 84)
    env.close()
    with pytest.raises(ValueError, match="'beep-rooms' is registered twice"):
        register_env_family(beep_rooms)


def test_atari_billiard_and_doom_take_the_same_path():
    for name in ("Pong", "Billiard", "Doom/Basic"):
        env = make_single_env(name)
        layers = []
        while isinstance(env, gym.Wrapper):
            layers.append(type(env))
            env = env.env
        assert HearingObservation in layers, name


@pytest.mark.slow
def test_guide_example_trains_aep_and_hears_the_walls(wall_beep, tmp_path, capsys):
    wall_beep.main(["--steps", "2048", "--run-dir", str(tmp_path / "run")])
    # Silence plus four walls of distinct pitch (and corners, where two beep at once).
    found = int(capsys.readouterr().out.split("AEP found ")[1].split()[0])
    assert found >= 4
    # The env's own per-episode count (metadata["episode_counters"]) is a column of the log.
    episodes = RunDirectory.open(tmp_path / "run").episodes_log().rows()
    assert len(episodes) == 8  # 256 steps per env: one 200-step episode each
    assert sum(int(row["walls_touched"]) for row in episodes) > 0


def test_audio_visual_trains_on_a_gymnasium_env_that_hears(wall_beep, tmp_path):
    """See, Hear, Explore's reward on any hearing env: the wall beeps at 22.05 kHz stereo."""
    config = TrainConfig(
        env="WallBeep-v0",
        env_options={"image_key": "pixels", "sound_key": "audio"},
        method="audio-visual",
        steps=128,
        num_envs=2,
        rollout_steps=32,
        update_epochs=1,
        num_minibatches=2,
        reward_options={"init_steps": 64, "feature_dim": 32, "hidden_dim": 32},
        vectorization="sync",
        progress=False,
        torch_threads=1,
        run_dir=str(tmp_path / "run"),
    )
    run = create_run(config.run_dir, config)
    Trainer(config, run).train()
    rows = run.metrics_log().rows()
    assert [int(r["warmup_steps"]) for r in rows] == [64, 64]
    assert all(0 < float(r["intrinsic_reward_mean"]) < 9.3 for r in rows)
    assert all(np.isfinite(float(r["reward/discriminator_loss"])) for r in rows)
