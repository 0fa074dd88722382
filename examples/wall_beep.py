"""Bring your own env that hears (docs/hearing-envs.md): a room whose walls beep when touched.

A dot moves in a square room. Touching a wall beeps at that wall's pitch, panned to its side:
left 440 Hz (left channel), right 660 Hz (right channel), top 880 Hz and bottom 1,100 Hz (both).
The observation is what many envs give: an RGB image under ``"pixels"`` and 50 ms of stereo
int16 audio under ``"audio"``; ``metadata["sound_sample_rate"]`` says 16 kHz. Nothing here knows
noisy-agents: ``envs.make("WallBeep-v0", image_key="pixels", sound_key="audio")`` makes it hear.

    python examples/wall_beep.py --steps 4096      # AEP on it; prints the event classes found
"""

from __future__ import annotations

import argparse
import tempfile
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

SAMPLE_RATE = 16_000
CLIP_SAMPLES = 800  # 50 ms
IMAGE_SIDE = 64
STEP_LENGTH = 0.06  # of the room's side, per step
#: Action -> (dx, dy); action 0 stays.
MOVES = np.array([(0, 0), (0, -1), (0, 1), (-1, 0), (1, 0)], dtype=np.float64) * STEP_LENGTH
#: Wall -> (pitch in Hz, left gain, right gain).
WALLS = {
    "left": (440.0, 1.0, 0.0),
    "right": (660.0, 0.0, 1.0),
    "top": (880.0, 0.7, 0.7),
    "bottom": (1100.0, 0.7, 0.7),
}


class WallBeepEnv(gym.Env[dict[str, np.ndarray], int]):
    """A dot in a square room; each wall beeps at its own pitch when the dot runs into it."""

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "sound_sample_rate": SAMPLE_RATE,
        "episode_counters": ("walls_touched",),  # a column of the trainer's episodes.csv
    }

    def __init__(self, render_mode: str | None = None) -> None:
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(len(MOVES))
        self.observation_space = spaces.Dict(
            pixels=spaces.Box(0, 255, (IMAGE_SIDE, IMAGE_SIDE, 3), np.uint8),
            audio=spaces.Box(-32768, 32767, (CLIP_SAMPLES, 2), np.int16),
        )
        time = np.arange(CLIP_SAMPLES) / SAMPLE_RATE
        fade = np.minimum(1.0, np.minimum(time, time[-1] - time) / 0.005)  # no clicks
        self._beeps = {
            wall: np.stack([left * tone, right * tone], axis=1)
            for wall, (pitch, left, right) in WALLS.items()
            for tone in [0.5 * fade * np.sin(2 * np.pi * pitch * time)]
        }
        self._position = np.full(2, 0.5)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._position = self.np_random.uniform(0.2, 0.8, size=2)
        return self._observation([]), {}

    def step(self, action: int):
        target = self._position + MOVES[int(action)]
        touched = [
            wall
            for wall, hit in (
                ("left", target[0] < 0.0),
                ("right", target[0] > 1.0),
                ("top", target[1] < 0.0),
                ("bottom", target[1] > 1.0),
            )
            if hit
        ]
        self._position = np.clip(target, 0.0, 1.0)
        return self._observation(touched), 0.0, False, False, {"walls_touched": len(touched)}

    def render(self) -> np.ndarray | None:
        return self._image() if self.render_mode == "rgb_array" else None

    def _observation(self, touched: list[str]) -> dict[str, np.ndarray]:
        sound = sum((self._beeps[wall] for wall in touched), np.zeros((CLIP_SAMPLES, 2)))
        audio = np.clip(sound * 32767, -32768, 32767).astype(np.int16)
        return {"pixels": self._image(), "audio": audio}

    def _image(self) -> np.ndarray:
        image = np.full((IMAGE_SIDE, IMAGE_SIDE, 3), 40, dtype=np.uint8)
        x, y = (self._position * (IMAGE_SIDE - 4)).astype(int)
        image[y : y + 4, x : x + 4] = (230, 60, 60)
        return image


gym.register("WallBeep-v0", entry_point=WallBeepEnv, max_episode_steps=200)


def main(argv: list[str] | None = None) -> None:
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.config import TrainConfig
    from noisy_agents.resolution import create_run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4096)
    parser.add_argument("--run-dir", default=None)
    args = parser.parse_args(argv)
    config = TrainConfig(
        env="WallBeep-v0",
        env_options={"image_key": "pixels", "sound_key": "audio"},
        method="aep",
        steps=args.steps,
        num_envs=8,
        reward_options={"collect_steps": args.steps // 2},
        vectorization="sync",
        run_dir=args.run_dir or tempfile.mkdtemp(prefix="wall-beep-"),
    )
    run = create_run(config.run_dir, config)
    Trainer(config, run).train()
    last = run.metrics_log().rows()[-1]
    print(f"AEP found {last['n_events']} event classes; run in {config.run_dir}")


if __name__ == "__main__":
    main()
