"""The GPU check: what the CUDA path must show, in one script of under 8 minutes on a GPU machine.

    python benchmarks/gpu_check.py [--out gpu-check.md]

1. The tests that train, checkpoint and resume through the device (``TrainConfig.device`` is
   ``auto`` in them, so they train on the GPU where there is one).
2. ``bench``'s training speed on the device at 8 and 64 envs for ppo, aep and rnd, in float32
   and bfloat16 (three updates each, the first two untimed, as ``noisy-agents bench``).
3. AEP trained for two updates on the GPU, then resumed on the CPU for a third: a GPU run's
   checkpoint continues on a machine without one.

Then one markdown table. Without CUDA (this project's CPU machine) every GPU step says it was
skipped and why, and the rest runs on the CPU, so the script itself is tested where it is kept.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from noisy_agents.nn import PRECISIONS

ROOT = Path(__file__).resolve().parents[1]
#: The tests whose runs go through ``TrainConfig.device`` (``auto``: the GPU if there is one).
DEVICE_TESTS = [
    "tests/test_trainer.py",
    "tests/test_fairness.py",
    "tests/test_reliability.py",
    "-k",
    "train or resume or checkpoint or bfloat16 or device",
    "-m",
    "not slow",
]
METHODS = ("ppo", "aep", "rnd")
ENV_COUNTS = (8, 64)
#: Seconds the device tests may take before the check gives up on them.
TEST_TIMEOUT = 180


def run_device_tests() -> tuple[str, str]:
    """``pytest`` on :data:`DEVICE_TESTS`; its summary line."""
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *DEVICE_TESTS]
    try:
        done = subprocess.run(
            command, cwd=ROOT, capture_output=True, text=True, timeout=TEST_TIMEOUT
        )
    except subprocess.TimeoutExpired:
        return "device tests", f"stopped after {TEST_TIMEOUT} s"
    lines = done.stdout.strip().splitlines() or ["(no output)"]
    return "device tests", lines[-1].strip("= ")


def bench_rows(device: str) -> list[tuple[str, str]]:
    """Training steps/s of each method, env count and precision on ``device``."""
    from noisy_agents.bench import training_speed

    rows = []
    for precision in PRECISIONS:
        if device == "cpu" and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            rows.append((f"bench {precision}", "skipped: this CPU has no bfloat16 instructions"))
            continue
        for num_envs in ENV_COUNTS:
            if device == "cpu" and num_envs > 8:
                rows.append((f"bench {precision}, {num_envs} envs", "skipped: no CUDA device"))
                continue
            for method in METHODS:
                speed = training_speed(
                    method, updates=3, device=device, precision=precision, num_envs=num_envs
                )
                rate, peak = speed.steps_per_second, speed.peak_memory_mb
                rows.append(
                    (
                        f"bench {method}, {num_envs} envs, {precision}",
                        f"{rate:,.0f} steps/s, peak {peak:,.0f} MB",
                    )
                )
    return rows


def gpu_run_resumes_on_cpu(device: str) -> tuple[str, str]:
    """AEP: three updates on ``device``; its checkpoint of update 2 resumed on the CPU, which
    trains update 3 again."""
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.config import TrainConfig
    from noisy_agents.resolution import create_run
    from noisy_agents.runs import RunDirectory

    with tempfile.TemporaryDirectory() as directory:
        config = TrainConfig(
            method="aep",
            num_envs=2,
            rollout_steps=64,
            steps=3 * 128,
            checkpoint_every=1,
            device=device,
            progress=False,
            reward_options={"collect_steps": 128},
            run_dir=str(Path(directory) / "run"),
        )
        run = create_run(config.run_dir, config)
        Trainer(config, run).train()
        (run.checkpoints / "update_000002.pt").replace(run.latest_checkpoint)
        config.device = "cpu"
        Trainer(config, RunDirectory.open(config.run_dir), resume=True).train()
        updates = [int(row["update"]) for row in run.metrics_log().rows()]
        phase = run.metrics_log().rows()[-1]["phase"]
    where = f"{device} -> cpu"
    ok = updates == [1, 2, 3]
    return f"AEP trained on {device}, resumed on the CPU", (
        f"{'ok' if ok else 'FAILED'} ({where}: updates {updates}, phase {phase})"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="also write the table (markdown) here")
    args = parser.parse_args()
    has_cuda = torch.cuda.is_available()
    device = "cuda" if has_cuda else "cpu"
    name = torch.cuda.get_device_name(0) if has_cuda else "none (torch sees no CUDA device)"
    start = time.perf_counter()
    rows = [("GPU", name), ("torch", torch.__version__)]
    rows.append(run_device_tests())
    rows.extend(bench_rows(device))
    rows.append(gpu_run_resumes_on_cpu(device))
    rows.append(("total time", f"{time.perf_counter() - start:.0f} s"))
    if not has_cuda:
        rows.append(("note", "no CUDA here: the GPU rows ran on the CPU or were skipped"))
    table = "\n".join(
        ["| check | result |", "|---|---|", *(f"| {what} | {result} |" for what, result in rows)]
    )
    print(table)
    if args.out:
        args.out.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
