"""Where the PPO update's time goes, and the two layout choices that made it faster.

    python benchmarks/bench_update.py [--threads 2] [--repeats 10]

Prints, for one 256-frame minibatch of the Nature-CNN policy: forward+backward+Adam with frames
in contiguous (NCHW) float memory and in channels-last memory; three ways to make a minibatch's
input from the rollout's uint8 frames (fancy indexing, ``index_select``, and gathering from
frames converted once per update by ``FloatFrames``, as the trainer does); then one whole
``ppo_update`` of a 1,024-step rollout (4 epochs x 4 minibatches) with the trainer's fused Adam,
and how near the CPU's float32 ceiling that is: the minibatch's FLOPs (torch's
``FlopCounterMode``) over its time, next to a 2048x2048 matrix product's rate. The same again
for ``--precision bfloat16`` (the torso under bfloat16 autocast, frames gathered as bfloat16),
next to a bfloat16 matrix product (AMX where the CPU has it).
"""

from __future__ import annotations

# First, so that its OpenMP settings act (torch reads them when it is imported): the trainer's.
import noisy_agents  # noqa: F401

# isort: split
import argparse
import time
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

from noisy_agents.agent.networks import ActorCritic
from noisy_agents.agent.ppo import PPOBatch, PPOSettings, ppo_update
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

    mixed = ActorCritic(ACTIONS, ("ext",), precision="bfloat16")
    mixed_optimizer = torch.optim.Adam(mixed.parameters(), lr=2.5e-4, eps=1e-5, fused=True)

    def train_step(images: torch.Tensor, model: ActorCritic = policy) -> None:
        hidden = model.features(images)
        log_probs = torch.log_softmax(model.actor(hidden), -1)
        loss = -log_probs.gather(1, actions[index, None]).mean()
        loss = loss + model.critics["ext"](hidden).pow(2).mean()
        model_optimizer = optimizer if model is policy else mixed_optimizer
        model_optimizer.zero_grad()
        loss.backward()
        model_optimizer.step()

    minibatch = frames[index]
    contiguous = minibatch.float() / 255.0
    channels_last = contiguous.contiguous(memory_format=torch.channels_last)
    converted = FloatFrames(frames)
    mixed_frames = converted.to(torch.bfloat16).rows(index)
    print(f"{args.threads} threads; one minibatch of {MINIBATCH} frames, median ms:")
    rows = {
        "forward+backward+Adam, NCHW float frames": lambda: train_step(contiguous),
        "forward+backward+Adam, channels-last frames": lambda: train_step(channels_last),
        "forward+backward+Adam, bfloat16 torso and frames": lambda: train_step(mixed_frames, mixed),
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

    def update(model: ActorCritic = policy) -> None:
        batch_frames = FloatFrames(frames)
        ppo_update(
            model,
            optimizer if model is policy else mixed_optimizer,
            settings,
            PPOBatch(
                batch_frames if model is policy else batch_frames.to(torch.bfloat16),
                actions,
                old_log_probs,
                advantages,
                returns,
                values,
            ),
            generator,
        )

    counter = FlopCounterMode(display=False)
    with counter:
        train_step(channels_last)
    minibatch_gflop = counter.get_total_flops() / 1e9
    repeats = max(1, args.repeats // 4)
    for name, model, images in (
        ("float32", policy, channels_last),
        ("bfloat16", mixed, mixed_frames),
    ):
        update_ms = milliseconds(lambda model=model: update(model), repeats)
        print(f"ppo_update of {BATCH} steps (16 minibatches), {name}: {update_ms:.0f} ms")
        square = torch.randn(2048, 2048, dtype=getattr(torch, name))
        matmul_ms = milliseconds(lambda square=square: square @ square, args.repeats)
        ceiling = 2 * 2048**3 / 1e9 / (matmul_ms / 1e3)
        minibatch_ms = milliseconds(lambda model=model, images=images: train_step(images, model), 3)
        minibatch_rate = minibatch_gflop / (minibatch_ms / 1e3)
        update_rate = 16 * minibatch_gflop / (update_ms / 1e3)
        print(
            f"{name} ceiling: 2048x2048 matmul {ceiling:.0f} GFLOP/s; one minibatch is "
            f"{minibatch_gflop:.1f} GFLOP, trained at {minibatch_rate:.0f} GFLOP/s "
            f"({minibatch_rate / ceiling:.0%}); the whole update at {update_rate:.0f} GFLOP/s "
            f"({update_rate / ceiling:.0%})"
        )


if __name__ == "__main__":
    main()
