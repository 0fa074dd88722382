"""Agent steps/s of the hearing Atari envs (1 and 8 envs; sync, async, shards) next to ale-py's own
``frameskip=4`` env without sound, in one run.

    python benchmarks/bench_envs.py [--game Frostbite] [--seconds 8]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from ale_py.env import AtariEnv
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

from noisy_agents.bench import vector_env_steps_per_second
from noisy_agents.envs import available_cores, make, resolve_env_name
from noisy_agents.envs.sharded import ShardedVectorEnv


def ale_frameskip4(rom_id: str, num_envs: int, vectorization: str) -> gym.vector.VectorEnv:
    factories = [lambda: AtariEnv(game=rom_id, frameskip=4, obs_type="grayscale")] * num_envs
    if vectorization == "shards":
        shards = min(available_cores(), num_envs)
        return ShardedVectorEnv(factories, shards, autoreset_mode=AutoresetMode.SAME_STEP)
    cls = AsyncVectorEnv if vectorization == "async" else SyncVectorEnv
    return cls(factories, autoreset_mode=AutoresetMode.SAME_STEP)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    _, rom_id = resolve_env_name(args.game)
    print(f"{args.game}: agent steps/s, {args.seconds:.0f} s each")
    print(
        f"{'envs':>4} {'mode':>5} {'ale-py fs=4, no sound':>22} "
        f"{'noisy-agents + sound':>21} {'ratio':>6}"
    )
    for num_envs, mode in [(1, "sync"), (8, "sync"), (8, "async"), (8, "shards")]:
        reference = vector_env_steps_per_second(
            ale_frameskip4(rom_id, num_envs, mode), args.seconds
        )
        ours = vector_env_steps_per_second(
            make(args.game, num_envs, vectorization=mode), args.seconds
        )
        print(
            f"{num_envs:>4} {mode:>5} {reference:>22,.0f} {ours:>21,.0f} {ours / reference:>6.2f}"
        )


if __name__ == "__main__":
    main()
