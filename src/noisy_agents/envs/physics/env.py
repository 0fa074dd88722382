"""``BilliardEnv``: the Gymnasium face of the Billiard world."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from typing_extensions import override

from noisy_agents.checks import is_integer, is_number
from noisy_agents.envs.physics.impact_sound import ImpactSynth, pair_contact_time
from noisy_agents.envs.physics.materials import OBJECT_MATERIALS
from noisy_agents.envs.physics.world import TIME_STEP_S, BilliardWorld, Collision
from noisy_agents.errors import UserError

SAMPLE_RATE = 44_100
#: One agent step repeats its action for 4 physics/control steps of 12.5 ms, as the paper repeats
#: each action 4 times, and hears the 50 ms of sound that the paper's agent heard.
CONTROL_REPEAT = 4
STEP_SECONDS = CONTROL_REPEAT * TIME_STEP_S
CLIP_SAMPLES = round(STEP_SECONDS * SAMPLE_RATE)
FRAME_SIZE = 84
#: Physics steps run at reset before the first observation, so that the bodies' first touch of
#: the felt is neither heard nor seen.
SETTLE_STEPS = 8
#: The kinds of contact Billiard counts per episode (their sum is ``collisions``): the agent
#: hitting an object, objects hitting each other, the agent or an object hitting a cushion, and
#: anything bouncing on the felt.
CONTACT_KINDS = (
    "agent_object_contacts",
    "object_object_contacts",
    "agent_cushion_contacts",
    "object_cushion_contacts",
    "felt_contacts",
)
MAX_OBJECTS = 8
#: Overall loudness: a full-speed (1 m/s) hit of the agent on a metal object peaks near 0.5.
SOUND_GAIN = 0.35
#: Action i < 8 drives the agent towards angle i * 45 degrees on the table (0: +x, to the right of
#: the camera's view; 2: +y, away from the camera); action 8 stops it.
ACTION_DIRECTIONS = np.array(
    [(math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)) for k in range(8)] + [(0.0, 0.0)]
)
STOP_ACTION = 8


class BilliardEnv(gym.Env[dict[str, np.ndarray], int]):
    """A red sphere on a billiard table with objects of different shapes and materials.

    Collisions make modal impact sounds that depend on both bodies' materials and on how hard they
    hit (see :mod:`noisy_agents.envs.physics.impact_sound`). The observation is
    ``{"image": uint8 (84, 84), "sound": float32 (2205,)}``: the grayscale frame of a fixed angled
    camera and the 50 ms of audio at 44,100 Hz that this step produced, including the tails of
    earlier impacts. The extrinsic reward is always 0. ``envs.make("Billiard")`` stacks the last
    4 frames with :func:`noisy_agents.envs.hearing.hearing`, as for every env that hears.

    Args:
        num_objects: number of movable objects (1 to 8), placed by the seed.
        materials: materials to draw the objects from; objects take distinct materials while
            there are enough. Default: wood, metal, rubber, glass, plastic, stone, ceramic,
            cardboard.
        max_episode_steps: agent steps before ``truncated`` is True.
        agent_speed: speed (m/s) the agent drives at under a move action.
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: ``(width, height)`` of :meth:`render`'s RGB frames.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": round(1.0 / STEP_SECONDS),
        "sound_sample_rate": SAMPLE_RATE,
        # Counted per episode into episodes.csv (envs.counters.EpisodeCounters): every audible
        # contact, and each kind of contact (agent_object_contacts: what the paper's claim is
        # about, the agent interacting with objects).
        "episode_counters": ("collisions", *CONTACT_KINDS),
        # Each step's contacts of each kind label its clip (Transitions.sound_sources), so that
        # AEP's event classes can be read as the contacts they hear.
        "sound_sources": CONTACT_KINDS,
    }

    def __init__(
        self,
        num_objects: int = 6,
        materials: Sequence[str] = OBJECT_MATERIALS,
        max_episode_steps: int = 500,
        agent_speed: float = 1.0,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (320, 240),
    ) -> None:
        _check_options(
            num_objects, materials, max_episode_steps, agent_speed, render_mode, render_size
        )
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.agent_speed = agent_speed
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.action_space = spaces.Discrete(len(ACTION_DIRECTIONS))
        self.observation_space = spaces.Dict(
            image=spaces.Box(0, 255, (FRAME_SIZE, FRAME_SIZE), np.uint8),
            sound=spaces.Box(-1.0, 1.0, (CLIP_SAMPLES,), np.float32),
        )
        self.synth = ImpactSynth(SAMPLE_RATE, CLIP_SAMPLES, gain=SOUND_GAIN)
        self.world = BilliardWorld(self.synth, num_objects, materials)
        self._steps = 0

    @override
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.world.build(self.np_random)
        for _ in range(SETTLE_STEPS):
            self.world.step((0.0, 0.0))
        self.synth.reset()
        self._steps = 0
        obs = {"image": self._gray_frame(), "sound": np.zeros(CLIP_SAMPLES, dtype=np.float32)}
        return obs, self._info([])

    @override
    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        target = ACTION_DIRECTIONS[int(action)] * self.agent_speed
        velocity = (float(target[0]), float(target[1]))
        collisions: list[Collision] = []
        for k in range(CONTROL_REPEAT):
            for hit in self.world.step(velocity):
                a, b = hit.body_a.resonator, hit.body_b.resonator
                contact = _pair_contact_time(hit)
                self.synth.add_impact(
                    k * CLIP_SAMPLES // CONTROL_REPEAT, (a, b), hit.impulse, contact
                )
                collisions.append(hit)
        self._steps += 1
        obs = {"image": self._gray_frame(), "sound": self.synth.pop_clip()}
        truncated = self._steps >= self.max_episode_steps
        return obs, 0.0, False, truncated, self._info(collisions)

    def render(self) -> np.ndarray | None:
        """An RGB frame ``(height, width, 3)`` uint8 when ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        return self.world.render(*self.render_size)

    @override
    def close(self) -> None:
        self.world.close()

    def _gray_frame(self) -> np.ndarray:
        rgb = self.world.render(FRAME_SIZE, FRAME_SIZE).astype(np.uint16)
        # ITU-R 601 luma in integer arithmetic: weights 77/150/29 out of 256.
        return ((rgb[:, :, 0] * 77 + rgb[:, :, 1] * 150 + rgb[:, :, 2] * 29) >> 8).astype(np.uint8)

    def _info(self, collisions: list[Collision]) -> dict[str, Any]:
        position, _ = self.world.agent_state()
        kinds = [contact_kind(c.body_a.name, c.body_b.name) for c in collisions]
        return {
            "collisions": len(collisions),
            **{kind: kinds.count(kind) for kind in CONTACT_KINDS},
            "collision_pairs": [(c.body_a.name, c.body_b.name) for c in collisions],
            "collision_materials": [(c.body_a.material, c.body_b.material) for c in collisions],
            "collision_impulses": [c.impulse for c in collisions],
            "agent_position": position[:2].astype(np.float32),
        }


def contact_kind(name_a: str, name_b: str) -> str:
    """Which of :data:`CONTACT_KINDS` a collision between bodies named ``name_a`` and
    ``name_b`` (:class:`~noisy_agents.envs.physics.world.Body` names) is."""
    roles = sorted(_role(name) for name in (name_a, name_b))
    if "felt" in roles:
        return "felt_contacts"
    return {
        ("agent", "object"): "agent_object_contacts",
        ("object", "object"): "object_object_contacts",
        ("agent", "cushion"): "agent_cushion_contacts",
        ("cushion", "object"): "object_cushion_contacts",
    }[tuple(roles)]


def _role(name: str) -> str:
    return name if name in ("agent", "felt", "cushion") else "object"


def _pair_contact_time(hit: Collision) -> float:
    return pair_contact_time(hit.body_a.resonator.modes, hit.body_b.resonator.modes, hit.impulse)


def _check_options(
    num_objects: int,
    materials: Sequence[str],
    max_episode_steps: int,
    agent_speed: float,
    render_mode: str | None,
    render_size: tuple[int, int],
) -> None:
    if not is_integer(num_objects) or not 1 <= num_objects <= MAX_OBJECTS:
        raise UserError(
            f"num_objects must be an integer from 1 to {MAX_OBJECTS}, got {num_objects!r}"
        )
    if isinstance(materials, str) or len(materials) == 0:
        raise UserError(
            f"materials must be a non-empty list of names from {', '.join(OBJECT_MATERIALS)}"
        )
    unknown = [m for m in materials if m not in OBJECT_MATERIALS]
    if unknown:
        raise UserError(
            f"unknown material {unknown[0]!r}; use names from {', '.join(OBJECT_MATERIALS)}"
        )
    if not is_integer(max_episode_steps) or max_episode_steps < 1:
        raise UserError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
    if not is_number(agent_speed) or not agent_speed > 0:
        raise UserError(f"agent_speed must be a positive speed in m/s, got {agent_speed!r}")
    if render_mode not in (None, *BilliardEnv.metadata["render_modes"]):
        raise UserError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    if len(render_size) != 2 or min(render_size) < 16:
        raise UserError(
            f"render_size must be (width, height) of at least 16 pixels, got {render_size!r}"
        )
