"""Billiard: the physics world's spaces, determinism, collision sounds, vector env and recording."""

from __future__ import annotations

import subprocess

import imageio_ffmpeg
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from noisy_agents.envs.physics import CLIP_SAMPLES, SAMPLE_RATE, STOP_ACTION, BilliardEnv
from noisy_agents.envs.physics.impact_sound import ImpactSynth
from noisy_agents.envs.physics.materials import MATERIALS, sample_modes
from noisy_agents.envs.physics.scripted import ObjectVisitor, record_scripted_rollout
from noisy_agents.errors import UserError
from noisy_agents.recording import RecordingError, write_video


def spectral_centroid(x: np.ndarray) -> float:
    power = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(x.shape[0], 1.0 / SAMPLE_RATE)
    return float((power * freqs).sum() / power.sum())


def first_hit(material: str, agent_speed: float = 1.0, seed: int = 3) -> tuple[dict, np.ndarray]:
    """Drive the agent into a lone object of ``material``; the hit's info and 2 clips of sound."""
    env = BilliardEnv(num_objects=1, materials=(material,), agent_speed=agent_speed)
    try:
        env.reset(seed=seed)
        policy = ObjectVisitor(env)
        target = env.world.objects[0].name
        for _ in range(150):
            obs, _, _, _, info = env.step(policy.act())
            if ("agent", target) in info["collision_pairs"]:
                after = env.step(STOP_ACTION)[0]["sound"]
                return info, np.concatenate([obs["sound"], after])
    finally:
        env.close()
    raise AssertionError(f"the agent never hit the {material} object")


def test_check_env_passes() -> None:
    env = BilliardEnv()
    check_env(env, skip_render_check=True)
    env.close()


def test_spaces_and_metadata() -> None:
    env = BilliardEnv()
    assert env.action_space.n == 9
    assert env.observation_space["image"].shape == (84, 84)  # envs.make stacks 4
    assert env.observation_space["sound"].shape == (CLIP_SAMPLES,)
    assert env.metadata["sound_sample_rate"] == SAMPLE_RATE == 44_100
    assert CLIP_SAMPLES == 2205  # 50 ms
    obs, info = env.reset(seed=0)
    assert obs["image"].dtype == np.uint8 and obs["sound"].dtype == np.float32
    assert info["collisions"] == 0 and info["collision_pairs"] == []
    assert len(env.world.objects) == 6
    assert len({o.material for o in env.world.objects}) == 6
    env.close()


def test_same_seed_and_actions_give_identical_images_and_sound() -> None:
    actions = np.random.default_rng(1).integers(0, 9, size=60)
    runs = []
    for _ in range(2):
        env = BilliardEnv()
        obs, _ = env.reset(seed=7)
        images, sounds = [obs["image"]], [obs["sound"]]
        for a in actions:
            obs, *_ = env.step(int(a))
            images.append(obs["image"])
            sounds.append(obs["sound"])
        env.close()
        runs.append((np.stack(images), np.stack(sounds)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_envs_in_one_process_do_not_interfere() -> None:
    alone = BilliardEnv()
    alone.reset(seed=2)
    expected = [alone.step(a)[0]["sound"] for a in [0, 0, 1, 2] * 10]
    alone.close()
    a, b = BilliardEnv(), BilliardEnv()
    a.reset(seed=2)
    b.reset(seed=5)
    got = []
    for action in [0, 0, 1, 2] * 10:
        got.append(a.step(action)[0]["sound"])
        b.step(4)
    a.close()
    b.close()
    np.testing.assert_array_equal(np.stack(expected), np.stack(got))


def test_different_seeds_give_different_layouts() -> None:
    env = BilliardEnv()
    first = env.reset(seed=0)[0]["image"]
    second = env.reset(seed=1)[0]["image"]
    assert not np.array_equal(first, second)
    env.close()


def test_push_into_object_collides_and_sounds() -> None:
    info, sound = first_hit("metal")
    assert info["collisions"] >= 1
    assert ("plastic", "metal") in info["collision_materials"]
    assert np.abs(sound).max() > 0.05
    assert np.abs(sound).max() <= 1.0


def test_still_agent_is_silent() -> None:
    env = BilliardEnv()
    env.reset(seed=0)
    for _ in range(40):
        obs, _, _, _, info = env.step(STOP_ACTION)
        assert info["collisions"] == 0
        assert not obs["sound"].any()
    env.close()


def test_harder_hits_are_louder() -> None:
    soft_info, soft = first_hit("wood", agent_speed=0.4)
    hard_info, hard = first_hit("wood", agent_speed=1.2)
    assert max(hard_info["collision_impulses"]) > max(soft_info["collision_impulses"])
    assert np.abs(hard).max() > 1.5 * np.abs(soft).max()


def test_materials_have_different_spectra() -> None:
    centroids = {m: spectral_centroid(first_hit(m)[1]) for m in ("metal", "glass", "rubber")}
    assert centroids["glass"] > centroids["metal"] > 2 * centroids["rubber"]


def test_ringing_carries_over_into_later_clips() -> None:
    synth = ImpactSynth(SAMPLE_RATE, CLIP_SAMPLES)
    metal = synth.resonator(sample_modes(MATERIALS["metal"], np.random.default_rng(0), 0.1))
    synth.add_impact(CLIP_SAMPLES - 10, [metal], impulse=0.5, contact_time_s=1e-4)
    first = synth.pop_clip()
    assert np.abs(first[:-10]).max() == 0.0
    tails = [np.abs(synth.pop_clip()).max() for _ in range(10)]
    assert all(t > 1e-3 for t in tails)
    assert tails[-1] < tails[0]  # decaying
    for _ in range(60):  # past the 1.6 s RT60 of metal's lowest mode
        synth.pop_clip()
    assert not synth.pop_clip().any()


def test_synth_amplitude_is_linear_in_impulse() -> None:
    peaks = []
    for impulse in (0.1, 0.2):
        synth = ImpactSynth(SAMPLE_RATE, CLIP_SAMPLES)
        wood = synth.resonator(sample_modes(MATERIALS["wood"], np.random.default_rng(0), 0.1))
        synth.add_impact(0, [wood], impulse=impulse, contact_time_s=4e-4)
        peaks.append(np.abs(synth.pop_clip()).max())
    assert peaks[1] == pytest.approx(2 * peaks[0], rel=1e-4)


def test_through_make_vector_env() -> None:
    from noisy_agents.envs import make

    envs = make("Billiard", num_envs=2, seed=0, max_episode_steps=5)
    obs, _ = envs.reset()
    assert obs["image"].shape == (2, 4, 84, 84) and obs["image"].dtype == np.uint8
    assert obs["sound"].shape == (2, CLIP_SAMPLES) and obs["sound"].dtype == np.float32
    assert envs.metadata["sound_sample_rate"] == SAMPLE_RATE
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(np.array([0, 4]))
        assert obs["sound"].shape == (2, CLIP_SAMPLES)
        assert info["collisions"].shape == (2,)
    assert truncated.all() and not terminated.any()
    assert "final_obs" in info and "episode" in info["final_info"]
    assert info["final_info"]["episode"]["l"].tolist() == [5, 5]
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    envs.close()


@pytest.mark.parametrize(
    "options",
    [
        {"num_objects": 0},
        {"num_objects": 9},
        {"materials": ("wood", "gold")},
        {"materials": "wood"},
        {"max_episode_steps": 0},
        {"agent_speed": -1.0},
        {"render_mode": "human"},
    ],
)
def test_bad_options_raise_user_error(options: dict) -> None:
    with pytest.raises(UserError):
        BilliardEnv(**options)


def test_render_gives_rgb_frame() -> None:
    env = BilliardEnv(render_mode="rgb_array", render_size=(160, 120))
    env.reset(seed=0)
    frame = env.render()
    assert frame is not None and frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert BilliardEnv().render() is None
    env.close()


def audio_track(path: str, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    command = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-loglevel",
        "error",
        "-i",
        path,
        "-vn",
        "-ac",
        "1",
        "-ar",
        str(sample_rate),
        "-f",
        "s16le",
        "pipe:1",
    ]
    raw = subprocess.run(command, capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype="<i2").astype(np.float32) / 32768.0


def test_record_scripted_rollout_writes_video_with_sound(tmp_path) -> None:
    out = tmp_path / "rollout.mp4"
    record = record_scripted_rollout(out, seed=0, steps=40, render_size=(160, 120))
    assert out.stat().st_size > 0
    assert record.collision_steps, "the scripted policy should hit something in 40 steps"
    audio = audio_track(str(out))
    assert abs(audio.shape[0] / SAMPLE_RATE - 41 / record.fps) < 0.1
    # Clip i of the track holds what agent step i - 1 produced (the first clip is silent).
    clips = audio[: (audio.shape[0] // CLIP_SAMPLES) * CLIP_SAMPLES].reshape(-1, CLIP_SAMPLES)
    first = record.collision_steps[0] + 1
    assert np.abs(clips[:first]).max() < 0.01
    assert np.abs(clips[first]).max() > 0.02


def test_write_video_errors(tmp_path) -> None:
    frame = np.zeros((16, 16, 3), dtype=np.uint8)
    with pytest.raises(UserError):
        write_video(tmp_path / "x.mp4", [], np.zeros(10, np.float32), SAMPLE_RATE, 20.0)
    with pytest.raises(UserError):
        write_video(
            tmp_path / "x.mp4", [frame, frame[:8]], np.zeros(10, np.float32), SAMPLE_RATE, 20
        )
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RecordingError, match="folder"):
        write_video(blocker / "x.mp4", [frame], np.zeros(10, np.float32), SAMPLE_RATE, 20.0)
    directory = tmp_path / "dir.mp4"
    directory.mkdir()
    with pytest.raises(RecordingError, match="it is a directory; name a file"):
        write_video(directory, [frame], np.zeros(10, np.float32), SAMPLE_RATE, 20.0)
    assert sorted(tmp_path.iterdir()) == [directory, blocker]  # no partial video left


def test_episode_counters_total_each_kind_of_contact_of_each_episode() -> None:
    from noisy_agents.envs import make_single_env
    from noisy_agents.envs.physics import ObjectVisitor
    from noisy_agents.envs.physics.env import CONTACT_KINDS, contact_kind

    env = make_single_env("Billiard", max_episode_steps=60)
    _, info = env.reset(seed=3)
    zeros = dict.fromkeys(("collisions", *CONTACT_KINDS), 0)
    assert info["episode_counters"] == zeros
    visitor = ObjectVisitor(env.unwrapped)
    heard = dict(zeros)
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(visitor.act())
        visitor.observe(info)
        heard["collisions"] += info["collisions"]
        for pair in info["collision_pairs"]:
            heard[contact_kind(*pair)] += 1
        assert info["episode_counters"] == heard
    assert truncated and heard["agent_object_contacts"] > 0, "the visitor hits objects"
    assert sum(heard[kind] for kind in CONTACT_KINDS) == heard["collisions"]
    _, info = env.reset()
    assert info["episode_counters"] == zeros
    env.close()


def test_contact_kinds_name_who_touched_what() -> None:
    from noisy_agents.envs.physics.env import contact_kind

    assert contact_kind("agent", "metal_box") == contact_kind("wood_sphere", "agent")
    assert contact_kind("agent", "wood_sphere") == "agent_object_contacts"
    assert contact_kind("metal_box", "wood_sphere") == "object_object_contacts"
    assert contact_kind("cushion", "agent") == "agent_cushion_contacts"
    assert contact_kind("metal_box", "cushion") == "object_cushion_contacts"
    assert contact_kind("felt", "agent") == contact_kind("wood_sphere", "felt") == "felt_contacts"
