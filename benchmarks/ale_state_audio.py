"""Does ALE's saved state replay a hearing env exactly? Images yes, sound no.

    python benchmarks/ale_state_audio.py --game Frostbite

Plays 30 random agent steps, saves the emulator with ``cloneState(include_rng=True)``, plays 50
more, restores, plays the same 50 actions again, and prints how many steps' images and clips
differ between the two plays. (ale-py 0.12.1: no image differs, some clips do, because ALE's
state leaves out the TIA sound generator's.) This is why a resumed run starts fresh episodes.
"""

from __future__ import annotations

import argparse

import numpy as np

from noisy_agents.envs import make_single_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args()
    env = make_single_env(args.game)
    env.reset(seed=1)
    for _ in range(30):
        env.step(env.action_space.sample())
    ale = env.unwrapped.ale
    # The emulator, and the wrappers' own state (the frame stack, the time limit's counter).
    state = ale.cloneState(include_rng=True)
    stack = env.get_wrapper_attr("_stack").copy()
    elapsed = env.get_wrapper_attr("_elapsed_steps")
    actions = np.random.default_rng(0).integers(0, env.action_space.n, args.steps)

    def play() -> list[dict[str, np.ndarray]]:
        return [env.step(int(a))[0] for a in actions]

    first = play()
    ale.restoreState(state)
    env.get_wrapper_attr("_stack")[:] = stack
    env.set_wrapper_attr("_elapsed_steps", elapsed)
    second = play()
    pairs = list(zip(first, second, strict=True))
    images = sum(not np.array_equal(a["image"], b["image"]) for a, b in pairs)
    clips = sum(not np.array_equal(a["sound"], b["sound"]) for a, b in pairs)
    print(f"{args.game}: of {args.steps} replayed steps, {images} images and {clips} clips differ")


if __name__ == "__main__":
    main()
