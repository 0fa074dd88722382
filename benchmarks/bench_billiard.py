"""Agent steps per second of one Billiard env, under random actions and under the scripted player.

Usage: python benchmarks/bench_billiard.py [--steps 3000] [--seed 0]

Prints wall-clock and CPU-time rates: on a shared machine the CPU-time rate is the steadier one.
The scripted player hits objects often, so its rate includes the cost of impact synthesis.
"""

from __future__ import annotations

import argparse

from noisy_agents.bench import billiard_speed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for policy in ("random", "scripted"):
        speed = billiard_speed(args.steps, policy, args.seed)
        print(
            f"{policy:9s} {args.steps} steps ({speed.resets} resets, {speed.collisions} "
            f"collisions): {speed.steps_per_second:6.0f} steps/s wall, "
            f"{speed.cpu_steps_per_second:6.0f} steps/s CPU"
        )


if __name__ == "__main__":
    main()
