"""Agent steps/s of the hearing Doom envs (1 and 8 envs; sync, shards) next to ViZDoom's own
Gymnasium env at the same frame skip and screen, without and with its audio buffer, in one run.

    python benchmarks/bench_doom.py [--scenario DefendTheCenter] [--seconds 8]
"""

from __future__ import annotations

import argparse
import os

import gymnasium as gym
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from noisy_agents.bench import vector_env_steps_per_second
from noisy_agents.envs import available_cores, make
from noisy_agents.envs.doom import DOOM_SCENARIOS, check_doom_runtime
from noisy_agents.envs.sharded import ShardedVectorEnv


def vizdoom_env(scenario: str, sound: bool) -> gym.Env:
    import vizdoom
    from vizdoom.gymnasium_wrapper.base_gymnasium_env import VizdoomEnv

    options = {"screen_format": "RGB24", "screen_resolution": "RES_160X120"}
    if sound:
        options |= {
            "audio_buffer_enabled": True,
            "audio_sampling_rate": "SR_22050",
            "game_args": "+snd_efx 0",
        }
    config = os.path.join(vizdoom.scenarios_path, DOOM_SCENARIOS[scenario])
    return VizdoomEnv(config, frame_skip=4, max_buttons_pressed=1, **options)


def vectorised(scenario: str, sound: bool, num_envs: int, mode: str) -> gym.vector.VectorEnv:
    factories = [lambda: vizdoom_env(scenario, sound)] * num_envs
    if mode == "shards":
        shards = min(available_cores(), num_envs)
        return ShardedVectorEnv(factories, shards, autoreset_mode=AutoresetMode.SAME_STEP)
    return SyncVectorEnv(factories, autoreset_mode=AutoresetMode.SAME_STEP)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="DefendTheCenter", choices=sorted(DOOM_SCENARIOS))
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    check_doom_runtime()
    print(f"Doom/{args.scenario}: agent steps/s (4 tics each), {args.seconds:.0f} s each")
    print(
        f"{'envs':>4} {'mode':>6} {'ViZDoom, no sound':>18} {'ViZDoom + sound':>16} "
        f"{'noisy-agents':>13} {'ratio':>6}"
    )
    for num_envs, mode in [(1, "sync"), (8, "sync"), (8, "shards")]:
        silent, heard = (
            vector_env_steps_per_second(
                vectorised(args.scenario, sound, num_envs, mode), args.seconds
            )
            for sound in (False, True)
        )
        ours = vector_env_steps_per_second(
            make(f"Doom/{args.scenario}", num_envs, vectorization=mode), args.seconds
        )
        print(
            f"{num_envs:>4} {mode:>6} {silent:>18,.0f} {heard:>16,.0f} {ours:>13,.0f} "
            f"{ours / silent:>6.2f}"
        )


if __name__ == "__main__":
    main()
