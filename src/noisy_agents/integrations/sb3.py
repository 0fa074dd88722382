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
learn from what they hear): :class:`HearingVecEnv` observes ``image``, passes each step's clip
in ``info["sound"]``, and records the steps as the reward modules take them. At each rollout's
end :class:`IntrinsicRewardCallback` scores and normalises the rollout and trains the module on
it, through the same :class:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline` as our
trainer (warm-up before SB3's first step, never in ``num_timesteps``; the same raw and
normalised rewards: ``tests/test_pipeline.py``), writes them into the buffer's rewards and
recomputes SB3's returns and advantages.

The one difference from our trainer, by SB3's design: one value head, so the buffer holds one
reward, :func:`~noisy_agents.intrinsic.pipeline.combine`'s: the intrinsic reward alone (the
default, ``extrinsic=False``; returns made non-episodic by ignoring episode starts) or, with
``extrinsic=True``, added to the clipped extrinsic reward in one episodic stream (ours: two
heads, the intrinsic one non-episodic).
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

from noisy_agents.envs import make
from noisy_agents.integrations import extrinsic_flag
from noisy_agents.intrinsic.pipeline import (
    IntrinsicRewardPipeline,
    clip_extrinsic,
    combine,
    logged_scalars,
    require_policy_learning,
)
from noisy_agents.intrinsic.protocol import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.intrinsic.recorder import TransitionRecorder, concatenate
from noisy_agents.rewards import make_reward


class HearingVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over :func:`noisy_agents.envs.make`: observations are the ``image``
    stacks ``(4, 84, 84)``; ``info["sound"]`` is the clip the step produced (the episode's
    last one when it ended); ``info["terminal_observation"]``, ``info["TimeLimit.truncated"]``
    and ``info["episode"]`` as SB3's own VecEnvs give them. Between :meth:`start_recording`
    and :meth:`recorded` it keeps the steps as reward modules take them (image and sound), and
    the rewards it returned (:meth:`recorded_rewards`).

    ``clip_reward``: the rewards it returns are clipped to [-1, 1] as our trainer's extrinsic
    stream (and SB3's ``AtariWrapper``) clips them, before SB3 adds its time-limit bootstraps;
    ``info["episode"]`` keeps the game's own returns. (With :class:`IntrinsicRewardCallback`
    the reward SB3 optimises is clipped either way.)
    """

    def __init__(
        self,
        env: str,
        num_envs: int = 8,
        seed: int = 0,
        clip_reward: bool = True,
        **options: Any,
    ) -> None:
        self.envs = make(env, num_envs=num_envs, seed=seed, **options)
        self.clip_reward = clip_reward
        #: The seed :func:`~noisy_agents.envs.make` built the envs with.
        self.env_seed = seed
        #: The seeds of SB3's first reset (``None``: it reset without), for :meth:`restart`.
        self._first_seeds: list[int] | None = None
        self._reset_before = False
        super().__init__(
            num_envs, self.envs.single_observation_space["image"], self.envs.single_action_space
        )
        self._actions: np.ndarray | None = None
        self._recorder = TransitionRecorder.for_env(self.envs)
        self._recorded: list[Transitions] | None = None
        self._recorded_rewards: list[np.ndarray] = []

    def spec(self) -> EnvSpec:
        """What a reward module needs to know about these envs."""
        return EnvSpec.of(self.envs)

    def start_recording(self) -> None:
        """Keep the steps from now on (dropping any kept before)."""
        self._recorded, self._recorded_rewards = [], []

    def recorded(self) -> Transitions:
        """The steps since :meth:`start_recording`, time-major."""
        if not self._recorded:
            raise RuntimeError("no step was recorded: call start_recording() and step first")
        return concatenate(self._recorded)

    def recorded_rewards(self) -> np.ndarray:
        """The rewards :meth:`step_wait` returned since :meth:`start_recording`, float32
        ``(steps, num_envs)``: SB3's buffer holds these plus its time-limit bootstraps."""
        if not self._recorded_rewards:
            raise RuntimeError("no step was recorded: call start_recording() and step first")
        return np.stack(self._recorded_rewards)

    @override
    def reset(self) -> np.ndarray:
        seeds = [s for s in self._seeds if s is not None] or None
        if not self._reset_before:
            self._first_seeds, self._reset_before = seeds, True
        obs, _ = self.envs.reset(seed=seeds)
        self._reset_seeds()
        self._recorder.start(obs)
        return obs["image"]

    def restart(self) -> np.ndarray:
        """Every env back where SB3's first :meth:`reset` put it (the seeded reset of
        :func:`~noisy_agents.envs.make`, then that reset's own seeds, if it had any); the first
        images. After a reward module's warm-up the scored episodes start here, where an arm
        without a warm-up starts them, as in our trainer (the warm-up has reset the envs with
        :func:`~noisy_agents.envs.make`'s seeds)."""
        obs, _ = self.envs.reset(seed=self._first_seeds)
        self._recorder.start(obs)
        return obs["image"]

    @override
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs)

    @override
    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, reward, terminated, truncated, info = self.envs.step(self._actions)
        step = self._recorder.record(self._actions, obs, terminated, truncated, info)
        if self._recorded is not None:
            self._recorded.append(step)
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
        reward = np.asarray(reward, dtype=np.float32)
        if self.clip_reward:
            reward = clip_extrinsic(reward)
        if self._recorded is not None:
            self._recorded_rewards.append(reward.copy())  # SB3 adds its bootstraps in place
        return obs["image"], reward, ended, infos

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
    """Substitutes (or, with ``extrinsic``, adds) a registry method's intrinsic reward for an
    SB3 on-policy algorithm's rollout rewards (``PPO``, ``A2C``) on a :class:`HearingVecEnv`.

    Args:
        method: a name of :data:`noisy_agents.rewards.REWARDS` (``aep``, ``icm``, ``rnd``...).
        extrinsic: also optimise the extrinsic reward, clipped (the trainer's ``--extrinsic``);
            ``False``, the default, optimises the intrinsic reward alone (the paper's Figure 3
            setting). The buffer's rewards become
            :func:`~noisy_agents.intrinsic.pipeline.combine`'s.
        int_coef: weight of the normalised intrinsic reward.
        seed: the module's seed.
        reward_options: the method's options, as ``--reward-option`` takes them.
        intrinsic_only: deprecated, the opposite of ``extrinsic`` (warns; goes in the next
            release).

    The module's scalars go to SB3's logger (and so to TensorBoard) under the trainer's names:
    ``intrinsic_reward_mean`` (the raw reward), the module's state (AEP's ``phase``,
    ``n_events``) and its losses as ``reward/<name>``
    (:func:`~noisy_agents.intrinsic.pipeline.logged_scalars`). :meth:`save` and :meth:`load` keep
    the pipeline's :meth:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline.state_dict`
    (the module and the normaliser) next to the model.
    """

    def __init__(
        self,
        method: str = "aep",
        *,
        extrinsic: bool = False,
        int_coef: float = 1.0,
        seed: int = 0,
        reward_options: dict[str, Any] | None = None,
        verbose: int = 0,
        intrinsic_only: bool | None = None,
    ) -> None:
        super().__init__(verbose)
        self.method = method
        self.extrinsic = extrinsic_flag(extrinsic, intrinsic_only, type(self).__name__)
        self.int_coef = int_coef
        self.seed = seed
        self.reward_options = dict(reward_options or {})
        self.rewards: IntrinsicRewardPipeline | None = None
        self._pending_state: dict[str, Any] | None = None

    @property
    def module(self) -> IntrinsicReward:
        """The method's reward module (built when training starts)."""
        if self.rewards is None:
            raise RuntimeError("the module is built when training starts")
        return self.rewards.module

    # ------------------------------------------------------------------- SB3's hooks
    def _init_callback(self) -> None:
        env = self.training_env
        if not isinstance(env.unwrapped, HearingVecEnv):
            raise TypeError(
                "IntrinsicRewardCallback needs a HearingVecEnv (it records image and sound)"
            )
        self._hearing = env.unwrapped
        module = make_reward(
            self.method, self._hearing.spec(), self.model.device, self.seed, **self.reward_options
        )
        require_policy_learning(module, "SB3's PPO")
        self.rewards = IntrinsicRewardPipeline(module, env.num_envs, self.model.gamma)
        if self._pending_state is not None:
            self.rewards.load_state_dict(self._pending_state)
            self._pending_state = None

    def _on_training_start(self) -> None:
        rng = np.random.default_rng(self.seed)
        if self.rewards.warm_up(
            self._hearing.envs, self.model.n_steps, rng, env_seed=self._hearing.env_seed
        ):
            # The scored episodes start afresh after the warm-up, as in our trainer.
            self.model._last_obs = self._hearing.restart()
            self.model._last_episode_starts = np.ones(self.training_env.num_envs, dtype=bool)

    def _on_rollout_start(self) -> None:
        self._hearing.start_recording()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buffer = self.model.rollout_buffer
        batch = self._hearing.recorded()
        raw, intrinsic = self.rewards.rewards(batch)
        losses = self.rewards.learn(batch)
        returned = self._hearing.recorded_rewards()
        buffer.rewards[:] = combine(
            intrinsic.numpy(),
            returned,
            self.extrinsic,
            self.int_coef,
            bootstraps=buffer.rewards - returned,  # what SB3 added at time-limit ends
        )
        if self.extrinsic:
            dones = self.locals["dones"]
        else:
            buffer.episode_starts[:] = 0.0  # non-episodic intrinsic returns (Burda et al.)
            dones = np.zeros(buffer.n_envs, dtype=bool)
        buffer.compute_returns_and_advantage(last_values=self.locals["values"], dones=dones)

        self.logger.record("intrinsic_reward_mean", float(raw.mean()))
        for key, value in logged_scalars(self.module, losses).items():
            self.logger.record(key, value)

    # ------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """The pipeline's state, as
        :meth:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline.state_dict` gives it."""
        return self.rewards.state_dict()

    def save(self, path: str | Path) -> Path:
        """Write :meth:`state_dict` to ``path`` (say ``model.zip``'s neighbour
        ``model.intrinsic.pt``)."""
        path = Path(path)
        torch.save(self.state_dict(), path)
        return path

    def load(self, path: str | Path) -> None:
        """Restore a :meth:`save` d state (a state of another method is refused); before
        training starts, it waits for the module."""
        state = torch.load(path, map_location="cpu", weights_only=True)
        if self.rewards is None:
            self._pending_state = state
        else:
            self.rewards.load_state_dict(state)
