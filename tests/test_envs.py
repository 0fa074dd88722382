"""Atari environments that hear, on real ALE games with their bundled ROMs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from ale_py.env import AtariEnv
from gymnasium.vector import AutoresetMode

from noisy_agents.envs import (
    PAPER_GAMES,
    env_seeds,
    make,
    make_single_env,
    replay,
    resolve_env_name,
)
from noisy_agents.envs.atari import ATARI_SAMPLE_RATE, SAMPLES_PER_FRAME
from noisy_agents.envs.sharded import ShardedVectorEnv
from noisy_agents.errors import UserError


def random_actions(n_actions: int, n_steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n_actions, size=n_steps)


def test_observation_shapes_dtypes_and_rate():
    envs = make("Frostbite", num_envs=3, seed=0)
    obs, _ = envs.reset()
    assert obs["image"].shape == (3, 4, 84, 84) and obs["image"].dtype == np.uint8
    assert obs["sound"].shape == (3, 4 * SAMPLES_PER_FRAME) and obs["sound"].dtype == np.float32
    obs, reward, terminated, truncated, info = envs.step(np.zeros(3, dtype=np.int64))
    assert reward.shape == (3,) and terminated.shape == (3,)
    assert np.all(np.abs(obs["sound"]) <= 1.0)
    assert envs.metadata["sound_sample_rate"] == ATARI_SAMPLE_RATE
    assert envs.single_observation_space["image"].shape == (4, 84, 84)
    envs.close()


def play_raw(game: str, actions: np.ndarray, frame_skip: int = 4):
    """Per-frame audio and grayscale screens of a bare ale-py env, no sticky actions or no-ops."""
    env = AtariEnv(
        game=game, obs_type="grayscale", frameskip=1, sound_obs=True, repeat_action_probability=0.0
    )
    # make() resets with the seed and the test resets once more: ALE's second reset_game does not
    # restore the state of the first, so mirror both.
    env.reset(seed=0)
    env.reset()
    audio, screens = [], []
    for action in actions:
        for _ in range(frame_skip):
            obs, *_ = env.step(int(action))
            audio.append(obs["sound"].copy())
            screens.append(obs["image"].copy())
    env.close()
    return np.stack(audio), np.stack(screens)


@pytest.mark.parametrize("game", ["MsPacman", "Assault"])
def test_clip_is_the_concatenated_audio_of_the_steps_frames(game):
    _, rom_id = resolve_env_name(game)
    envs = make(game, num_envs=1, seed=0, sticky_actions=0.0, noop_max=0)
    envs.reset()
    actions = random_actions(envs.single_action_space.n, 120)
    raw_audio, raw_screens = play_raw(rom_id, actions)
    clips, images = [], []
    for action in actions:
        obs, *_ = envs.step(np.array([action]))
        clips.append(obs["sound"][0])
        images.append(obs["image"][0, -1])
    expected = (raw_audio.reshape(len(actions), -1).astype(np.float32) - 128.0) / 128.0
    np.testing.assert_array_equal(np.stack(clips), expected)
    # The last 512 samples of a step are its last emulator frame's.
    np.testing.assert_array_equal(clips[-1][-SAMPLES_PER_FRAME:], expected[-1][-SAMPLES_PER_FRAME:])
    assert np.abs(expected).max() > 0.05, "the game made no sound: the comparison is vacuous"
    # Images: max of the last two frames of each step, resized to 84x84.
    pooled = np.maximum(raw_screens[2::4], raw_screens[3::4])
    resized = np.stack([cv2.resize(p, (84, 84), interpolation=cv2.INTER_AREA) for p in pooled])
    np.testing.assert_array_equal(np.stack(images), resized)
    envs.close()


def test_audio_is_aligned_with_the_step_that_made_it():
    envs = make("Assault", num_envs=1, seed=0, sticky_actions=0.0, noop_max=0)
    envs.reset()
    actions = random_actions(envs.single_action_space.n, 200, seed=3)
    raw_audio, _ = play_raw("assault", actions)
    loud_frames = np.flatnonzero(np.abs(raw_audio.astype(int) - 128).max(axis=1) > 0)
    assert loud_frames.size, "no sound in 800 frames"
    first_loud_step = loud_frames[0] // 4
    for step, action in enumerate(actions[: first_loud_step + 1]):
        obs, *_ = envs.step(np.array([action]))
        heard = np.abs(obs["sound"][0]).max() > 0
        assert heard == (step == first_loud_step)
    envs.close()


def test_same_seed_and_actions_give_same_images_and_sounds():
    actions = random_actions(18, 300, seed=1) % 18

    def rollout(seed):
        envs = make("Frostbite", num_envs=2, seed=seed)
        envs.reset()
        n = envs.single_action_space.n
        frames = []
        for action in actions:
            obs, *_ = envs.step(np.array([action % n, (action + 1) % n]))
            frames.append((obs["image"].copy(), obs["sound"].copy()))
        envs.close()
        return frames

    first, second, other = rollout(7), rollout(7), rollout(8)
    for (img_a, snd_a), (img_b, snd_b) in zip(first, second, strict=True):
        np.testing.assert_array_equal(img_a, img_b)
        np.testing.assert_array_equal(snd_a, snd_b)
    assert any(not np.array_equal(a[0], b[0]) for a, b in zip(first, other, strict=True))


def test_episode_statistics_are_extrinsic_and_time_limit_truncates():
    envs = make("Pong", num_envs=1, seed=0, max_episode_steps=50)
    envs.reset()
    total = 0.0
    for _ in range(50):
        obs, reward, terminated, truncated, info = envs.step(np.array([0]))
        total += float(reward[0])
    assert truncated[0] and not terminated[0]
    # Autoreset SAME_STEP: the ended episode's info, statistics included, is under final_info.
    episode = info["final_info"]["episode"]
    assert episode["l"][0] == 50
    assert episode["r"][0] == pytest.approx(total)
    assert info["final_obs"][0]["image"].shape == (4, 84, 84)
    envs.close()


def test_async_vectorisation_matches_sync():
    actions = random_actions(18, 40, seed=2)
    outputs = {}
    for mode in ("sync", "async"):
        envs = make("Frostbite", num_envs=2, seed=3, vectorization=mode)
        envs.reset()
        n = envs.single_action_space.n
        outputs[mode] = [envs.step(np.array([a % n, a % n]))[0]["sound"] for a in actions]
        envs.close()
    np.testing.assert_array_equal(np.stack(outputs["sync"]), np.stack(outputs["async"]))


def assert_same_infos(expected: dict, actual: dict) -> None:
    assert sorted(expected) == sorted(actual)
    for key, value in expected.items():
        if isinstance(value, dict):
            assert_same_infos(value, actual[key])
        elif key == "final_obs":
            for index in np.flatnonzero(expected["_final_obs"]):
                for part in ("image", "sound"):
                    np.testing.assert_array_equal(value[index][part], actual[key][index][part])
        elif key != "t":  # episode wall-clock time
            np.testing.assert_array_equal(value, actual[key], err_msg=key)


def test_sharded_vectorisation_matches_sync_through_episode_ends():
    """3 envs in 2 shards (2 here, 1 in a worker): the same steps, ends and infos as sync."""
    sync = make("Frostbite", num_envs=3, seed=5, max_episode_steps=25)
    sharded = make(
        "Frostbite", num_envs=3, seed=5, max_episode_steps=25, vectorization="shards", num_shards=2
    )
    assert sharded.shard_sizes == [2, 1]
    for expected, actual in zip(sync.reset(), sharded.reset(), strict=True):
        if isinstance(expected, dict) and "image" in expected:
            np.testing.assert_array_equal(expected["image"], actual["image"])
    ends = 0
    for actions in random_actions(18, 60, seed=4).reshape(20, 3):
        expected, actual = sync.step(actions), sharded.step(actions)
        for part in ("image", "sound"):
            np.testing.assert_array_equal(expected[0][part], actual[0][part])
        for index in (1, 2, 3):
            np.testing.assert_array_equal(expected[index], actual[index])
        assert_same_infos(expected[4], actual[4])
        ends += int(expected[3].sum())
    assert ends == 0  # episodes of 25 steps have not ended after 20
    for actions in random_actions(18, 30, seed=5).reshape(10, 3):
        expected, actual = sync.step(actions), sharded.step(actions)
        assert_same_infos(expected[4], actual[4])
        ends += int(expected[3].sum())
    assert ends == 3  # each env's time limit fell in the last 10 steps: final_obs compared
    sync.close()
    sharded.close()
    assert not any(process.is_alive() for process in sharded._processes)


def test_shared_memory_gives_the_pickled_observations_and_owned_arrays():
    factories = [lambda: make_single_env("Frostbite", max_episode_steps=15)] * 3
    pickled, shared = (
        ShardedVectorEnv(factories, 2, AutoresetMode.SAME_STEP, shared_memory=flag)
        for flag in (False, True)
    )
    pickled.reset(seed=[1, 2, 3])
    first, _ = shared.reset(seed=[1, 2, 3])
    kept = first["image"].copy()
    for actions in random_actions(18, 60, seed=2).reshape(20, 3):
        expected, actual = pickled.step(actions), shared.step(actions)
        for part in ("image", "sound"):
            np.testing.assert_array_equal(expected[0][part], actual[0][part])
        assert_same_infos(expected[4], actual[4])  # episodes end at step 15: final_obs too
    np.testing.assert_array_equal(first["image"], kept)  # later steps did not overwrite it
    pickled.close()
    shared.close()


def play(env, actions) -> list[tuple[np.ndarray, np.ndarray]]:
    """Observations of ``actions`` played on one env, resetting it where an episode ends."""
    seen = []
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            obs, _ = env.reset()
        seen.append((obs["image"], obs["sound"]))
    return seen


def test_a_fresh_env_replays_the_record_of_another(monkeypatch):
    """Three segments of 20 steps in 15-step episodes: the record (seed, segment, the current
    segment's actions and resets) brings a fresh env to the same observation, and from there
    both play the same images and sounds, through episode ends and a new segment."""
    monkeypatch.setattr(replay, "SEGMENT_STEPS", 20)
    original = make_single_env("Frostbite", max_episode_steps=15)
    original.reset(seed=3)
    play(original, random_actions(18, 80, seed=1))  # new segments at steps 30 and 60
    record = original.get_wrapper_attr("replay_record")
    assert record["segment"] == 2 and record["history"].count(replay.RESET) == 1
    copy = make_single_env("Frostbite", max_episode_steps=15)
    copy.set_wrapper_attr("replay_record", record)
    obs, _ = copy.reset()
    np.testing.assert_array_equal(obs["image"], original.get_wrapper_attr("_stack"))
    later = random_actions(18, 30, seed=2)
    for (image, sound), (image_copy, sound_copy) in zip(
        play(original, later), play(copy, later), strict=True
    ):
        np.testing.assert_array_equal(image, image_copy)
        np.testing.assert_array_equal(sound, sound_copy)
    assert copy.get_wrapper_attr("replay_record") == original.get_wrapper_attr("replay_record")


def test_a_segment_too_long_to_replay_is_not_recorded(monkeypatch):
    monkeypatch.setattr(replay, "SEGMENT_STEPS", 8)
    monkeypatch.setattr(replay, "MAX_RECORDED_STEPS", 12)
    env = make_single_env("Frostbite", max_episode_steps=15)
    env.reset(seed=3)
    play(env, np.zeros(14))
    assert env.get_wrapper_attr("replay_record") is None  # 14 steps of one segment: too long
    play(env, np.zeros(2))  # the episode ends at step 15: a new segment starts
    assert env.get_wrapper_attr("replay_record") == {"seed": 3, "segment": 1, "history": [0]}


def test_a_sharded_env_gets_and_sets_attributes_in_every_shard():
    sharded = make("Frostbite", num_envs=3, seed=5, vectorization="shards", num_shards=2)
    records = sharded.get_attr("replay_record")
    assert [record["seed"] for record in records] == env_seeds(5, 3)
    sharded.set_attr("replay_record", [None, None, {**records[2], "seed": 7}])
    sharded.reset()
    assert [record["seed"] for record in sharded.call("replay_record")] == [
        *env_seeds(5, 3)[:2],
        7,
    ]
    with pytest.raises(AttributeError, match="no_such_attribute"):
        sharded.get_attr("no_such_attribute")
    sharded.step(np.zeros(3, dtype=np.int64))  # every shard still answers in turn
    sharded.close()


def failing_env():
    raise ValueError("this env cannot be built")


def test_a_failing_worker_shard_raises_a_clear_error():
    factories = [lambda: make_single_env("Pong"), failing_env]
    with pytest.raises(RuntimeError, match="env worker process failed: ValueError: this env"):
        ShardedVectorEnv(factories, num_shards=2)


@pytest.mark.parametrize("name", PAPER_GAMES)
def test_every_paper_game_resolves_and_builds(name):
    kind, rom_id = resolve_env_name(name)
    assert kind == "atari"
    assert resolve_env_name(f"ALE/{name}-v5") == (kind, rom_id)
    env = make_single_env(name)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (4, 84, 84)
    env.close()


def test_name_spellings():
    assert resolve_env_name("MsPacman") == ("atari", "ms_pacman")
    assert resolve_env_name("ms_pacman") == ("atari", "ms_pacman")
    assert resolve_env_name("ALE/PrivateEye-v5") == ("atari", "private_eye")
    assert resolve_env_name("billiard") == ("billiard", "Billiard")


def test_unknown_name_suggests_close_matches():
    with pytest.raises(UserError, match=r"^unknown environment 'Frostbit'; did you mean Frostbite"):
        resolve_env_name("Frostbit")
    with pytest.raises(UserError, match="unknown environment 'Zork'"):
        make("Zork")


def test_bad_vector_options():
    with pytest.raises(UserError, match="num_envs"):
        make("Pong", num_envs=0)
    with pytest.raises(UserError, match="vectorization"):
        make("Pong", vectorization="threads")
    with pytest.raises(UserError, match="num_shards"):
        make("Pong", vectorization="shards", num_shards=0)


def test_killing_the_main_process_ends_its_env_workers():
    """kill -9 of a process with a sharded vector env leaves no worker behind (before, a worker
    held both ends of its pipe and lived on, parented to init)."""
    script = (
        "import os, time\n"
        "from noisy_agents.envs import make\n"
        "envs = make('Pong', 2, vectorization='shards', num_shards=2)\n"
        "print(envs._processes[0].pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    main = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    worker = int(main.stdout.readline())
    assert _alive(worker)
    main.kill()
    main.wait()
    deadline = time.monotonic() + 10
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(worker)


def _alive(pid: int) -> bool:
    """Running or sleeping; a zombie (dead, waiting to be reaped) is not alive."""
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "State:\tZ" not in state


def test_a_hung_worker_is_an_error_not_a_freeze():
    envs = make("Pong", 2, vectorization="shards", num_shards=2)
    envs.timeout = 1.0
    os.kill(envs._processes[0].pid, signal.SIGSTOP)
    try:
        with pytest.raises(RuntimeError, match="no answer in 1 s"):
            envs.step(np.zeros(2, dtype=np.int64))
    finally:
        os.kill(envs._processes[0].pid, signal.SIGCONT)
        envs.close()
