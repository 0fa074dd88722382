"""Many envs per run: agent steps/s of the sharded vector env with observations through shared
memory and pickled, env-only and in a rollout (policy inference + stepping), next to bare ale-py.

    python benchmarks/bench_sharded.py [--game Frostbite] [--envs 8 16 32 64] [--seconds 6]

Bare ale-py: ``AtariEnv(frameskip=4, grayscale)`` in a ``SyncVectorEnv``, no sound, no wrappers.
"""

from __future__ import annotations

# First, so that its OpenMP settings act (torch reads them when it is imported): the trainer's.
import noisy_agents  # noqa: F401

# isort: split
import argparse
import time

import torch
from ale_py.env import AtariEnv
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

from noisy_agents.agent.networks import ActorCritic
from noisy_agents.bench import vector_env_steps_per_second
from noisy_agents.envs import available_cores, make_single_env, resolve_env_name
from noisy_agents.envs.sharded import ShardedVectorEnv


def sharded(game: str, num_envs: int, shared_memory: bool) -> VectorEnv:
    factories = [lambda: make_single_env(game)] * num_envs
    shards = min(available_cores(), num_envs)
    return ShardedVectorEnv(factories, shards, AutoresetMode.SAME_STEP, shared_memory=shared_memory)


def rollout_steps_per_second(envs: VectorEnv, seconds: float) -> float:
    """Steps/s of a PPO rollout's loop: the Nature CNN picks every action from the images."""
    policy = ActorCritic(int(envs.single_action_space.n), ("int",))
    obs, _ = envs.reset(seed=0)
    steps, start = 0, time.perf_counter()
    with torch.inference_mode():
        while time.perf_counter() - start < seconds:
            actions, *_ = policy.act(torch.from_numpy(obs["image"]))
            obs, *_ = envs.step(actions.numpy())
            steps += envs.num_envs
    rate = steps / (time.perf_counter() - start)
    envs.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--envs", type=int, nargs="+", default=[8, 16, 32, 64])
    parser.add_argument("--seconds", type=float, default=6.0)
    args = parser.parse_args()
    _, rom_id = resolve_env_name(args.game)
    print(
        f"{args.game}: agent steps/s, {args.seconds:.0f} s each, {available_cores()} shards, "
        f"torch threads {torch.get_num_threads()}"
    )
    print(
        f"{'envs':>4} {'bare ale-py':>11} {'env pickled':>11} {'env shared':>10} "
        f"{'rollout pickled':>15} {'rollout shared':>14} {'gain':>5}"
    )
    for num_envs in args.envs:
        bare = vector_env_steps_per_second(
            SyncVectorEnv(
                [lambda: AtariEnv(game=rom_id, frameskip=4, obs_type="grayscale")] * num_envs,
                autoreset_mode=AutoresetMode.SAME_STEP,
            ),
            args.seconds,
        )
        env_rates = [
            vector_env_steps_per_second(sharded(args.game, num_envs, flag), args.seconds)
            for flag in (False, True)
        ]
        rollout_rates = [
            rollout_steps_per_second(sharded(args.game, num_envs, flag), args.seconds)
            for flag in (False, True)
        ]
        gain = rollout_rates[1] / rollout_rates[0]
        print(
            f"{num_envs:>4} {bare:>11,.0f} {env_rates[0]:>11,.0f} {env_rates[1]:>10,.0f} "
            f"{rollout_rates[0]:>15,.0f} {rollout_rates[1]:>14,.0f} {gain:>5.2f}"
        )


if __name__ == "__main__":
    main()
