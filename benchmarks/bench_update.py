"""Where the PPO update's time goes, and the two layout choices that made it faster.

    python benchmarks/bench_update.py [--threads 2] [--repeats 10]

Prints, for one 256-frame minibatch of the Nature-CNN policy: forward+backward+Adam with frames
in contiguous (NCHW) float memory and in channels-last memory; three ways to make a minibatch's
input from the rollout's uint8 frames (fancy indexing, ``index_select``, and gathering from
frames converted once per update by ``FloatFrames``, as the trainer does); then one whole
``ppo_update`` of a 1,024-step rollout (4 epochs x 4 minibatches) with the trainer's fused Adam,
and how near the CPU's float32 ceiling that is: the minibatch's FLOPs (torch's
``FlopCounterMode``) over its time, next to a 2048x2048 matrix product's rate.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.ppo import PPOSettings, ppo_update
from noisy_agents.nn import FloatFrames, conv_input

BATCH, MINIBATCH, ACTIONS = 1024, 256, 18


def milliseconds(function: Callable[[], object], repeats: int) -> float:
    """Median of ``repeats`` timed calls after two untimed ones."""
    function(), function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1000 * sorted(times)[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    frames = torch.randint(0, 256, (BATCH, 4, 84, 84), dtype=torch.uint8)
    index = torch.randperm(BATCH)[:MINIBATCH]
    actions = torch.randint(0, ACTIONS, (BATCH,))
    policy = ActorCritic(ACTIONS, ("ext",))
    optimizer = torch.optim.Adam(policy.parameters(), lr=2.5e-4, eps=1e-5, fused=True)

    def train_step(images: torch.Tensor) -> None:
        hidden = policy.torso(images)
        log_probs = torch.log_softmax(policy.actor(hidden), -1)
        loss = -log_probs.gather(1, actions[index, None]).mean()
        loss = loss + policy.critics["ext"](hidden).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    minibatch = frames[index]
    contiguous = minibatch.float() / 255.0
    channels_last = contiguous.contiguous(memory_format=torch.channels_last)
    converted = FloatFrames(frames)
    print(f"{args.threads} threads; one minibatch of {MINIBATCH} frames, median ms:")
    rows = {
        "forward+backward+Adam, NCHW float frames": lambda: train_step(contiguous),
        "forward+backward+Adam, channels-last frames": lambda: train_step(channels_last),
        "minibatch input: conv_input(frames[index])": lambda: conv_input(frames[index]),
        "minibatch input: conv_input(frames.index_select(0, index))": lambda: conv_input(
            frames.index_select(0, index)
        ),
        "minibatch input: FloatFrames.rows(index), converted once": lambda: converted.rows(index),
        f"once per update: FloatFrames of all {BATCH} frames": lambda: FloatFrames(frames),
    }
    for name, function in rows.items():
        print(f"  {name:<60} {milliseconds(function, args.repeats):7.1f}")

    settings = PPOSettings(0.1, 0.01, 0.5, 0.5, update_epochs=4, num_minibatches=4)
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        _, old_log_probs, _, values = policy.act(frames, actions)
    returns = {"ext": values["ext"] + torch.randn(BATCH)}
    advantages = torch.randn(BATCH)

    def update() -> None:
        ppo_update(
            policy,
            optimizer,
            settings,
            FloatFrames(frames),
            actions,
            old_log_probs,
            advantages,
            returns,
            values,
            generator,
        )

    repeats = max(1, args.repeats // 4)
    update_ms = milliseconds(update, repeats)
    print(f"ppo_update of {BATCH} steps (16 minibatches): {update_ms:.0f} ms")

    counter = FlopCounterMode(display=False)
    with counter:
        train_step(channels_last)
    minibatch_gflop = counter.get_total_flops() / 1e9
    square = torch.randn(2048, 2048)
    sgemm_rate = 2 * 2048**3 / 1e9 / (milliseconds(lambda: square @ square, args.repeats) / 1e3)
    minibatch_rate = minibatch_gflop / (milliseconds(lambda: train_step(channels_last), 3) / 1e3)
    update_rate = 16 * minibatch_gflop / (update_ms / 1e3)
    print(
        f"float32 ceiling: 2048x2048 matmul {sgemm_rate:.0f} GFLOP/s; one minibatch is "
        f"{minibatch_gflop:.1f} GFLOP, trained at {minibatch_rate:.0f} GFLOP/s "
        f"({minibatch_rate / sgemm_rate:.0%}); the whole update at {update_rate:.0f} GFLOP/s "
        f"({update_rate / sgemm_rate:.0%})"
    )


if __name__ == "__main__":
    main()
