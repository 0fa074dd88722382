"""Any Gymnasium env that hears, in the standard observation of :func:`noisy_agents.envs.make`.

The contract: an env *hears* when its observation is a ``Dict`` with an image and a sound entry.

- image: ``uint8``, grayscale ``(H, W)`` or ``(H, W, 1)``, or RGB ``(H, W, 3)``; channel-first
  ``(1, H, W)`` and ``(3, H, W)`` are read too.
- sound: the audio this step produced, a fixed number of samples, mono ``(n,)`` or interleaved
  ``(n, channels)`` / channel-first ``(channels, n)`` with 1 or 2 channels; ``int16``
  (full scale 32768), ``uint8`` (silence at 128) or float in [-1, 1].
- the audio rate in ``env.metadata["sound_sample_rate"]`` or given to :func:`hearing`.

:func:`hearing` turns such an env into the one every reward module, the trainer, the sweeps and
the galleries use: ``{"image": uint8 (4, 84, 84), "sound": float32 (n,)}``. Stereo is mixed to
mono (the mean of the channels): the sound features and the paper's method use one channel, and a
mix keeps every event that either channel hears.
"""

from __future__ import annotations

from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from typing_extensions import override

from noisy_agents.errors import UserError

IMAGE_SIZE = 84
FRAME_STACK = 4


def audio_to_float(samples: np.ndarray) -> np.ndarray:
    """Audio samples as float32 in [-1, 1]: int16 over 32768, uint8 centred on 128, floats as
    they are (float32 ones are not copied)."""
    if samples.dtype == np.int16:
        return samples.astype(np.float32) / 32768.0
    if samples.dtype == np.uint8:
        return (samples.astype(np.float32) - 128.0) / 128.0
    return samples.astype(np.float32, copy=False)


class HearingObservation(gym.ObservationWrapper):
    """Keep an env's image and sound entries as ``{"image": uint8 (H, W), "sound": float32 (n,)}``.

    RGB images become ITU-R 601 luma (OpenCV's weights); stereo sound becomes the mean of its
    channels; other observation entries are dropped. See the module docstring for what is read.
    """

    def __init__(self, env: gym.Env, image_key: str = "image", sound_key: str = "sound") -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict):
            raise UserError(
                f"an env that hears observes a Dict with an image and a sound entry; "
                f"this one observes {space}"
            )
        for role, key in (("image", image_key), ("sound", sound_key)):
            if key not in space.spaces:
                raise UserError(
                    f"no {role} entry '{key}' in the observation (it has "
                    f"{', '.join(space.spaces)}); name it with {role}_key=..."
                )
        self.image_key, self.sound_key = image_key, sound_key
        self._image_layout, height, width = _image_layout(space.spaces[image_key])
        self._sound_layout, n_samples = _sound_layout(space.spaces[sound_key])
        self.observation_space = spaces.Dict(
            image=spaces.Box(0, 255, shape=(height, width), dtype=np.uint8),
            sound=spaces.Box(-1.0, 1.0, shape=(n_samples,), dtype=np.float32),
        )

    @override
    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            "image": self._gray(np.asarray(observation[self.image_key])),
            "sound": self._mono(np.asarray(observation[self.sound_key])),
        }

    def _gray(self, image: np.ndarray) -> np.ndarray:
        if self._image_layout == "hw":
            return image
        if self._image_layout == "chw":
            image = np.moveaxis(image, 0, -1)
        if image.shape[-1] == 1:
            return image[..., 0]
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)

    def _mono(self, sound: np.ndarray) -> np.ndarray:
        if self._sound_layout == "mono":
            return audio_to_float(sound)
        channel_axis = 1 if self._sound_layout == "channels_last" else 0
        return audio_to_float(sound).mean(axis=channel_axis, dtype=np.float32)


def _image_layout(space: gym.Space) -> tuple[str, int, int]:
    shape = getattr(space, "shape", None)
    if not isinstance(space, spaces.Box) or space.dtype != np.uint8 or shape is None:
        raise UserError(f"the image entry must be a uint8 Box, got {space}")
    if len(shape) == 2:
        return "hw", shape[0], shape[1]
    if len(shape) == 3 and shape[2] in (1, 3):
        return "hwc", shape[0], shape[1]
    if len(shape) == 3 and shape[0] in (1, 3):
        return "chw", shape[1], shape[2]
    raise UserError(
        f"the image entry must be (H, W), (H, W, 1|3) or (1|3, H, W), got shape {shape}"
    )


def _sound_layout(space: gym.Space) -> tuple[str, int]:
    shape = getattr(space, "shape", None)
    if not isinstance(space, spaces.Box) or shape is None:
        raise UserError(f"the sound entry must be a Box of samples, got {space}")
    if space.dtype not in (np.int16, np.uint8) and np.dtype(space.dtype).kind != "f":
        raise UserError(
            f"the sound entry must hold int16, uint8 or float samples, got {space.dtype}"
        )
    if len(shape) == 1:
        return "mono", shape[0]
    if len(shape) == 2 and shape[1] in (1, 2) and shape[0] > 2:
        return "channels_last", shape[0]
    if len(shape) == 2 and shape[0] in (1, 2) and shape[1] > 2:
        return "channels_first", shape[1]
    raise UserError(f"the sound entry must be (n,), (n, 1|2) or (1|2, n) samples, got {shape}")


class ResizeAndStackImages(gym.ObservationWrapper):
    """Resize ``image`` to ``size`` x ``size`` (area interpolation) and stack the last ``stack``.

    One wrapper for both because the dict observation rules out gymnasium's Box-only
    ``FrameStackObservation``; the stack is a ring buffer rolled once per step.
    """

    def __init__(self, env: gym.Env, size: int = IMAGE_SIZE, stack: int = FRAME_STACK) -> None:
        super().__init__(env)
        self.size = size
        self._stack = np.zeros((stack, size, size), dtype=np.uint8)
        self.observation_space = spaces.Dict(
            image=spaces.Box(0, 255, shape=(stack, size, size), dtype=np.uint8),
            sound=env.observation_space["sound"],
        )

    @override
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._stack[:] = self._resize(obs["image"])
        return {"image": self._stack.copy(), "sound": obs["sound"]}, info

    @override
    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self._stack[:-1] = self._stack[1:]
        self._stack[-1] = self._resize(observation["image"])
        return {"image": self._stack.copy(), "sound": observation["sound"]}

    def _resize(self, image: np.ndarray) -> np.ndarray:
        if image.shape == (self.size, self.size):
            return image
        return cv2.resize(image, (self.size, self.size), interpolation=cv2.INTER_AREA)


def hearing(
    env: gym.Env,
    *,
    image_key: str = "image",
    sound_key: str = "sound",
    sample_rate: int | None = None,
    image_size: int = IMAGE_SIZE,
    frame_stack: int = FRAME_STACK,
) -> gym.Env:
    """Wrap an env that hears into the standard observation (see the module docstring).

    Args:
        env: a Gymnasium env whose observation is a ``Dict`` holding an image and a sound.
        image_key: the observation entry holding the image.
        sound_key: the observation entry holding the audio of the last step.
        sample_rate: the audio rate in Hz; default ``env.metadata["sound_sample_rate"]``.
        image_size: side of the square grayscale images.
        frame_stack: number of most recent images stacked along the first axis.

    Returns:
        The wrapped env, observing ``{"image": uint8 (frame_stack, image_size, image_size),
        "sound": float32 (n,)}``, with ``metadata["sound_sample_rate"]`` set.
    """
    wrapped: gym.Env = HearingObservation(env, image_key=image_key, sound_key=sound_key)
    rate = sample_rate if sample_rate is not None else env.metadata.get("sound_sample_rate")
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
        raise UserError(
            f"the sound's sample rate is unknown (got {rate!r}); give sample_rate=<Hz> "
            "or set env.metadata['sound_sample_rate']"
        )
    for name, value in (("image_size", image_size), ("frame_stack", frame_stack)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UserError(f"{name} must be a positive integer, got {value!r}")
    wrapped = ResizeAndStackImages(wrapped, size=image_size, stack=frame_stack)
    wrapped.metadata = {**wrapped.metadata, "sound_sample_rate": int(rate)}
    return wrapped
