"""The training loop: collect a rollout, reward it, update the reward module, then PPO.

Before step 0 the reward module gets the random-action rollouts it asks for (a baseline's
observation statistics, ``aep-random-collection``'s clips: ``rewards.random_rollouts.warm_up``),
never charged to ``--steps`` and never scored, so every arm makes the same PPO updates.

Read top to bottom, as CleanRL's ``ppo_atari.py``; every hyper-parameter is in ``TrainConfig``.
"""

from __future__ import annotations

import hashlib
import math
import random
import time
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv
from scipy.io import wavfile
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from noisy_agents import OPENMP_CHOSEN
from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.normalization import IntrinsicRewardNormalizer
from noisy_agents.agent.ppo import PPOSettings, ValueStream, gae, ppo_update
from noisy_agents.agent.rollout import Rollout
from noisy_agents.allocator import keep_freed_memory
from noisy_agents.config import TrainConfig
from noisy_agents.envs import (
    available_cores,
    env_seeds,
    make,
    make_single_env,
)
from noisy_agents.envs.replay import is_record
from noisy_agents.errors import UserError
from noisy_agents.nn import FRAME_DTYPES
from noisy_agents.provenance import resume_record, run_provenance
from noisy_agents.rewards import EnvSpec, Transitions, make_reward, reward_class
from noisy_agents.rewards.random_rollouts import warm_up
from noisy_agents.runs import RunDirectory
from noisy_agents.tracking import WandbTracker, make_tracker

#: What a resume that cannot replay its envs (see ``envs/replay.py``) still continues.
RESUMED_EPISODES = (
    "resuming with fresh episodes ({reason}): the model, optimiser, reward module and RNGs "
    "continue exactly, the episodes do not"
)
#: Episodes averaged into ``extrinsic_return_mean``.
RETURN_WINDOW = 20
#: Clips of a rollout that go to TensorBoard's audio tab at each periodic checkpoint.
TB_CLIPS = 3


class NonFiniteError(UserError):
    """A loss or reward became NaN/inf; the run stopped after saving a checkpoint."""


def select_device(name: str) -> torch.device:
    """The device for ``auto`` (CUDA when available), ``cpu`` or ``cuda``; ``cuda`` without a
    GPU raises :class:`UserError`."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError(
            "--device cuda was asked for but torch sees no CUDA device; use --device cpu"
        )
    return torch.device(name)


def preflight(config: TrainConfig) -> None:
    """Everything a run needs, checked before anything is created or started: the config's
    values, the device, the env and its options (one env is built and closed), the method and
    its options (built once on the CPU and dropped). Raises :class:`UserError`."""
    config.validate()
    select_device(config.device)
    env = make_single_env(config.env, **config.env_options)
    try:
        spec = EnvSpec.of(env)
    finally:
        env.close()
    make_reward(config.method, spec, torch.device("cpu"), config.seed, **config.reward_options)


def value_streams(config: TrainConfig) -> tuple[ValueStream, ...]:
    """Plain PPO: extrinsic only. Otherwise intrinsic, plus extrinsic with ``--extrinsic``.

    The extrinsic stream is the same in both (``gamma_ext``, ``ext_coef``), so plain PPO and an
    intrinsic method with ``--extrinsic`` differ only in the intrinsic stream.
    """
    extrinsic = ValueStream("ext", config.gamma_ext, episodic=True, advantage_coef=config.ext_coef)
    if reward_class(config.method).extrinsic_only:
        return (extrinsic,)
    intrinsic = ValueStream("int", config.gamma, episodic=False, advantage_coef=config.int_coef)
    if not config.extrinsic:
        return (intrinsic,)
    return (extrinsic, intrinsic)


def make_policy(config: TrainConfig, num_actions: int) -> ActorCritic:
    """The policy a run of ``config`` trains (and plays): one value head per value stream."""
    heads = tuple(stream.head for stream in value_streams(config))
    return ActorCritic(num_actions, heads, precision=config.precision)


class Trainer:
    """One run: builds envs, policy and reward module from a config, trains, logs, checkpoints."""

    def __init__(
        self,
        config: TrainConfig,
        run: RunDirectory,
        resume: bool = False,
        envs: VectorEnv | None = None,
    ) -> None:
        """``envs``: train on this vector env (observing ``image`` and ``sound`` as
        :func:`noisy_agents.envs.make`'s do, autoreset SAME_STEP) instead of one made from
        ``config.env``."""
        config.validate()
        self.config = config.resolved()
        self.run = run
        self._lock = run.lock()
        self.device = select_device(config.device)
        cores = config.torch_threads or available_cores()
        torch.set_num_threads(cores)
        keep_freed_memory()
        if config.vectorization == "shards" and cores > 1 and not OPENMP_CHOSEN:
            warnings.warn(
                "torch was imported before noisy_agents, so its OpenMP threads spin-wait and "
                "sharded envs run slower than sync ones; import noisy_agents first or set "
                "OMP_WAIT_POLICY=PASSIVE GOMP_SPINCOUNT=10000",
                stacklevel=2,
            )
        cpu_bfloat16 = config.precision == "bfloat16" and self.device.type == "cpu"
        if cpu_bfloat16 and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            warnings.warn(
                "this CPU has no bfloat16 instructions (AVX-512 BF16 or AMX): --precision "
                "bfloat16 is emulated here, about 10x slower than float32; use float32",
                stacklevel=2,
            )
        seed_everything(config.seed)

        self.envs = (
            envs
            if envs is not None
            else make(
                config.env,
                config.num_envs,
                config.seed,
                vectorization=config.vectorization,
                num_shards=cores if config.vectorization == "shards" else None,
                **config.env_options,
            )
        )
        spec = EnvSpec.of(self.envs)
        self.spec = spec
        self.reward = make_reward(
            config.method, spec, self.device, config.seed, **self.config.reward_options
        )
        self.streams = value_streams(config)
        #: ``random``: uniform actions throughout, and no PPO update.
        self.acts_randomly = not self.reward.trains_policy
        self.policy = make_policy(config, spec.num_actions).to(self.device)
        # fused: one kernel per tensor instead of several; the same update rule.
        self.optimizer = torch.optim.Adam(
            self.policy.parameters(), lr=config.learning_rate, eps=1e-5, fused=True
        )
        self.normalizer = IntrinsicRewardNormalizer(config.num_envs, config.gamma)
        self.ppo = PPOSettings(
            clip_coef=config.clip_coef,
            ent_coef=config.ent_coef,
            vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm,
            update_epochs=config.update_epochs,
            num_minibatches=config.num_minibatches,
        )
        # On the CPU whatever the device: its state then resumes on any machine.
        self.generator = torch.Generator().manual_seed(config.seed)
        self.action_rng = np.random.default_rng(config.seed)

        self.update = 0
        self.global_step = 0
        #: Random-action steps of the reward module's warm-up, before step 0 (not in global_step).
        self.warmup_steps = 0
        self.recent_returns: deque[float] = deque(maxlen=RETURN_WINDOW)
        #: The observation the envs stand at: (images, sounds), one row per env.
        self.next_observation: tuple[torch.Tensor, torch.Tensor]
        if resume:
            exact_reason = self._restore(run.load_checkpoint())
            run.record_resume(resume_record(self.update, self.global_step, exact_reason))
        else:
            self._observe(self.envs.reset()[0])
        self.reward_stage = self.reward.reward_stage
        self.metrics_log = run.metrics_log()
        self.episodes_log = run.episodes_log()
        self.metrics_log.create()
        self.episodes_log.create()
        if resume:
            # Rows written after the checkpoint would be duplicated by the resumed updates.
            self.metrics_log.keep_rows(lambda row: int(row["update"]) <= self.update)
            self.episodes_log.keep_rows(lambda row: int(row["global_step"]) <= self.global_step)
        # Scalars are logged at global_step: a resumed run drops what came after its checkpoint.
        self.writer = SummaryWriter(str(run.tensorboard), purge_step=self.global_step + 1)
        #: ``--track``'s experiment tracker (W&B), started with training.
        self.tracker: WandbTracker | None = None

    # ----------------------------------------------------------------------------- the loop
    def train(self) -> Path:
        """Train until ``config.steps`` agent steps; returns the run directory."""
        config = self.config
        T, E = config.rollout_steps, config.num_envs
        rollout = Rollout.empty(
            T,
            E,
            self.spec.observation_shape,
            self.spec.sound_samples,
            tuple(s.head for s in self.streams),
            self.device,
        )
        # Images reach a GPU from pinned memory without blocking; the action's copy back (which
        # the envs need) is the step's one synchronisation, after which the buffer is free again.
        staging = torch.empty(
            (E, *self.spec.observation_shape),
            dtype=torch.uint8,
            pin_memory=self.device.type == "cuda",
        )

        progress = tqdm(
            total=config.steps,
            initial=self.global_step,
            unit="step",
            disable=not config.progress,
            dynamic_ncols=True,
        )
        try:
            if self.update == 0:
                self._warm_up()
            self.tracker = make_tracker(
                config.track, self.run.path, config.to_dict(), self.run.provenance() or {}
            )
            next_image, next_sound = self.next_observation
            # Steps/s covers whole iterations (rollout, rewards, update, logging, checkpoint), so
            # that it compares with other trainers' wall-clock rates; not the warm-up.
            last_tick = time.perf_counter()
            while self.update < config.num_updates:
                if config.anneal_lr:
                    fraction = 1.0 - self.update / config.num_updates
                    self.optimizer.param_groups[0]["lr"] = fraction * config.learning_rate

                # 1. Collect a rollout.
                for t in range(T):
                    rollout.observations[t] = next_image
                    rollout.observation_sounds[t] = next_sound
                    with torch.inference_mode():
                        if self.acts_randomly:
                            action = torch.from_numpy(
                                self.action_rng.integers(0, self.spec.num_actions, E)
                            )
                        else:
                            images = self._on_device(next_image, staging)
                            action, log_prob, _, value = self.policy.act(images)
                            rollout.log_probs[t] = log_prob
                            for head, head_values in rollout.values.items():
                                head_values[t] = value[head]
                            action = action.cpu()
                    rollout.actions[t] = action
                    obs, reward, terminated, truncated, info = self.envs.step(action.numpy())
                    next_image = torch.from_numpy(obs["image"])
                    next_sound = torch.from_numpy(obs["sound"])
                    ended = np.logical_or(terminated, truncated)
                    rollout.next_observations[t] = next_image
                    rollout.sounds[t] = next_sound
                    rollout.extrinsic_rewards[t] = torch.from_numpy(
                        np.asarray(reward, dtype=np.float32)
                    )
                    rollout.dones[t] = torch.from_numpy(ended)
                    rollout.bootstraps[t] = 0.0
                    self.global_step += E
                    if ended.any():
                        self._end_episodes(t, ended, terminated, truncated, info, rollout)
                self.next_observation = (next_image, next_sound)

                # 2. Intrinsic reward of the rollout, then the reward module learns from it.
                batch = rollout.transitions()
                intrinsic_raw = self.reward.compute(batch).reshape(T, E)
                self._check_finite("intrinsic reward", intrinsic_raw)
                reward_metrics = self.reward.update(batch)
                self._check_finite(
                    "reward-module loss", torch.tensor(list(reward_metrics.values()))
                )
                module_metrics = self.reward.metrics()

                # 3. PPO on the rollout (the random-policy reference learns nothing).
                losses: dict[str, float] = {}
                if not self.acts_randomly:
                    losses = self._ppo(rollout, batch, next_image, intrinsic_raw)
                if self.reward.reward_stage != self.reward_stage:
                    # From the next rollout on the reward is another one (say AEP's phase 2) with
                    # another scale: its statistics start afresh, fed by its own rewards only
                    # (this rollout's old-kind rewards went through the old statistics above).
                    self.reward_stage = self.reward.reward_stage
                    self.normalizer = IntrinsicRewardNormalizer(E, config.gamma)
                self.update += 1

                now = time.perf_counter()
                steps_per_second = T * E / (now - last_tick)
                last_tick = now
                self._log(steps_per_second, intrinsic_raw, losses, reward_metrics, module_metrics)
                periodic = (
                    self.update % config.checkpoint_every == 0 or self.update == config.num_updates
                )
                self.run.save_checkpoint(
                    self._state(), self.update, periodic, config.keep_checkpoints
                )
                if periodic:
                    self.reward.save_artifacts(self.run.events)
                    if config.tb_audio:
                        self._log_audio(rollout.sounds, intrinsic_raw)
                progress.update(T * E)
                progress.set_postfix(
                    self._progress_fields(steps_per_second, module_metrics), refresh=False
                )
        except (NonFiniteError, FloatingPointError) as exc:
            # The reward module or PPO may have stepped on the bad values: latest.pt keeps the
            # last good state, and the bad one goes beside it for debugging.
            path = self.run.save_failure(self._state())
            raise NonFiniteError(
                f"{exc} at update {self.update + 1}; the state is saved to {path}, and "
                f"{self.run.latest_checkpoint.name} keeps update {self.update}"
            ) from None
        finally:
            progress.close()
            self.writer.close()
            if self.tracker is not None:
                self.tracker.close()
            self.envs.close()
            self._lock.close()
        return self.run.path

    # ------------------------------------------------------------------------- the pieces
    def _warm_up(self) -> None:
        """The reward module's random-action rollouts, before step 0; then the scored episodes
        start afresh, from the env seeds an arm without a warm-up starts from. Writes the run's
        provenance, which records the warm-up's length."""
        self.warmup_steps = warm_up(
            self.reward, self.envs, self.config.rollout_steps, self.action_rng
        )
        if self.warmup_steps:
            self.envs.reset(seed=env_seeds(self.config.seed, self.config.num_envs))
            self._observe(self.envs.reset()[0])
        if self.reward.random_actions:
            raise UserError(f"method '{self.config.method}' still asks for random actions")
        self.run.write_provenance(run_provenance(self.config, self.device, self.warmup_steps))

    def _end_episodes(self, t, ended, terminated, truncated, info, rollout: Rollout) -> None:
        """Log finished episodes; put the true final observation in place of the reset one."""
        final_obs = info["final_obs"]
        final_info = info["final_info"]
        for env_index in np.flatnonzero(ended):
            last = final_obs[env_index]
            rollout.next_observations[t, env_index] = torch.from_numpy(last["image"])
            rollout.sounds[t, env_index] = torch.from_numpy(last["sound"])
            episode_return = float(final_info["episode"]["r"][env_index])
            row = {
                "global_step": self.global_step,
                "env_index": int(env_index),
                "extrinsic_return": episode_return,
                "length": int(final_info["episode"]["l"][env_index]),
            }
            # An env's own per-episode counts (Billiard's collisions), from EpisodeCounters.
            counters = final_info.get("episode_counters", {})
            for name, values in counters.items():
                if not name.startswith("_") and counters[f"_{name}"][env_index]:
                    row[name] = values[env_index].item()
            self.episodes_log.append(row)
            self.recent_returns.append(episode_return)
            extrinsic = next((s for s in self.streams if s.head == "ext"), None)
            if truncated[env_index] and not terminated[env_index] and extrinsic is not None:
                # A time limit is not a real end: bootstrap the extrinsic return from it. A game
                # that ended on the time limit's last step did end: nothing follows it.
                with torch.no_grad():
                    image = torch.from_numpy(last["image"])[None].to(self.device)
                    rollout.bootstraps[t, env_index] = (
                        extrinsic.gamma * self.policy.values(image)["ext"].item()
                    )

    def _ppo(
        self,
        rollout: Rollout,
        batch: Transitions,
        next_image: torch.Tensor,
        intrinsic_raw: torch.Tensor,
    ) -> dict[str, float]:
        T, E = rollout.actions.shape
        values = {head: head_values.cpu() for head, head_values in rollout.values.items()}
        with torch.no_grad():
            next_values = {
                k: v.cpu() for k, v in self.policy.values(next_image.to(self.device)).items()
            }
        rewards = {}
        if "ext" in values:
            # Extrinsic rewards are clipped to [-1, 1] as Mnih et al. (bootstraps are values).
            rewards["ext"] = rollout.extrinsic_rewards.clamp(-1.0, 1.0) + rollout.bootstraps
        if "int" in values:
            rewards["int"] = self.normalizer(intrinsic_raw)
        advantages = torch.zeros((T, E))
        returns = {}
        fit: dict[str, float] = {}
        for stream in self.streams:
            adv, ret = gae(
                rewards[stream.head],
                values[stream.head],
                next_values[stream.head],
                rollout.dones,
                stream.gamma,
                self.config.gae_lambda,
                stream.episodic,
            )
            advantages += stream.advantage_coef * adv
            returns[stream.head] = ret.reshape(-1).to(self.device)
            fit[f"explained_variance_{stream.head}"] = explained_variance(values[stream.head], ret)
        frames = batch.frames(self.device, FRAME_DTYPES[self.config.precision])
        losses = ppo_update(
            self.policy,
            self.optimizer,
            self.ppo,
            frames,
            rollout.actions.reshape(-1).to(self.device),
            rollout.log_probs.reshape(-1).to(self.device),
            advantages.reshape(-1).to(self.device),
            returns,
            {k: v.reshape(-1) for k, v in rollout.values.items()},
            self.generator,
        )
        return {**losses, **fit}

    def _observe(self, observation: dict[str, np.ndarray]) -> None:
        self.next_observation = (
            torch.from_numpy(observation["image"]),
            torch.from_numpy(observation["sound"]),
        )

    def _on_device(self, images: torch.Tensor, staging: torch.Tensor) -> torch.Tensor:
        """``images`` on the policy's device; through pinned ``staging`` to a GPU."""
        if self.device.type == "cpu":
            return images
        return staging.copy_(images).to(self.device, non_blocking=True)

    def _check_finite(self, what: str, tensor: torch.Tensor) -> None:
        if not torch.isfinite(tensor).all():
            raise NonFiniteError(f"non-finite {what} from method '{self.config.method}'")

    def _log(
        self,
        sps: float,
        intrinsic_raw: torch.Tensor,
        losses: dict[str, float],
        reward_losses: dict[str, float],
        module_metrics: dict[str, float],
    ) -> None:
        returns = list(self.recent_returns)
        row: dict[str, Any] = {
            "update": self.update,
            "global_step": self.global_step,
            "sps": sps,
            "warmup_steps": self.warmup_steps,
            "intrinsic_reward_mean": intrinsic_raw.mean().item(),
            "extrinsic_return_mean": float(np.mean(returns)) if returns else math.nan,
            **module_metrics,
            **losses,
            **{f"reward/{k}": v for k, v in reward_losses.items()},
        }
        self.metrics_log.append(row)
        scalars = {
            key: value
            for key, value in row.items()
            if key != "update" and isinstance(value, int | float) and math.isfinite(value)
        }
        for key, value in scalars.items():
            self.writer.add_scalar(key, value, self.global_step)
        if self.tracker is not None:
            self.tracker.log(scalars, self.global_step)

    def _log_audio(self, sounds: torch.Tensor, intrinsic_raw: torch.Tensor) -> None:
        """TensorBoard's audio tab: the rollout's :data:`TB_CLIPS` clips of the highest
        intrinsic reward (``heard/``), and the event classes' example clips that the reward
        module has just saved in ``events/clips/`` (``events/``, AEP's family)."""
        clips = sounds.reshape(-1, sounds.shape[-1]).cpu()
        top = intrinsic_raw.reshape(-1).cpu().topk(min(TB_CLIPS, len(clips))).indices
        heard = [
            (f"heard/top_intrinsic_{rank}", clips[index].clamp(-1.0, 1.0), self.spec.sample_rate)
            for rank, index in enumerate(top.tolist())
        ]
        for path in sorted((self.run.events / "clips").glob("event_*.wav")):
            sample_rate, pcm = wavfile.read(path)
            clip = torch.from_numpy(pcm.astype(np.float32) / 32767.0)
            heard.append((f"events/{path.stem}", clip, sample_rate))
        for tag, clip, sample_rate in heard:
            self.writer.add_audio(tag, clip[None], self.global_step, sample_rate)
            if self.tracker is not None:
                self.tracker.audio(tag, clip.numpy(), sample_rate, self.global_step)

    def _progress_fields(self, sps: float, module_metrics: dict[str, float]) -> dict[str, Any]:
        returns = list(self.recent_returns)
        fields: dict[str, Any] = {"sps": f"{sps:.0f}"}
        fields.update({name: f"{value:g}" for name, value in module_metrics.items()})
        fields["return"] = f"{np.mean(returns):.1f}" if returns else "-"
        return fields

    # ------------------------------------------------------------------- checkpoints
    def _state(self) -> dict[str, Any]:
        return {
            "config": self.config.to_dict(),
            "update": self.update,
            "global_step": self.global_step,
            "warmup_steps": self.warmup_steps,
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "reward": self.reward.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "recent_returns": list(self.recent_returns),
            "envs": self._env_state(),
            "rng": {
                "torch": torch.get_rng_state(),
                # Action sampling on a GPU draws from the CUDA generators.
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
                "generator": self.generator.get_state(),
                "numpy": numpy_global_state(),
                "python": random.getstate(),
                "actions": self.action_rng.bit_generator.state,
            },
        }

    def _restore(self, state: dict[str, Any]) -> str | None:
        """Continue from a checkpoint; returns why the episodes could not be replayed
        (``None``: the resume is exact)."""
        try:
            changed = self.config.differences(TrainConfig.from_dict(state["config"]))
        except (UserError, TypeError):
            changed = ["(unreadable)"]
        if changed:
            raise UserError(
                f"the checkpoint was made with another config (differs in: {', '.join(changed)}); "
                "resume with the run's own config.json"
            )
        try:
            self.policy.load_state_dict(state["policy"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.reward.load_state_dict(state["reward"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise UserError(f"the checkpoint does not fit this run's models ({exc})") from None
        self.normalizer.load_state_dict(state["normalizer"])
        self.update, self.global_step = int(state["update"]), int(state["global_step"])
        self.warmup_steps = int(state.get("warmup_steps", 0))
        self.recent_returns.extend(state["recent_returns"])
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        # A GPU run resumed on a CPU-only machine has no use for them (and the reverse has none).
        if torch.cuda.is_available():
            for index, cuda_state in enumerate(rng.get("cuda", [])[: torch.cuda.device_count()]):
                torch.cuda.set_rng_state(cuda_state, index)
        self.generator.set_state(rng["generator"])
        name, keys, position, has_gauss, cached = rng["numpy"]
        np.random.set_state((name, np.array(keys, dtype=np.uint32), position, has_gauss, cached))
        random.setstate(rng["python"])
        self.action_rng.bit_generator.state = rng["actions"]
        return self._restore_envs(state.get("envs"))

    def _env_state(self) -> dict[str, list[Any]]:
        """What an exact resume needs of the envs: each one's replay record, and a digest of the
        observation it stands at, by which the resume checks the replay."""
        try:
            records = list(self.envs.get_attr("replay_record"))
        except AttributeError:  # envs given to the trainer, without ReplayableEpisodes
            records = [None] * self.config.num_envs
        return {"records": records, "digests": observation_digests(*self.next_observation)}

    def _restore_envs(self, saved: dict[str, list[Any]] | None) -> str | None:
        """Replay the envs to where they stood at the checkpoint; where that is not possible,
        start fresh episodes (seeded by the update) and say why (returned; ``None``: replayed)."""
        malformed = "the checkpoint's env records are malformed"
        known = saved if isinstance(saved, dict) else {}
        records, digests = known.get("records"), known.get("digests")
        if saved is None:
            reason = "the checkpoint predates replay records"
        elif not (
            isinstance(records, list)
            and isinstance(digests, list)
            and len(records) == len(digests) == self.config.num_envs
        ):
            reason = malformed
        elif None in records:
            reason = self.envs.metadata.get("not_replayable", "these envs keep no replay record")
        elif not all(is_record(record, self.spec.num_actions) for record in records):
            reason = malformed
        else:
            self.envs.set_attr("replay_record", records)
            self._observe(self.envs.reset()[0])
            replayed = observation_digests(*self.next_observation)
            differ = [i for i, digest in enumerate(digests) if digest != replayed[i]]
            if not differ:
                return None
            reason = f"env(s) {', '.join(map(str, differ))} replayed to other observations"
        warnings.warn(RESUMED_EPISODES.format(reason=reason), stacklevel=3)
        seeds = env_seeds(self.config.seed, self.config.num_envs, self.update)
        self._observe(self.envs.reset(seed=seeds)[0])
        return reason


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> float:
    """``1 - Var(target - predicted) / Var(target)``: 1 is a perfect value head, 0 no better than
    a constant, negative worse (CleanRL's diagnostic, on the rollout's values and returns)."""
    variance = target.var().item()
    if variance == 0:
        return math.nan
    return 1.0 - (target - predicted).var().item() / variance


def observation_digests(images: torch.Tensor, sounds: torch.Tensor) -> list[str]:
    """A short hash of each env's observation (image and sound bytes)."""
    return [
        hashlib.blake2b(
            image.numpy().tobytes() + sound.numpy().tobytes(), digest_size=16
        ).hexdigest()
        for image, sound in zip(images, sounds, strict=True)
    ]


def numpy_global_state() -> list[Any]:
    """NumPy's legacy global RNG state as plain Python values (checkpoints hold no arrays)."""
    name, keys, position, has_gauss, cached = np.random.get_state()
    return [name, keys.tolist(), int(position), int(has_gauss), float(cached)]


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators (all devices)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
