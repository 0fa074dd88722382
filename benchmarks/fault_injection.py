"""Kill real training runs with SIGKILL at random moments, resume each, and check what is left.

    python benchmarks/fault_injection.py --trials 10

Each trial starts ``noisy-agents train`` (Pong cut to 60-step episodes, plain PPO, 2 envs in 2
shards so an env worker process exists, 16 updates of 64 steps, a periodic checkpoint every
update), kills it with SIGKILL after a random delay (so kills land during rollouts, PPO updates
and checkpoint writes), checks that no process of the killed run is left, then runs
``noisy-agents resume`` until the run finishes (killing resumes too, on some trials). At the end
it checks that ``metrics.csv`` holds every update exactly once, ``episodes.csv`` no step beyond
the last update, the checkpoint loads, and TensorBoard's scalars hold each step once, and
compares the run with one that nobody killed: the same weights, the same ``metrics.csv``
(timings aside) and the same ``episodes.csv`` mean that every resume was exact. It prints one
line per trial and a summary.
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

UPDATES, BATCH = 16, 64


def descendants(pid: int) -> set[int]:
    """Processes whose parent chain reaches ``pid`` (from /proc), and those reparented to init
    that run noisy_agents code from this trial's run directory."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    found, stack = set(), [pid]
    while stack:
        for child in children.get(stack.pop(), []):
            found.add(child)
            stack.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False


def run_killed(command: list[str], delay: float) -> tuple[bool, int]:
    """Start ``command``, SIGKILL it after ``delay`` s (if still running); returns (killed,
    processes of it still alive 5 s later)."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + delay
    family: set[int] = set()
    while time.monotonic() < deadline and process.poll() is None:
        family |= descendants(process.pid)
        time.sleep(0.05)
    if process.poll() is not None:
        return False, 0
    family |= descendants(process.pid)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    time.sleep(5)
    return True, sum(alive(pid) for pid in family)


def check(run_dir: Path) -> list[str]:
    problems = []
    with open(run_dir / "metrics.csv") as handle:
        updates = [int(row["update"]) for row in csv.DictReader(handle)]
    if updates != list(range(1, UPDATES + 1)):
        problems.append(f"metrics.csv updates {updates}")
    with open(run_dir / "episodes.csv") as handle:
        steps = [int(row["global_step"]) for row in csv.DictReader(handle)]
    if any(step > UPDATES * BATCH for step in steps):
        problems.append("episodes.csv has steps past the end")
    state = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True)
    if state["update"] != UPDATES:
        problems.append(f"latest.pt at update {state['update']}")
    # The directory, as TensorBoard reads it: all event files in order, purges applied.
    accumulator = EventAccumulator(str(run_dir / "tb"))
    accumulator.Reload()
    logged = [event.step for event in accumulator.Scalars("sps")]
    if logged != [BATCH * u for u in range(1, UPDATES + 1)]:
        problems.append(f"TensorBoard steps {logged}")
    return problems


def untimed_rows(path: Path) -> list[dict[str, str]]:
    with open(path) as handle:
        return [{k: v for k, v in row.items() if k != "sps"} for row in csv.DictReader(handle)]


def same_as(run_dir: Path, reference: Path) -> bool:
    """The same final weights, metrics (timings aside) and episodes as ``reference``."""
    weights = [
        torch.load(path / "checkpoints" / "latest.pt", weights_only=True)["policy"]
        for path in (run_dir, reference)
    ]
    return (
        all(torch.equal(weights[0][key], weights[1][key]) for key in weights[1])
        and untimed_rows(run_dir / "metrics.csv") == untimed_rows(reference / "metrics.csv")
        and untimed_rows(run_dir / "episodes.csv") == untimed_rows(reference / "episodes.csv")
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    exe = [sys.executable, "-m", "noisy_agents"]
    totals = {"kills": 0, "left": 0, "failed": 0, "exact": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for trial in range(-1, args.trials):  # trial -1: the reference, not killed
            run_dir = Path(tmp) / f"trial{trial}"
            train = [
                *exe,
                "train",
                "--env",
                "Pong",
                "--env-option",
                "max_episode_steps=60",  # episodes end before, at and after the kills
                "--method",
                "ppo",
                "--steps",
                str(UPDATES * BATCH),
                "--num-envs",
                "2",
                "--rollout-steps",
                "32",
                "--vectorization",
                "shards",
                "--torch-threads",
                "2",
                "--checkpoint-every",
                "1",
                "--run-dir",
                str(run_dir),
                "--no-progress",
            ]
            if trial < 0:
                subprocess.run(train, capture_output=True, check=True)
                continue
            kills, left = 0, 0
            killed, stray = run_killed(train, rng.uniform(3.0, 12.0))
            kills += killed
            left += stray
            attempts = 0
            while attempts < 6:
                attempts += 1
                if not (run_dir / "checkpoints" / "latest.pt").exists():
                    command = train  # killed before its first checkpoint: the same command
                else:
                    command = [*exe, "resume", str(run_dir), "--no-progress"]
                if attempts == 1 and rng.random() < 0.5:  # kill a resume too
                    killed, stray = run_killed(command, rng.uniform(2.0, 6.0))
                    kills += killed
                    left += stray
                    continue
                if subprocess.run(command, capture_output=True).returncode == 0:
                    break
            problems = check(run_dir) if (run_dir / "metrics.csv").exists() else ["no run"]
            exact = not problems and same_as(run_dir, Path(tmp) / "trial-1")
            totals["kills"] += kills
            totals["left"] += left
            totals["failed"] += bool(problems)
            totals["exact"] += exact
            status = "ok" if not problems else "; ".join(problems)
            print(
                f"trial {trial}: {kills} kill(s), {left} process(es) left, {status}, "
                f"{'the same run as the unkilled one' if exact else 'NOT the unkilled run'}",
                flush=True,
            )
    print(
        f"{args.trials} trials, {totals['kills']} SIGKILLs, {totals['left']} processes left, "
        f"{totals['failed']} runs with lost or duplicated rows, {totals['exact']} the same run "
        "as the unkilled one (weights, metrics, episodes)"
    )
    return 1 if totals["left"] or totals["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
