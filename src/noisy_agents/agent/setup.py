"""Everything a run builds before its first step, in one place and in one order.

:func:`build_training` takes the run directory's lock, sets the torch threads and the allocator,
seeds every RNG, builds the envs, the reward module with its pipeline, the policy, its optimiser
and the rollout collector. The order is fixed because the RNGs are: the reward module's networks
are drawn before the policy's, so a run with the same config and seed starts from the same
weights. A build that fails part-way (a bad env option, another process on the run) releases
what it took.
"""

from __future__ import annotations

import os
import warnings
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from noisy_agents import OPENMP_CHOSEN
from noisy_agents.agent.checkpoint import seed_everything
from noisy_agents.agent.collection import RolloutCollector
from noisy_agents.agent.networks import ActorCritic, PolicyActor
from noisy_agents.agent.ppo import PPOSettings, ValueStream
from noisy_agents.agent.rollout import Rollout
from noisy_agents.allocator import keep_freed_memory
from noisy_agents.config import TrainConfig
from noisy_agents.envs import available_cores, make, make_single_env
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.actors import UniformActor
from noisy_agents.intrinsic.pipeline import IntrinsicRewardPipeline
from noisy_agents.intrinsic.protocol import EnvSpec
from noisy_agents.nn import select_device
from noisy_agents.rewards import make_reward, reward_class
from noisy_agents.runs import RunDirectory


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


@dataclass
class TrainingParts:
    """What :func:`build_training` built for a run; the trainer owns and releases it."""

    lock: Any  #: the run directory's lock, held while the run trains
    device: torch.device
    envs: VectorEnv
    spec: EnvSpec
    rewards: IntrinsicRewardPipeline
    streams: tuple[ValueStream, ...]
    policy: ActorCritic
    optimizer: torch.optim.Optimizer
    ppo: PPOSettings
    #: Shuffles PPO's minibatches; on the CPU whatever the device, so that it resumes anywhere.
    generator: torch.Generator
    #: The actions of rollouts acted at random (the warm-up, the random-policy reference).
    action_rng: np.random.Generator
    #: Who acts in a rollout: the policy, or uniform actions from ``action_rng``.
    policy_actor: PolicyActor
    uniform_actor: UniformActor
    collector: RolloutCollector
    #: The tensors every rollout of the run is collected into.
    rollout: Rollout


def build_training(
    config: TrainConfig, run: RunDirectory, envs: VectorEnv | None = None
) -> TrainingParts:
    """Build a run of the resolved ``config`` in ``run``; ``envs``: train on this vector env
    (observing ``image`` and ``sound`` as :func:`noisy_agents.envs.make`'s do, autoreset
    SAME_STEP) instead of one made from ``config.env``."""
    with ExitStack() as on_failure:
        lock = run.lock()
        on_failure.callback(lock.close)
        device = select_device(config.device)
        cores = config.torch_threads or available_cores()
        torch.set_num_threads(cores)
        keep_freed_memory()
        _warn_about_slow_settings(config, device, cores)
        seed_everything(config.seed)
        if envs is None:
            check_rollout_memory(config)
            envs = make(
                config.env,
                config.num_envs,
                config.seed,
                vectorization=config.vectorization,
                num_shards=cores if config.vectorization == "shards" else None,
                **config.env_options,
            )
            on_failure.callback(envs.close)
        spec = EnvSpec.of(envs)
        module = make_reward(config.method, spec, device, config.seed, **config.reward_options)
        on_failure.pop_all()  # built: the trainer releases them
    streams = value_streams(config)
    policy = make_policy(config, spec.num_actions).to(device)
    extrinsic = next((s for s in streams if s.head == "ext"), None)
    action_rng = np.random.default_rng(config.seed)
    return TrainingParts(
        lock=lock,
        device=device,
        envs=envs,
        spec=spec,
        rewards=IntrinsicRewardPipeline(module, config.num_envs, config.gamma),
        streams=streams,
        policy=policy,
        # fused: one kernel per tensor instead of several; the same update rule.
        optimizer=torch.optim.Adam(
            policy.parameters(), lr=config.learning_rate, eps=1e-5, fused=True
        ),
        ppo=PPOSettings(
            clip_coef=config.clip_coef,
            ent_coef=config.ent_coef,
            vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm,
            update_epochs=config.update_epochs,
            num_minibatches=config.num_minibatches,
        ),
        generator=torch.Generator().manual_seed(config.seed),
        action_rng=action_rng,
        policy_actor=PolicyActor(policy, device=device),
        uniform_actor=UniformActor(spec.num_actions, action_rng),
        collector=RolloutCollector(envs, policy, device, extrinsic.gamma if extrinsic else None),
        rollout=Rollout.empty(
            config.rollout_steps,
            config.num_envs,
            spec.observation_shape,
            spec.sound_samples,
            tuple(s.head for s in streams),
            device,
            len(spec.sound_sources),
        ),
    )


def _warn_about_slow_settings(config: TrainConfig, device: torch.device, cores: int) -> None:
    if config.vectorization == "shards" and cores > 1 and not OPENMP_CHOSEN:
        warnings.warn(
            "torch was imported before noisy_agents, so its OpenMP threads spin-wait and "
            "sharded envs run slower than sync ones; import noisy_agents first or set "
            "OMP_WAIT_POLICY=PASSIVE GOMP_SPINCOUNT=10000",
            stacklevel=4,
        )
    cpu_bfloat16 = config.precision == "bfloat16" and device.type == "cpu"
    if cpu_bfloat16 and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        warnings.warn(
            "this CPU has no bfloat16 instructions (AVX-512 BF16 or AMX): --precision "
            "bfloat16 is emulated here, about 10x slower than float32; use float32",
            stacklevel=4,
        )
