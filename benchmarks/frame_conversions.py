"""How often one update converts frames, and what the conversions cost: a guard for the frame cache.

A rollout's uint8 frames become float once (``Transitions.frames``, a ``FloatFrames``) and the
reward module and the PPO update share them. A loop that builds its transitions twice converts
twice: the results are the same, only time is lost, so no test sees it. This script trains a
short real run and counts, per update, the ``FloatFrames`` built and the time spent building them
(wall clock, so run it on quiet cores)::

    python benchmarks/frame_conversions.py --method aep
    PYTHONPATH=<an older checkout>/src python benchmarks/frame_conversions.py --method aep

Only ``noisy_agents.nn.layers.FloatFrames`` and the CLI are touched, so older commits run it too.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

from noisy_agents.cli import main as cli
from noisy_agents.nn import layers
from noisy_agents.rewards import reward_class


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--method", default="aep")
    parser.add_argument("--updates", type=int, default=6)
    parser.add_argument("--torch-threads", type=int, default=1)
    args = parser.parse_args()

    built: list[tuple[int, float]] = []  # (frames, seconds) of every uint8 FloatFrames built
    build = layers.FloatFrames.__init__

    def timed(self, images, *rest, **options) -> None:  # noqa: ANN001 - as FloatFrames takes them
        start = time.perf_counter()
        build(self, images, *rest, **options)
        if images.dtype == torch.uint8:  # a rollout's raw frames, not a module's normalised ones
            built.append((len(images), time.perf_counter() - start))

    layers.FloatFrames.__init__ = timed
    num_envs, rollout_steps = 8, 128
    # A baseline's warm-up, or AEP's phase 1, of one rollout (the defaults are ten), so that
    # the updates that share their frames with the module (AEP's phase 2) come soon.
    options = reward_class(args.method).Options.defaults()
    warm_up = [
        f"--reward-option={name}={num_envs * rollout_steps}"
        for name in ("init_steps", "collect_steps")
        if name in options
    ]
    with tempfile.TemporaryDirectory() as directory:
        run = Path(directory) / "run"
        cli([
            "train", "--env", "Frostbite", "--method", args.method, "--no-progress",
            "--num-envs", str(num_envs), "--rollout-steps", str(rollout_steps),
            "--steps", str(args.updates * num_envs * rollout_steps),
            "--torch-threads", str(args.torch_threads), "--vectorization", "sync",
            "--run-dir", str(run), *warm_up,
        ])  # fmt: skip
    # The rollout-sized conversions (the warm-up's and the updates'), not a module's smaller ones.
    rollout = [seconds for frames, seconds in built if frames == num_envs * rollout_steps]
    if not rollout:
        raise SystemExit(f"{args.method}: no rollout-sized uint8 frames were converted")
    print(
        f"{args.method}: {len(rollout)} conversions of a rollout's {num_envs * rollout_steps} "
        f"frames in {args.updates} updates and the warm-up ({len(rollout) / args.updates:.2f} "
        f"per update), median {1000 * statistics.median(rollout):.1f} ms each, "
        f"{1000 * sum(rollout) / args.updates:.1f} ms per update"
    )


if __name__ == "__main__":
    main()
