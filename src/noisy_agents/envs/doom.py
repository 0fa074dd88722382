"""ViZDoom scenarios that hear: ViZDoom's own Gymnasium env with its audio buffer, made standard.

Facts this module relies on (vizdoom 1.3.2 from PyPI, headless, measured here):

- The wheel ships no OpenAL: without the system's ``libopenal.so.1`` (Debian: ``libopenal1``)
  every audio buffer is silent zeros, so :func:`make_doom_env` refuses to start without it.
- openal-soft 1.19 aborts the process (``BiquadFilter_setParams: Assertion 'gain > 0.00001f'``)
  unless the game runs with ``+snd_efx 0`` (no reverb effects), which is always passed.
- The audio buffer holds the last ``frame_skip`` tics (35 tics/s), stereo int16: at 22,050 Hz and
  a skip of 4, ``(2520, 2)`` per agent step. A pistol shot is heard over ~5 steps.
- When an episode ends ViZDoom has no state to show: its Gymnasium env returns an all-zero
  observation for the last step. :class:`DoomEpisodeEnd` keeps the last image instead (its sound
  stays silent: the final tics' audio is not available), and reports a scenario's time-out as a
  truncation only (ViZDoom's env says ``terminated`` and ``truncated`` both).
"""

from __future__ import annotations

import ctypes
import difflib
import os
import re
import tempfile
from typing import Any

import gymnasium as gym
import numpy as np
from typing_extensions import override

from noisy_agents.checks import is_integer
from noisy_agents.envs.hearing import hearing
from noisy_agents.errors import UserError

#: The scenarios shipped with ViZDoom that one player can train on, by the name ``make`` takes
#: after ``Doom/``, with their config files.
DOOM_SCENARIOS: dict[str, str] = {
    "Basic": "basic.cfg",
    "BasicAudio": "basic_audio.cfg",
    "DeadlyCorridor": "deadly_corridor.cfg",
    "DefendTheCenter": "defend_the_center.cfg",
    "DefendTheLine": "defend_the_line.cfg",
    "HealthGathering": "health_gathering.cfg",
    "HealthGatheringSupreme": "health_gathering_supreme.cfg",
    "MyWayHome": "my_way_home.cfg",
    "PredictPosition": "predict_position.cfg",
    "RocketBasic": "rocket_basic.cfg",
    "TakeCover": "take_cover.cfg",
}
DOOM_TICS_PER_SECOND = 35
DOOM_SAMPLE_RATES = (11_025, 22_050, 44_100)
OPENAL_LIBRARY = "libopenal.so.1"


class DoomEpisodeEnd(gym.Wrapper):
    """The last step of a ViZDoom episode as Gymnasium means it.

    ViZDoom's env returns zeros for the observation of the step that ends an episode and flags
    a time-out as both ``terminated`` and ``truncated``. This wrapper returns the last image seen
    (with silence, as the final tics' audio is lost) and a time-out as ``truncated`` only, so that
    the trainer bootstraps it like any time limit.
    """

    def __init__(self, env: gym.Env, image_key: str = "screen") -> None:
        super().__init__(env)
        self.image_key = image_key
        self._last_image: np.ndarray | None = None

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_image = obs[self.image_key]
        return obs, info

    @override
    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            obs = {**obs, self.image_key: self._last_image}
        else:
            self._last_image = obs[self.image_key]
        return obs, reward, terminated and not truncated, truncated, info


def resolve_scenario(name: str) -> str | None:
    """``"Doom/DefendTheCenter"`` (or ``doom/defend_the_center``) -> ``"DefendTheCenter"``;
    ``None`` for a name that is not ``Doom/...``; an unknown scenario raises :class:`UserError`
    with the close ones."""
    match = re.fullmatch(r"doom[/:_-](.+)", name.strip(), flags=re.IGNORECASE)
    if match is None:
        return None
    wanted = re.sub(r"[^a-z0-9]", "", match.group(1).lower())
    by_canonical = {scenario.lower(): scenario for scenario in DOOM_SCENARIOS}
    if wanted in by_canonical:
        return by_canonical[wanted]
    close = difflib.get_close_matches(wanted, list(by_canonical), n=3, cutoff=0.5)
    known = [by_canonical[c] for c in close] or list(DOOM_SCENARIOS)
    raise UserError(
        f"unknown Doom scenario '{match.group(1)}'; use one of "
        + ", ".join(f"Doom/{scenario}" for scenario in known)
    )


def check_doom_runtime() -> None:
    """Raise :class:`UserError` unless vizdoom is installed and OpenAL can be loaded."""
    try:
        import vizdoom  # noqa: F401
    except ImportError as exc:
        raise UserError("Doom needs the vizdoom package: pip install 'noisy-agents[doom]'") from exc
    try:
        ctypes.CDLL(OPENAL_LIBRARY)
    except OSError as exc:
        raise UserError(
            f"ViZDoom plays no sound without the OpenAL runtime ({OPENAL_LIBRARY}): "
            "install it with 'apt-get install libopenal1' (Debian/Ubuntu)"
        ) from exc


def make_doom_env(
    scenario: str,
    *,
    frame_skip: int = 4,
    sample_rate: int = 22_050,
    max_episode_steps: int | None = None,
    skill: int | None = None,
    render_mode: str | None = None,
) -> gym.Env:
    """One ViZDoom scenario with the dict observation of :func:`noisy_agents.envs.make`.

    Actions are ViZDoom's ``Discrete`` set of single buttons plus no-op; images are the
    160x120 RGB screen as 84x84 grayscale; sound is the stereo buffer of the step's tics mixed to
    mono.

    Args:
        scenario: a key of :data:`DOOM_SCENARIOS`, e.g. ``"DefendTheCenter"``.
        frame_skip: tics per agent step (each repeats the action); all their audio is kept.
        sample_rate: ViZDoom's audio rate, one of 11025, 22050 or 44100 Hz.
        max_episode_steps: agent steps before truncation; default the scenario's own time-out.
        skill: the game's difficulty, 1 to 5; default the scenario's.
        render_mode: ``"rgb_array"`` for colour frames from ``render()`` (videos).
    """
    if isinstance(frame_skip, bool) or not isinstance(frame_skip, int) or frame_skip < 1:
        raise UserError(f"env option frame_skip must be a positive integer, got {frame_skip!r}")
    if sample_rate not in DOOM_SAMPLE_RATES:
        raise UserError(
            f"env option sample_rate must be one of {', '.join(map(str, DOOM_SAMPLE_RATES))}, "
            f"got {sample_rate!r}"
        )
    if max_episode_steps is not None and (
        not is_integer(max_episode_steps) or max_episode_steps < 1
    ):
        raise UserError(
            f"env option max_episode_steps must be a positive integer, got {max_episode_steps!r}"
        )
    if skill is not None and not (is_integer(skill) and 1 <= skill <= 5):
        raise UserError(f"env option skill must be an integer from 1 to 5, got {skill!r}")
    if render_mode not in (None, "rgb_array"):
        raise UserError(f"env option render_mode must be None or 'rgb_array', got {render_mode!r}")
    check_doom_runtime()
    import vizdoom
    from vizdoom.gymnasium_wrapper.base_gymnasium_env import VizdoomEnv

    game_options: dict[str, Any] = {
        "audio_buffer_enabled": True,
        "audio_sampling_rate": f"SR_{sample_rate}",
        "game_args": "+snd_efx 0",
        # ViZDoom writes its settings on exit, by default into the working directory.
        "doom_config_path": os.path.join(tempfile.gettempdir(), "noisy-agents-vizdoom.ini"),
        "screen_format": "RGB24",
        "screen_resolution": "RES_160X120",
    }
    if skill is not None:
        game_options["doom_skill"] = skill
    env: gym.Env = VizdoomEnv(
        os.path.join(vizdoom.scenarios_path, DOOM_SCENARIOS[scenario]),
        frame_skip=frame_skip,
        max_buttons_pressed=1,
        render_mode=render_mode,
        **game_options,
    )
    env = DoomEpisodeEnd(env, image_key="screen")
    env = hearing(env, image_key="screen", sound_key="audio", sample_rate=sample_rate)
    if max_episode_steps is not None:
        env = gym.wrappers.TimeLimit(env, max_episode_steps=max_episode_steps)
    env.metadata = {
        **env.metadata,
        "sound_clip_seconds": frame_skip / DOOM_TICS_PER_SECOND,
        # Measured: a fresh game replaying a segment's actions shows the same images, but the
        # clips of 24-34% of the following steps differ by up to 2 int16 steps.
        "not_replayable": "ViZDoom's OpenAL mixer carries state from episode to episode",
    }
    return env
