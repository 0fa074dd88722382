"""Atari games that hear: ALE images plus all the audio each agent step produced.

ale-py's own ``frameskip=4`` keeps only the last emulator frame's 512 audio samples, so the base
environment runs at ``frameskip=1`` with ``sound_obs=True`` and :class:`AudioFrameSkip` repeats the
action itself, concatenating the audio of every frame it plays.

Audio facts (ale-py 0.12.1, read in ALE's sources, ``Settings.cxx`` and ``SoundRaw.cxx``): the TIA
sound generator is configured with ``freq = tiafreq = 31400``, i.e. it produces one output sample
per TIA audio clock (3.58 MHz / 114 = 31.4 kHz), and ALE asks it for 512 samples per emulator frame.
The pitch of every sample therefore corresponds to a rate of 31,400 Hz (:data:`ATARI_SAMPLE_RATE`),
while 512 samples x 60 frames/s = 30,720 samples reach us per second of game time: each frame's
512 samples cover 16.3 ms of TIA output for a 16.7 ms frame. Four frames give 2048 samples, 65.2 ms
of sound at 31.4 kHz, produced during 66.7 ms of game time.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from ale_py.env import AtariEnv
from gymnasium import spaces
from typing_extensions import override

from noisy_agents.checks import is_integer, is_number
from noisy_agents.envs.hearing import audio_to_float, hearing
from noisy_agents.errors import UserError

ATARI_SAMPLE_RATE = 31_400
SAMPLES_PER_FRAME = 512


class NoopReset(gym.Wrapper):
    """On reset, play a random number (1..``noop_max``) of no-op frames, as Mnih et al. (2015)."""

    def __init__(self, env: gym.Env, noop_max: int = 30) -> None:
        super().__init__(env)
        self.noop_max = noop_max

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.noop_max == 0:
            return obs, info
        for _ in range(int(self.np_random.integers(1, self.noop_max + 1))):
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset()
        return obs, info


class AudioFrameSkip(gym.Wrapper):
    """Repeat each action ``skip`` frames: max-pool the last two images, sum the rewards, and
    concatenate the audio of all frames, so ``sound`` is exactly what this agent step produced.

    Wraps ``AtariEnv(frameskip=1, sound_obs=True)`` (sticky actions stay ALE's, per frame).
    The reset observation's sound is silence: no agent step produced it.
    """

    def __init__(self, env: gym.Env, skip: int = 4) -> None:
        super().__init__(env)
        image_space = env.observation_space["image"]
        self.skip = skip
        self.observation_space = spaces.Dict(
            image=image_space,
            sound=spaces.Box(-1.0, 1.0, shape=(skip * SAMPLES_PER_FRAME,), dtype=np.float32),
        )
        self._frames = np.zeros((2, *image_space.shape), dtype=np.uint8)
        self._audio = np.zeros((skip, SAMPLES_PER_FRAME), dtype=np.uint8)

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        silence = np.zeros(self.skip * SAMPLES_PER_FRAME, dtype=np.float32)
        return {"image": obs["image"], "sound": silence}, info

    @override
    def step(self, action):
        # Drive ALE directly: AtariEnv.step would copy a screen and build an info dict on every
        # frame, and the frames in between need neither (measured in benchmarks/bench_envs.py).
        atari = self.env.unwrapped
        ale, action_id = atari.ale, atari._action_set[action]
        total_reward = 0.0
        terminated = False
        self._audio.fill(128)
        for frame in range(self.skip):
            total_reward += ale.act(action_id)
            ale.getAudio(self._audio[frame])
            if frame >= self.skip - 2:
                ale.getScreenGrayscale(self._frames[frame - (self.skip - 2)])
            terminated = ale.game_over(with_truncation=False)
            if terminated or ale.game_truncated():
                if frame < self.skip - 1:
                    # The episode ended early: its last frame is the final image.
                    ale.getScreenGrayscale(self._frames[0])
                    self._frames[1] = self._frames[0]
                break
        truncated = ale.game_truncated()
        image = np.maximum(self._frames[0], self._frames[1])
        sound = audio_to_float(self._audio.reshape(-1))
        info = {"lives": ale.lives(), "episode_frame_number": ale.getEpisodeFrameNumber()}
        return {"image": image, "sound": sound}, total_reward, terminated, truncated, info


def make_atari_env(
    game: str,
    *,
    frame_skip: int = 4,
    sticky_actions: float = 0.25,
    noop_max: int = 30,
    max_episode_steps: int = 4500,
    full_action_space: bool = False,
    render_mode: str | None = None,
) -> gym.Env:
    """One Atari environment with the dict observation of :func:`noisy_agents.envs.make`.

    Args:
        game: ale-py's ROM id, e.g. ``"frostbite"`` or ``"ms_pacman"``.
        frame_skip: emulator frames per agent step (the paper: 4).
        sticky_actions: probability that ALE repeats the previous action on a frame
            (Machado et al. 2018); 0 turns it off.
        noop_max: at most this many no-op frames on reset; 0 turns them off.
        max_episode_steps: agent steps before truncation (4500 x 4 = 18,000 frames).
        full_action_space: use all 18 actions instead of the game's minimal set.
        render_mode: ``"rgb_array"`` for colour frames from ``render()`` (videos).
    """
    for name, value in (("frame_skip", frame_skip), ("max_episode_steps", max_episode_steps)):
        if not is_integer(value) or value < 1:
            raise UserError(f"env option {name} must be a positive integer, got {value!r}")
    if not is_integer(noop_max) or noop_max < 0:
        raise UserError(f"env option noop_max must be an integer >= 0, got {noop_max!r}")
    if not is_number(sticky_actions) or not 0.0 <= sticky_actions <= 1.0:
        raise UserError(f"env option sticky_actions must be in [0, 1], got {sticky_actions!r}")
    env: gym.Env = AtariEnv(
        game=game,
        obs_type="grayscale",
        frameskip=1,
        repeat_action_probability=sticky_actions,
        full_action_space=full_action_space,
        sound_obs=True,
        render_mode=render_mode,
    )
    env = NoopReset(env, noop_max=noop_max)
    env = AudioFrameSkip(env, skip=frame_skip)
    env = hearing(env, sample_rate=ATARI_SAMPLE_RATE)
    env = gym.wrappers.TimeLimit(env, max_episode_steps=max_episode_steps)
    env.metadata = {**env.metadata, "sound_clip_seconds": frame_skip / 60.0}
    return env
