"""Can a hearing Atari game be brought back exactly? ALE's saved state: images yes, sound no;
replaying a segment (``envs/replay.py``): both.

    python benchmarks/ale_state_audio.py --game Frostbite

Plays 230 random agent steps (30-step episodes, so resets are among them), then compares the
next ``--steps`` steps' images and clips with those of three copies: the same env after
``restoreState`` of ``cloneState(include_rng=True)`` plus the no-op generator and the wrappers'
frame stack and time limit; a fresh env given that saved state; a fresh env given the replay
record (the seed and the segment's actions). It prints how many steps differ for each, and what
a reset costs with and without a seed (a seeded one reloads the ROM, which is why a segment spans
many episodes).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from noisy_agents.envs import make_single_env


def play(env, actions) -> list[dict[str, np.ndarray]]:
    """Observations of ``actions``, resetting where an episode ends."""
    seen = []
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            obs, _ = env.reset()
        seen.append({key: value.copy() for key, value in obs.items()})
    return seen


def differences(first, second) -> str:
    pairs = list(zip(first, second, strict=True))
    images = sum(not np.array_equal(a["image"], b["image"]) for a, b in pairs)
    clips = sum(not np.array_equal(a["sound"], b["sound"]) for a, b in pairs)
    return f"{images} images and {clips} clips differ"


def reset_milliseconds(env, seeded: bool, repeats: int = 10) -> float:
    start = time.perf_counter()
    for index in range(repeats):
        env.reset(seed=index if seeded else None)
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    def make():
        return make_single_env(args.game, max_episode_steps=30)

    env = make()
    env.reset(seed=1)
    play(env, rng.integers(0, env.action_space.n, 230))
    ale = env.unwrapped.ale
    # The emulator, the no-op starts' generator, and the wrappers' own state (the frame stack,
    # the time limit's counter).
    state = ale.cloneState(include_rng=True)
    noops = env.unwrapped.np_random.bit_generator.state
    stack = env.get_wrapper_attr("_stack").copy()
    elapsed = env.get_wrapper_attr("_elapsed_steps")
    record = env.get_wrapper_attr("replay_record")
    actions = rng.integers(0, env.action_space.n, args.steps)

    def restored(target):
        target.unwrapped.ale.restoreState(state)
        target.unwrapped.np_random.bit_generator.state = noops
        target.get_wrapper_attr("_stack")[:] = stack
        target.set_wrapper_attr("_elapsed_steps", elapsed)
        return target

    first = play(env, actions)
    same_env = play(restored(env), actions)
    fresh = make()
    fresh.reset(seed=99)
    fresh_env = play(restored(fresh), actions)
    replayed = make()
    replayed.set_wrapper_attr("replay_record", record)
    replayed.reset()
    replay = play(replayed, actions)
    print(f"{args.game}, {args.steps} steps after the save point:")
    print(f"  restoreState, same env:  {differences(first, same_env)}")
    print(f"  restoreState, fresh env: {differences(first, fresh_env)}")
    print(
        f"  replay of the segment ({len(record['history'])} actions and resets): "
        f"{differences(first, replay)}"
    )
    print(
        f"  reset: {reset_milliseconds(fresh, seeded=False):.1f} ms, seeded (reloads the ROM): "
        f"{reset_milliseconds(fresh, seeded=True):.1f} ms"
    )


if __name__ == "__main__":
    main()
