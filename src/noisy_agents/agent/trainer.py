"""The training loop: collect a rollout, reward it, train the reward module, then PPO.

Read top to bottom, as CleanRL's ``ppo_atari.py``; every hyper-parameter is in ``TrainConfig``.
Collecting is ``agent/collection.py``; what a checkpoint holds besides the models (RNGs, env
replay) is ``agent/checkpoint.py``; what is done around the reward module (warm-up,
normalisation, its restart at a reward-stage change) is the
:class:`~noisy_agents.intrinsic.pipeline.IntrinsicRewardPipeline` that the SB3 callback and the
vector wrapper use too.

Before step 0 the reward module gets the random-action rollouts it asks for (a baseline's
observation statistics), never charged to ``--steps`` and never scored, so every arm makes the
same PPO updates. A rollout the module asks to be acted at random (the random-policy reference,
``aep-random-collection``'s phase 1) is the run's own: scored, inside the budget, and followed
by no PPO update.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from gymnasium.vector import VectorEnv

from noisy_agents.agent.checkpoint import (
    check_same_config,
    env_state,
    load_models,
    restore_envs,
    restore_rng,
    rng_state,
)
from noisy_agents.agent.ppo import PPOBatch, ppo_update, stream_advantages
from noisy_agents.agent.rollout import Rollout
from noisy_agents.agent.setup import build_training
from noisy_agents.agent.sinks import Progress, TrainingLog
from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.pipeline import NonFiniteError, clip_extrinsic, logged_scalars
from noisy_agents.intrinsic.protocol import Transitions
from noisy_agents.nn import FRAME_DTYPES
from noisy_agents.provenance import resume_record, run_provenance
from noisy_agents.resolution import resolve_config
from noisy_agents.runs import RunDirectory


class Trainer:
    """One run: builds envs, policy and reward pipeline from a config
    (:func:`~noisy_agents.agent.setup.build_training`), trains, logs, checkpoints, and marks
    the run finished."""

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
        self.config = config = resolve_config(config)
        self.run = run
        parts = build_training(config, run, envs)
        self._lock = parts.lock
        self.device, self.envs, self.spec = parts.device, parts.envs, parts.spec
        self.rewards, self.streams = parts.rewards, parts.streams
        self.policy, self.optimizer, self.ppo = parts.policy, parts.optimizer, parts.ppo
        self.generator, self.action_rng = parts.generator, parts.action_rng
        self.policy_actor, self.uniform_actor = parts.policy_actor, parts.uniform_actor
        self.collector, self.rollout = parts.collector, parts.rollout
        self.update = 0
        self.global_step = 0
        #: Random-action steps of the reward module's warm-up, before step 0 (not in global_step).
        self.warmup_steps = 0
        #: The resume to add to provenance.json once this trainer trains (None: a fresh run).
        self._resume: dict[str, Any] | None = None
        state = None
        if resume:
            run.provenance()  # a corrupt file stops the resume before anything is written
            state = run.load_checkpoint()
            exact_reason = self._restore(state)
            self._resume = resume_record(self.update, self.global_step, exact_reason)
        else:
            self.collector.start(self.envs.reset()[0])
        self.log = TrainingLog(run, (self.update, self.global_step) if resume else None)
        if state is not None:
            self.log.recent_returns.extend(state["recent_returns"])

    # ----------------------------------------------------------------------------- the loop
    def train(self) -> Path:
        """Train until ``config.steps`` agent steps, then mark the run finished; returns the
        run directory."""
        config, rollout = self.config, self.rollout
        T, E = config.rollout_steps, config.num_envs
        progress = Progress(config.steps, config.num_updates, self.global_step, config.progress)
        try:
            if self._resume is not None and not self.finished:  # a finished run trains nothing
                self.run.record_resume(self._resume)
            if self.update == 0:
                self._warm_up()
            self.log.start_tracking(config.track, config.to_dict())
            # Steps/s covers whole iterations (rollout, rewards, update, logging, checkpoint), so
            # that it compares with other trainers' wall-clock rates; not the warm-up.
            last_tick = time.perf_counter()
            while self.update < config.num_updates:
                if config.anneal_lr:
                    fraction = 1.0 - self.update / config.num_updates
                    self.optimizer.param_groups[0]["lr"] = fraction * config.learning_rate

                # 1. Collect a rollout, with the policy or at random as the module asks.
                acting_randomly = self.rewards.module.acting_randomly
                actor = self.uniform_actor if acting_randomly else self.policy_actor
                episodes = self.collector.collect(rollout, actor)
                start_step = self.global_step
                self.global_step += T * E
                for episode in episodes:
                    self.log.episode(start_step + (episode.pop("t") + 1) * E, episode)

                # 2. Intrinsic rewards of the rollout, then the reward module learns from it.
                batch = rollout.transitions()
                intrinsic_raw, intrinsic = self.rewards.rewards(batch)
                reward_scalars = logged_scalars(self.rewards.module, self.rewards.learn(batch))

                # 3. Advantages and PPO, unless the rollout was acted at random.
                losses: dict[str, float] = {}
                if not acting_randomly:
                    losses = self._ppo(rollout, batch, intrinsic)
                self.update += 1

                # 4. Log and checkpoint.
                now = time.perf_counter()
                steps_per_second = T * E / (now - last_tick)
                last_tick = now
                row = {
                    "update": self.update,
                    "global_step": self.global_step,
                    "sps": steps_per_second,
                    "warmup_steps": self.warmup_steps,
                    "intrinsic_reward_mean": intrinsic_raw.mean().item(),
                    "extrinsic_return_mean": self.log.mean_return,
                    **reward_scalars,
                    **losses,
                }
                self.log.update(row, self.global_step)
                periodic = (
                    self.update % config.checkpoint_every == 0 or self.update == config.num_updates
                )
                self.run.save_checkpoint(
                    self._state(), self.update, periodic, config.keep_checkpoints
                )
                if periodic:
                    self.rewards.module.save_artifacts(self.run.events)
                    if config.tb_audio:
                        self.log.audio(
                            rollout.sounds, intrinsic_raw, self.spec.sample_rate, self.global_step
                        )
                progress.show(
                    self.update,
                    self.global_step,
                    T * E,
                    steps_per_second,
                    self.rewards.module.metrics(),
                    self.log,
                )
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
            self.close()
        return self.run.path

    @property
    def finished(self) -> bool:
        """Whether the run has trained to its last update."""
        return self.update >= self.config.num_updates

    def close(self) -> None:
        """Release the envs, the logs and the run directory's lock (``train`` does when it
        ends; call it for a trainer that will not train)."""
        self.log.close()
        self.envs.close()
        self._lock.close()

    # ------------------------------------------------------------------------- the pieces
    def _warm_up(self) -> None:
        """The reward module's random-action rollouts, before step 0; then the scored episodes
        start afresh, from the env seeds an arm without a warm-up starts from. Writes the run's
        provenance, which records the warm-up's length."""
        config = self.config
        self.warmup_steps = self.rewards.warm_up(
            self.envs, config.rollout_steps, self.action_rng, env_seed=config.seed
        )
        if self.warmup_steps:
            self.collector.start(self.envs.reset()[0])
        if self.rewards.module.warming_up:
            raise UserError(f"method '{config.method}' still asks for random actions")
        self.run.write_provenance(run_provenance(config, self.device, self.warmup_steps))

    def _ppo(
        self, rollout: Rollout, batch: Transitions, intrinsic: torch.Tensor
    ) -> dict[str, float]:
        """GAE per value stream, their weighted advantages, and the PPO update on ``batch``'s
        frames (converted once for the reward module and PPO alike)."""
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
        advantages, returns, fit = stream_advantages(
            self.streams, rewards, values, next_values, rollout.dones, self.config.gae_lambda
        )
        ppo_batch = PPOBatch(
            frames=batch.frames(self.device, FRAME_DTYPES[self.config.precision]),
            actions=rollout.actions.reshape(-1).to(self.device),
            old_log_probs=rollout.log_probs.reshape(-1).to(self.device),
            advantages=advantages.reshape(-1).to(self.device),
            returns={head: ret.reshape(-1).to(self.device) for head, ret in returns.items()},
            old_values={head: v.reshape(-1) for head, v in rollout.values.items()},
        )
        losses = ppo_update(self.policy, self.optimizer, self.ppo, ppo_batch, self.generator)
        return {**losses, **fit}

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
            "recent_returns": list(self.log.recent_returns),
            "envs": env_state(self.envs, self.collector.observation),
            "rng": rng_state(self.generator, self.action_rng),
        }

    def _restore(self, state: dict[str, Any]) -> str | None:
        """Continue from a checkpoint (all but its recent returns, which the log takes);
        returns why the episodes could not be replayed (``None``: the resume is exact)."""
        check_same_config(self.config, state)
        rewards = {"module": state["reward"], "normalizer": state["normalizer"]}
        load_models(
            {**state, "rewards": rewards},
            policy=self.policy,
            optimizer=self.optimizer,
            rewards=self.rewards,
        )
        self.update, self.global_step = int(state["update"]), int(state["global_step"])
        self.warmup_steps = int(state.get("warmup_steps", 0))
        restore_rng(state["rng"], self.generator, self.action_rng)
        observation, reason = restore_envs(
            self.envs, state.get("envs"), self.config.seed, self.update
        )
        self.collector.start(observation)
        return reason
