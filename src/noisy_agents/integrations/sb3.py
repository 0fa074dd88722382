"""Our intrinsic rewards in Stable-Baselines3: a VecEnv adapter and a rollout callback.

```python
from stable_baselines3 import PPO
from noisy_agents.integrations.sb3 import HearingVecEnv, IntrinsicRewardCallback

env = HearingVecEnv("Frostbite", num_envs=8, seed=0)
model = PPO("CnnPolicy", env, n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4,
            clip_range=0.1, ent_coef=0.01, gae_lambda=0.95, gamma=0.99)
model.learn(30_720, callback=IntrinsicRewardCallback("aep"))
```

The policy sees the image only, as in our trainer (the paper's agents act on what they see and
learn from what they hear): :class:`HearingVecEnv` observes ``image`` and passes each step's clip
in ``info["sound"]``. At each rollout's end :class:`IntrinsicRewardCallback` scores the buffer
with the module (``compute``), trains the module on it (``update``), normalises the rewards as
our trainer does (running std of the per-env discounted intrinsic return), writes them into the
buffer's rewards (replacing them, or added with ``int_coef`` to the extrinsic ones) and
recomputes SB3's returns and advantages.

The random-action rollouts a module asks for (a baseline's warm-up, ``aep-random-collection``'s
phase 1) run when training starts, before SB3's first step, as in our trainer
(:func:`~noisy_agents.rewards.random_rollouts.warm_up`): they are not in ``num_timesteps``, are
never scored, and SB3 makes the same updates with any method.

Differences from our trainer, by SB3's design: one value head, so intrinsic + extrinsic rewards
are summed into one episodic stream (ours: two heads, intrinsic non-episodic); intrinsic-only
returns are made non-episodic by ignoring episode starts when the advantages are recomputed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv
from typing_extensions import override

from noisy_agents.agent.normalization import IntrinsicRewardNormalizer
from noisy_agents.envs import make
from noisy_agents.rewards import EnvSpec, IntrinsicReward, Transitions, make_reward
from noisy_agents.rewards.random_rollouts import warm_up


class HearingVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over :func:`noisy_agents.envs.make`: observations are the ``image``
    stacks ``(4, 84, 84)``; ``info["sound"]`` is the clip the step produced (the episode's
    last one when it ended); ``info["terminal_observation"]``, ``info["TimeLimit.truncated"]``
    and ``info["episode"]`` as SB3's own VecEnvs give them."""

    def __init__(self, env: str, num_envs: int = 8, seed: int = 0, **options: Any) -> None:
        self.envs = make(env, num_envs=num_envs, seed=seed, **options)
        super().__init__(
            num_envs, self.envs.single_observation_space["image"], self.envs.single_action_space
        )
        self._actions: np.ndarray | None = None

    def spec(self) -> EnvSpec:
        """What a reward module needs to know about these envs."""
        return EnvSpec.of(self.envs)

    @override
    def reset(self) -> np.ndarray:
        seeds = [s for s in self._seeds if s is not None]
        obs, _ = self.envs.reset(seed=seeds or None)
        self._reset_seeds()
        return obs["image"]

    @override
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    @override
    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.envs.step(self._actions)
        ended = terminated | truncated
        infos: list[dict[str, Any]] = [{"sound": obs["sound"][e]} for e in range(self.num_envs)]
        for e in np.flatnonzero(ended):
            final = info["final_obs"][e]
            episode = info["final_info"]["episode"]
            infos[e].update(
                sound=final["sound"],
                terminal_observation=final["image"],
                **{"TimeLimit.truncated": bool(truncated[e] and not terminated[e])},
                episode={
                    "r": float(episode["r"][e]),
                    "l": int(episode["l"][e]),
                    "t": float(episode["t"][e]),
                },
            )
        return obs["image"], np.asarray(reward, dtype=np.float32), ended, infos

    @override
    def close(self) -> None:
        self.envs.close()

    @override
    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name, None) for _ in self._get_indices(indices)]

    @override
    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    @override
    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any):
        raise AttributeError(f"HearingVecEnv has no per-env method '{method_name}'")

    @override
    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    @override
    def get_images(self) -> list[np.ndarray | None]:
        return [None] * self.num_envs


class IntrinsicRewardCallback(BaseCallback):
    """Adds (or, for intrinsic-only, substitutes) a registry method's intrinsic reward to an SB3
    on-policy algorithm's rollouts (``PPO``, ``A2C``) on a :class:`HearingVecEnv`.

    Args:
        method: a name of :data:`noisy_agents.rewards.REWARDS` (``aep``, ``icm``, ``rnd``...).
        intrinsic_only: replace the extrinsic rewards (the paper's Figure 3 setting); else add.
        int_coef: weight of the normalised intrinsic reward.
        seed: the module's seed.
        reward_options: the method's options, as ``--reward-option`` takes them.

    The module's scalars go to SB3's logger under ``intrinsic/`` (and so to TensorBoard).
    :meth:`save` and :meth:`load` keep the module and the normaliser next to the model.
    """

    def __init__(
        self,
        method: str = "aep",
        intrinsic_only: bool = True,
        int_coef: float = 1.0,
        seed: int = 0,
        reward_options: dict[str, Any] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.method = method
        self.intrinsic_only = intrinsic_only
        self.int_coef = int_coef
        self.seed = seed
        self.reward_options = dict(reward_options or {})
        self.module: IntrinsicReward | None = None
        self.normalizer: IntrinsicRewardNormalizer | None = None
        self._pending_state: dict[str, Any] | None = None

    # ------------------------------------------------------------------- SB3's hooks
    def _init_callback(self) -> None:
        env = self.training_env
        if not isinstance(env.unwrapped, HearingVecEnv):
            raise TypeError(
                "IntrinsicRewardCallback needs a HearingVecEnv (it reads info['sound'])"
            )
        spec = env.unwrapped.spec()
        self.module = make_reward(
            self.method, spec, self.model.device, self.seed, **self.reward_options
        )
        if not self.module.trains_policy:
            raise ValueError(
                f"'{self.method}' is the random-policy reference, not a reward: compare with "
                "noisy-agents train --method random"
            )
        self.normalizer = IntrinsicRewardNormalizer(env.num_envs, self.model.gamma)
        if self._pending_state is not None:
            self._load_state(self._pending_state)
            self._pending_state = None
        self._heard = np.zeros((env.num_envs, spec.sound_samples), dtype=np.float32)
        self._steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._stage = self.module.reward_stage

    def _on_training_start(self) -> None:
        hearing = self.training_env.unwrapped
        rng = np.random.default_rng(self.seed)
        if warm_up(self.module, hearing.envs, self.model.n_steps, rng):
            # The scored episodes start afresh after the warm-up, as in our trainer.
            self.model._last_obs = self.training_env.reset()
            self.model._last_episode_starts = np.ones(self.training_env.num_envs, dtype=bool)

    def _on_rollout_start(self) -> None:
        self._steps = []

    def _on_step(self) -> bool:
        new_obs, dones, infos = self.locals["new_obs"], self.locals["dones"], self.locals["infos"]
        next_images = np.array(new_obs, copy=True)
        sounds = np.stack([info["sound"] for info in infos])
        for e in np.flatnonzero(dones):
            next_images[e] = infos[e]["terminal_observation"]
        self._steps.append((next_images, sounds, self._heard.copy()))
        # The next observation arrived with this step's clip, or with silence after a reset.
        self._heard = np.where(np.asarray(dones)[:, None], 0.0, sounds).astype(np.float32)
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        steps, num_envs = buffer.buffer_size, buffer.n_envs
        next_images, sounds, heard = (np.stack(parts) for parts in zip(*self._steps, strict=True))
        flat = steps * num_envs
        batch = Transitions(
            observations=torch.from_numpy(buffer.observations.reshape(flat, *buffer.obs_shape)),
            actions=torch.from_numpy(buffer.actions.reshape(flat)).long(),
            next_observations=torch.from_numpy(next_images.reshape(flat, *buffer.obs_shape)),
            sounds=torch.from_numpy(sounds.reshape(flat, -1)),
            num_envs=num_envs,
            observation_sounds=torch.from_numpy(heard.reshape(flat, -1)),
        )
        raw = self.module.compute(batch).reshape(steps, num_envs)
        if not torch.isfinite(raw).all():
            raise FloatingPointError(f"non-finite intrinsic reward from method '{self.method}'")
        losses = self.module.update(batch)
        intrinsic = self.normalizer(raw).numpy()
        if self.module.reward_stage != self._stage:  # another reward: its own statistics
            self._stage = self.module.reward_stage
            self.normalizer = IntrinsicRewardNormalizer(num_envs, self.model.gamma)

        if self.intrinsic_only:
            buffer.rewards[:] = self.int_coef * intrinsic
            buffer.episode_starts[:] = 0.0  # non-episodic intrinsic returns (Burda et al.)
            dones = np.zeros(num_envs, dtype=bool)
        else:
            buffer.rewards[:] += self.int_coef * intrinsic
            dones = self.locals["dones"]
        buffer.compute_returns_and_advantage(last_values=self.locals["values"], dones=dones)

        self.logger.record("intrinsic/reward_mean", float(raw.mean()))
        for key, value in {**losses, **self.module.metrics()}.items():
            self.logger.record(f"intrinsic/{key}", value)

    # ------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """The module's and the normaliser's state (tensors and numbers only)."""
        return {
            "method": self.method,
            "module": self.module.state_dict(),
            "normalizer": self.normalizer.state_dict(),
        }

    def _load_state(self, state: dict[str, Any]) -> None:
        if state["method"] != self.method:
            raise ValueError(f"the saved state is of method '{state['method']}', not {self.method}")
        self.module.load_state_dict(state["module"])
        self.normalizer.load_state_dict(state["normalizer"])
        self._stage = self.module.reward_stage

    def save(self, path: str | Path) -> Path:
        """Write the state to ``path`` (say ``model.zip``'s neighbour ``model.intrinsic.pt``)."""
        path = Path(path)
        torch.save(self.state_dict(), path)
        return path

    def load(self, path: str | Path) -> None:
        """Restore a :meth:`save` d state; before training starts, it waits for the module."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        if self.module is None:
            self._pending_state = state
        else:
            self._load_state(state)
