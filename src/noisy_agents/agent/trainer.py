"""The training loop: collect a rollout, reward it, train the reward module, then PPO.

Read top to bottom, as CleanRL's ``ppo_atari.py``; every hyper-parameter is in ``TrainConfig``.
Collecting is ``agent/collection.py``; what a checkpoint holds besides the models (RNGs, env
replay) is ``agent/checkpoint.py``; what is done around the reward module (warm-up,
normalisation, its restart at a reward-stage change) is the
:class:`~noisy_agents.rewards.pipeline.IntrinsicRewardPipeline` that the SB3 callback and the
vector wrapper use too.

Before step 0 the reward module gets the random-action rollouts it asks for (a baseline's
observation statistics), never charged to ``--steps`` and never scored, so every arm makes the
same PPO updates. A rollout the module asks to be acted at random (the random-policy reference,
``aep-random-collection``'s phase 1) is the run's own: scored, inside the budget, and followed
by no PPO update.
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections import deque
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from noisy_agents import OPENMP_CHOSEN
from noisy_agents.agent.checkpoint import (
    env_state,
    restore_envs,
    restore_rng,
    rng_state,
    seed_everything,
)
from noisy_agents.agent.collection import RolloutCollector
from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.ppo import PPOSettings, ValueStream, explained_variance, gae, ppo_update
from noisy_agents.agent.rollout import Rollout
from noisy_agents.allocator import keep_freed_memory
from noisy_agents.audio.wav import read_wav
from noisy_agents.config import TrainConfig
from noisy_agents.envs import available_cores, env_seeds, make, make_single_env
from noisy_agents.errors import UserError
from noisy_agents.nn import FRAME_DTYPES, select_device
from noisy_agents.provenance import resume_record, run_provenance
from noisy_agents.rewards import EnvSpec, Transitions, make_reward, reward_class
from noisy_agents.rewards.pipeline import IntrinsicRewardPipeline, NonFiniteError, clip_extrinsic
from noisy_agents.runs import RunDirectory
from noisy_agents.tracking import WandbTracker, make_tracker

#: Episodes averaged into ``extrinsic_return_mean``.
RETURN_WINDOW = 20
#: Without a progress bar (``progress=False``: logs, batch jobs), a line this often instead.
PROGRESS_LINE_SECONDS = 60.0
#: Clips of a rollout that go to TensorBoard's audio tab at each periodic checkpoint.
TB_CLIPS = 3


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


def check_rollout_memory(config: TrainConfig) -> None:
    """Refuse, before the envs are built (minutes, for thousands), a rollout larger than this
    machine's memory: ``num_envs x rollout_steps`` transitions are kept until each update. One
    env is built to learn the size of its observations."""
    probe = make_single_env(config.env, **config.env_options)
    try:
        spec = EnvSpec.of(probe)
    finally:
        probe.close()
    heads = tuple(stream.head for stream in value_streams(config))
    transition = Rollout.bytes_per_transition(
        spec.observation_shape, spec.sound_samples, heads, len(spec.sound_sources)
    )
    needed = config.rollout_steps * config.num_envs * transition
    memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if needed > memory:
        raise UserError(
            f"a rollout of {config.num_envs:,} envs x {config.rollout_steps} steps needs "
            f"{needed / 2**30:,.1f} GiB (a transition of {config.env} takes {transition:,} bytes:"
            f" two frame stacks and two sound clips), more than the {memory / 2**30:.1f} GiB of "
            "memory here: lower --num-envs or --rollout-steps"
        )


def make_policy(config: TrainConfig, num_actions: int) -> ActorCritic:
    """The policy a run of ``config`` trains (and plays): one value head per value stream."""
    heads = tuple(stream.head for stream in value_streams(config))
    return ActorCritic(num_actions, heads, precision=config.precision)


class Trainer:
    """One run: builds envs, policy and reward pipeline from a config, trains, logs,
    checkpoints, and marks the run finished."""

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
        self.config = config = config.resolved()
        self.run = run
        # A trainer that fails to start (a bad env or option, another process on the run)
        # leaves no env workers and no lock behind.
        with ExitStack() as on_failure:
            self._lock = run.lock()
            on_failure.callback(self._lock.close)
            self.device = select_device(config.device)
            cores = config.torch_threads or available_cores()
            torch.set_num_threads(cores)
            keep_freed_memory()
            self._warn_about_slow_settings(cores)
            seed_everything(config.seed)
            if envs is None:
                check_rollout_memory(config)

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
            if envs is None:
                on_failure.callback(self.envs.close)
            self.spec = EnvSpec.of(self.envs)
            module = make_reward(
                config.method, self.spec, self.device, config.seed, **config.reward_options
            )
            on_failure.pop_all()  # built: train() or close() releases them
        self.rewards = IntrinsicRewardPipeline(module, config.num_envs, config.gamma)
        self.streams = value_streams(config)
        self.policy = make_policy(config, self.spec.num_actions).to(self.device)
        # fused: one kernel per tensor instead of several; the same update rule.
        self.optimizer = torch.optim.Adam(
            self.policy.parameters(), lr=config.learning_rate, eps=1e-5, fused=True
        )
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
        extrinsic = next((s for s in self.streams if s.head == "ext"), None)
        self.collector = RolloutCollector(
            self.envs, self.device, self.action_rng, extrinsic.gamma if extrinsic else None
        )

        self.update = 0
        self.global_step = 0
        #: Random-action steps of the reward module's warm-up, before step 0 (not in global_step).
        self.warmup_steps = 0
        self.recent_returns: deque[float] = deque(maxlen=RETURN_WINDOW)
        #: The resume to add to provenance.json once this trainer trains (None: a fresh run).
        self._resume: dict[str, Any] | None = None
        if resume:
            run.provenance()  # a corrupt file stops the resume before anything is written
            exact_reason = self._restore(run.load_checkpoint())
            self._resume = resume_record(self.update, self.global_step, exact_reason)
        else:
            self.collector.start(self.envs.reset()[0])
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
        """Train until ``config.steps`` agent steps, then mark the run finished; returns the
        run directory."""
        config = self.config
        T, E = config.rollout_steps, config.num_envs
        rollout = Rollout.empty(
            T,
            E,
            self.spec.observation_shape,
            self.spec.sound_samples,
            tuple(s.head for s in self.streams),
            self.device,
            len(self.spec.sound_sources),
        )
        progress = tqdm(
            total=config.steps,
            initial=self.global_step,
            unit="step",
            disable=not config.progress,
            dynamic_ncols=True,
        )
        try:
            if self._resume is not None and not self.finished:  # a finished run trains nothing
                self.run.record_resume(self._resume)
            if self.update == 0:
                self._warm_up()
            self.tracker = make_tracker(
                config.track, self.run.path, config.to_dict(), self.run.provenance() or {}
            )
            # Steps/s covers whole iterations (rollout, rewards, update, logging, checkpoint), so
            # that it compares with other trainers' wall-clock rates; not the warm-up.
            last_tick = last_line = time.perf_counter()
            while self.update < config.num_updates:
                if config.anneal_lr:
                    fraction = 1.0 - self.update / config.num_updates
                    self.optimizer.param_groups[0]["lr"] = fraction * config.learning_rate

                # 1. Collect a rollout, with the policy or at random as the module asks.
                acting_randomly = self.rewards.module.acting_randomly
                episodes = self.collector.collect(rollout, None if acting_randomly else self.policy)
                start_step = self.global_step
                self.global_step += T * E
                for episode in episodes:
                    self._log_episode(start_step + (episode.pop("t") + 1) * E, episode)

                # 2. Intrinsic rewards of the rollout, then the reward module learns from it.
                batch = rollout.transitions()
                intrinsic_raw, intrinsic = self.rewards.rewards(batch)
                reward_losses = self.rewards.learn(batch)
                module_metrics = self.rewards.module.metrics()

                # 3. Advantages and PPO, unless the rollout was acted at random.
                losses: dict[str, float] = {}
                if not acting_randomly:
                    losses = self._ppo(rollout, batch, intrinsic)
                self.update += 1

                # 4. Log and checkpoint.
                now = time.perf_counter()
                steps_per_second = T * E / (now - last_tick)
                last_tick = now
                self._log(steps_per_second, intrinsic_raw, losses, reward_losses, module_metrics)
                periodic = (
                    self.update % config.checkpoint_every == 0 or self.update == config.num_updates
                )
                self.run.save_checkpoint(
                    self._state(), self.update, periodic, config.keep_checkpoints
                )
                if periodic:
                    self.rewards.module.save_artifacts(self.run.events)
                    if config.tb_audio:
                        self._log_audio(rollout.sounds, intrinsic_raw)
                fields = self._progress_fields(steps_per_second, module_metrics)
                progress.update(T * E)
                progress.set_postfix(fields, refresh=False)
                if not config.progress and now - last_line >= PROGRESS_LINE_SECONDS:
                    last_line = now
                    done = f"{self.global_step:,}/{config.steps:,} steps"
                    values = " ".join(f"{name}={value}" for name, value in fields.items())
                    print(f"update {self.update}/{config.num_updates}, {done}: {values}",
                          file=sys.stderr, flush=True)  # fmt: skip
            self.run.mark_finished(self.global_step)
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
            if self.tracker is not None:
                self.tracker.close()
            self.close()
        return self.run.path

    @property
    def finished(self) -> bool:
        """Whether the run has trained to its last update."""
        return self.update >= self.config.num_updates

    def close(self) -> None:
        """Release the envs, the TensorBoard writer and the run directory's lock (``train``
        does when it ends; call it for a trainer that will not train)."""
        self.writer.close()
        self.envs.close()
        self._lock.close()

    # ------------------------------------------------------------------------- the pieces
    def _warm_up(self) -> None:
        """The reward module's random-action rollouts, before step 0; then the scored episodes
        start afresh, from the env seeds an arm without a warm-up starts from. Writes the run's
        provenance, which records the warm-up's length."""
        config = self.config
        self.warmup_steps = self.rewards.warm_up(self.envs, config.rollout_steps, self.action_rng)
        if self.warmup_steps:
            self.envs.reset(seed=env_seeds(config.seed, config.num_envs))
            self.collector.start(self.envs.reset()[0])
        if self.rewards.module.random_actions:
            raise UserError(f"method '{config.method}' still asks for random actions")
        self.run.write_provenance(run_provenance(config, self.device, self.warmup_steps))

    def _ppo(
        self, rollout: Rollout, batch: Transitions, intrinsic: torch.Tensor
    ) -> dict[str, float]:
        """GAE per value stream, their weighted advantages, and the PPO update on ``batch``'s
        frames (converted once for the reward module and PPO alike)."""
        T, E = rollout.actions.shape
        values = {head: head_values.cpu() for head, head_values in rollout.values.items()}
        next_image, _ = self.collector.observation
        with torch.no_grad():
            next_values = {
                k: v.cpu() for k, v in self.policy.values(next_image.to(self.device)).items()
            }
        rewards = {}
        if "ext" in values:  # bootstraps are values, not rewards: not clipped
            rewards["ext"] = clip_extrinsic(rollout.extrinsic_rewards) + rollout.bootstraps
        if "int" in values:
            rewards["int"] = intrinsic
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

    def _log_episode(self, global_step: int, episode: dict[str, Any]) -> None:
        self.episodes_log.append({"global_step": global_step, **episode})
        self.recent_returns.append(episode["extrinsic_return"])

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
            sample_rate, samples = read_wav(path)
            clip = torch.from_numpy(samples)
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

    def _warn_about_slow_settings(self, cores: int) -> None:
        config = self.config
        if config.vectorization == "shards" and cores > 1 and not OPENMP_CHOSEN:
            warnings.warn(
                "torch was imported before noisy_agents, so its OpenMP threads spin-wait and "
                "sharded envs run slower than sync ones; import noisy_agents first or set "
                "OMP_WAIT_POLICY=PASSIVE GOMP_SPINCOUNT=10000",
                stacklevel=3,
            )
        cpu_bfloat16 = config.precision == "bfloat16" and self.device.type == "cpu"
        if cpu_bfloat16 and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            warnings.warn(
                "this CPU has no bfloat16 instructions (AVX-512 BF16 or AMX): --precision "
                "bfloat16 is emulated here, about 10x slower than float32; use float32",
                stacklevel=3,
            )

    # ------------------------------------------------------------------- checkpoints
    def _state(self) -> dict[str, Any]:
        return {
            "config": self.config.to_dict(),
            "update": self.update,
            "global_step": self.global_step,
            "warmup_steps": self.warmup_steps,
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "reward": self.rewards.module.state_dict(),
            "normalizer": self.rewards.normalizer.state_dict(),
            "recent_returns": list(self.recent_returns),
            "envs": env_state(self.envs, self.collector.observation),
            "rng": rng_state(self.generator, self.action_rng),
        }

    def _restore(self, state: dict[str, Any]) -> str | None:
        """Continue from a checkpoint; returns why the episodes could not be replayed
        (``None``: the resume is exact)."""
        try:
            changed = self.config.differences(TrainConfig.from_saved(state["config"]))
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
            self.rewards.load_state_dict(
                {"module": state["reward"], "normalizer": state["normalizer"]}
            )
        except (RuntimeError, KeyError, ValueError) as exc:
            raise UserError(f"the checkpoint does not fit this run's models ({exc})") from None
        self.update, self.global_step = int(state["update"]), int(state["global_step"])
        self.warmup_steps = int(state.get("warmup_steps", 0))
        self.recent_returns.extend(state["recent_returns"])
        restore_rng(state["rng"], self.generator, self.action_rng)
        observation, reason = restore_envs(
            self.envs, state.get("envs"), self.config.seed, self.update
        )
        self.collector.start(observation)
        return reason
