"""Do bfloat16 reward networks give the rewards float32 ones give, and how much faster?

    python benchmarks/precision_rewards.py [--methods rf rnd icm disagreement aep] [--batches 4]

Records ``--batches + 2`` rollouts of Frostbite (8 envs x 128 random-action steps, 1,024
transitions each). For each method, two modules with the same seed, one with
``precision="float32"`` and one with ``precision="bfloat16"``, warm up on the first rollout
(a baseline's statistics; AEP's phase 1 takes two) and then each computes its rewards and
trains on the same rollouts. On the last rollout, which neither trained on, the script prints
how the bfloat16 module's rewards compare with the float32 module's (Pearson and Spearman
correlation, mean absolute difference over the mean reward): once for the two trained
modules (what a bfloat16 run's rewards drift to), and once for the float32 module's weights
computed in bfloat16 (the rounding of one pass alone). Then the median seconds of one
``compute`` + ``update`` of a rollout in each precision, in this process, one after the other.
"""

from __future__ import annotations

# First, so that its OpenMP settings act (torch reads them when it is imported): the trainer's.
import noisy_agents  # noqa: F401

# isort: split
import argparse
import statistics
import time

import torch
from scipy.stats import pearsonr, spearmanr

from noisy_agents.rewards import IntrinsicReward, Transitions, make_reward, random_transitions

FIELDS = ("observations", "actions", "next_observations", "sounds", "num_envs")
WARMUP = {"collect_steps": 2048, "init_steps": 1024}


def fresh(batch: Transitions) -> Transitions:
    """The batch without what a module cached on it (each module and pass starts clean)."""
    return Transitions(*(getattr(batch, f) for f in FIELDS), batch.observation_sounds)


def build(method: str, spec, precision: str) -> IntrinsicReward:
    options = make_reward(method, spec, torch.device("cpu")).options
    warm_up = {k: v for k, v in WARMUP.items() if hasattr(options, k)}
    return make_reward(method, spec, torch.device("cpu"), 0, precision=precision, **warm_up)


def agreement(reference: torch.Tensor, other: torch.Tensor) -> str:
    difference = (other - reference).abs().mean() / reference.abs().mean()
    return (
        f"pearson {pearsonr(reference, other)[0]:.5f}, spearman "
        f"{spearmanr(reference, other)[0]:.5f}, mean |difference| {difference:.2%} of the mean"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=["rf", "rnd", "icm", "disagreement", "aep"])
    parser.add_argument("--batches", type=int, default=4, help="training rollouts after warm-up")
    args = parser.parse_args()
    rollouts = []
    for seed in range(args.batches + 2):
        batch, spec = random_transitions("Frostbite", 128, seed=seed, num_envs=8)
        rollouts.append(batch)
    *training, held_out = rollouts
    for method in args.methods:
        modules = {p: build(method, spec, p) for p in ("float32", "bfloat16")}
        seconds: dict[str, list[float]] = {p: [] for p in modules}
        for batch in training:
            for precision, module in modules.items():
                start = time.perf_counter()
                module.compute(fresh(batch))
                module.update(fresh(batch))
                if not module.warming_up:
                    seconds[precision].append(time.perf_counter() - start)
        rewards = {p: m.compute(fresh(held_out)) for p, m in modules.items()}
        one_pass = build(method, spec, "bfloat16")
        one_pass.load_state_dict(modules["float32"].state_dict())
        print(f"{method}:")
        reference = rewards["float32"]
        print(f"  trained in each precision: {agreement(reference, rewards['bfloat16'])}")
        one_pass_rewards = one_pass.compute(fresh(held_out))
        print(f"  float32 weights, one bfloat16 pass: {agreement(reference, one_pass_rewards)}")
        timing = ", ".join(f"{p} {statistics.median(s):.3f} s" for p, s in seconds.items() if s)
        print(f"  compute + update of a 1,024-step rollout: {timing}")


if __name__ == "__main__":
    main()
