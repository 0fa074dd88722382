"""Does a bfloat16 run learn as a float32 one does? Breakout, both precisions, seeds.

    python benchmarks/precision_learning.py --out runs/precision [--seeds 4] [--steps 200704]
    python benchmarks/precision_learning.py --out runs/precision-rf --method rf --steps 100352
    python benchmarks/precision_learning.py --out benchmarks/precision-breakout --summarise

Trains ``noisy-agents train --env Breakout --method M --precision P --seed S`` (``--method``,
default ``ppo``) for each seed and both precisions, a float32 and a bfloat16 run side by side
with one torch thread each (so that both see the same machine load), then prints, per run, the
mean return of the first and the last 100 episodes, the median steps/s, the last 20 updates'
mean approx-KL and clip fraction, and their mean raw intrinsic reward (0 for ppo).
``--summarise`` only prints the table of runs already in ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
from pathlib import Path

from noisy_agents.nn import PRECISIONS


def train_pair(out: Path, method: str, seed: int, steps: int) -> None:
    """A float32 and a bfloat16 run of ``seed`` at the same time."""
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "noisy_agents", "train", "--env", "Breakout", "--method"]
            + [method, "--steps", str(steps), "--seed", str(seed), "--precision", precision]
            + ["--torch-threads", "1", "--no-progress"]
            + ["--run-dir", str(out / precision / f"seed{seed}")],
            stdout=subprocess.DEVNULL,
        )
        for precision in PRECISIONS
    ]
    if any(run.wait() for run in runs):
        raise SystemExit(f"error: a run of seed {seed} failed; see its run directory in {out}")


def summarise(out: Path) -> None:
    for precision in PRECISIONS:
        for run in sorted((out / precision).glob("seed*")):
            updates = list(csv.DictReader((run / "metrics.csv").open()))
            returns = [
                float(row["extrinsic_return"])
                for row in csv.DictReader((run / "episodes.csv").open())
            ]
            last = updates[-20:]
            print(
                f"{precision:8} {run.name}: {updates[-1]['global_step']} steps, "
                f"{len(returns)} episodes, return first 100 {statistics.mean(returns[:100]):.2f}, "
                f"last 100 {statistics.mean(returns[-100:]):.2f}; "
                f"{statistics.median(float(u['sps']) for u in updates[3:]):.0f} steps/s; "
                f"approx_kl {statistics.mean(float(u['approx_kl']) for u in last):.4f}, "
                f"clip_fraction {statistics.mean(float(u['clip_fraction']) for u in last):.3f}, "
                f"intrinsic {statistics.mean(float(u['intrinsic_reward_mean']) for u in last):.4g}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--method", default="ppo")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--first-seed", type=int, default=0, help="to add seeds to --out")
    parser.add_argument("--steps", type=int, default=200_704, help="196 updates of 1,024 steps")
    parser.add_argument("--summarise", action="store_true", help="only print the table")
    args = parser.parse_args()
    if not args.summarise:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            train_pair(args.out, args.method, seed, args.steps)
    summarise(args.out)


if __name__ == "__main__":
    main()
