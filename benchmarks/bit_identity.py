"""Does a refactor change a number? Small real runs, saved once, compared after the change.

    python benchmarks/bit_identity.py save /tmp/before      # on the old code
    python benchmarks/bit_identity.py compare /tmp/before   # new code: exit 1 on a difference
    python benchmarks/bit_identity.py compare /tmp/before --cases frostbite-rnd   # some only

Each case is a `noisy-agents train` run (AEP and RND on Frostbite, AEP on Billiard, See-Hear-
Explore and AEP's three ablations on Frostbite) with one torch thread and sync envs, long enough
to cross a reward-stage change (AEP's phase switch), the baselines' warm-up, episode ends and a
resume from a mid-run checkpoint. Compared: every tensor of the final checkpoint's policy,
optimiser, reward module and normaliser, and ``metrics.csv`` and ``episodes.csv`` cell by cell
(``sps``, the wall-clock rate, aside).
"""

from __future__ import annotations

import argparse
import csv
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import torch

COMMON = shlex.split(
    "--num-envs 2 --rollout-steps 32 --vectorization sync --torch-threads 1 --device cpu "
    "--checkpoint-every 2 --keep-checkpoints 0 --no-progress"
)
CASES: dict[str, list[str]] = {
    name: shlex.split(arguments)
    for name, arguments in {
        "frostbite-aep": "--env Frostbite --method aep --steps 640 "
        "--env-option max_episode_steps=90 "
        "--reward-option collect_steps=256 --reward-option max_events=4",
        "frostbite-rnd": "--env Frostbite --method rnd --steps 512 "
        "--env-option max_episode_steps=90 --reward-option init_steps=128",
        "billiard-aep": "--env Billiard --method aep --steps 512 "
        "--env-option max_episode_steps=70 "
        "--reward-option collect_steps=192 --reward-option max_events=4",
        "frostbite-audio-visual": "--env Frostbite --method audio-visual --steps 384 "
        "--env-option max_episode_steps=60 --reward-option init_steps=96",
        "frostbite-aep-random-collection": "--env Frostbite --method aep-random-collection "
        "--steps 512 --env-option max_episode_steps=90 "
        "--reward-option collect_steps=256 --reward-option max_events=4",
        "frostbite-sound-regression": "--env Frostbite --method sound-regression --steps 512 "
        "--env-option max_episode_steps=90 --reward-option collect_steps=256",
        "frostbite-sound-novelty": "--env Frostbite --method sound-novelty --steps 256 "
        "--env-option max_episode_steps=90",
    }.items()
}
#: Columns that measure the machine, not the run.
TIMING = {"sps"}


def train(name: str, out: Path) -> Path:
    run = out / name
    shutil.rmtree(run, ignore_errors=True)
    command = [sys.executable, "-m", "noisy_agents", "train", *COMMON, *CASES[name]]
    subprocess.run([*command, "--run-dir", str(run)], check=True)
    # A second run resumed from its middle checkpoint must land on the same numbers too.
    resumed = out / f"{name}-resumed"
    shutil.rmtree(resumed, ignore_errors=True)
    shutil.copytree(run, resumed)
    checkpoints = sorted((resumed / "checkpoints").glob("update_*.pt"))
    middle = checkpoints[len(checkpoints) // 2 - 1]
    shutil.copy(middle, resumed / "checkpoints" / "latest.pt")
    for later in checkpoints[len(checkpoints) // 2 :]:
        later.unlink()
    (resumed / "done").unlink(missing_ok=True)
    subprocess.run(
        [sys.executable, "-m", "noisy_agents", "resume", str(resumed), "--no-progress"], check=True
    )
    return run


def flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        items: dict[str, Any] = {}
        for key, inner in value.items():
            items.update(flatten(inner, f"{prefix}/{key}"))
        return items
    if isinstance(value, list | tuple):
        items = {}
        for index, inner in enumerate(value):
            items.update(flatten(inner, f"{prefix}[{index}]"))
        return items
    return {prefix: value}


def checkpoint_differences(before: Path, after: Path) -> list[str]:
    load = lambda path: torch.load(path, map_location="cpu", weights_only=False)  # noqa: E731
    old, new = load(before), load(after)
    differences = []
    for part in ("policy", "optimizer", "reward"):
        old_items, new_items = flatten(old[part]), flatten(new[part])
        if old_items.keys() != new_items.keys():
            differences.append(
                f"{part}: other entries {sorted(old_items.keys() ^ new_items.keys())}"
            )
            continue
        for key, value in old_items.items():
            other = new_items[key]
            same = torch.equal(value, other) if isinstance(value, torch.Tensor) else value == other
            if not same:
                differences.append(f"{part}{key}")
    return differences


def csv_differences(before: Path, after: Path) -> list[str]:
    def rows(path: Path) -> list[dict[str, str]]:
        with path.open() as handle:
            return [
                {k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)
            ]

    old, new = rows(before), rows(after)
    if len(old) != len(new):
        return [f"{before.name}: {len(old)} rows before, {len(new)} after"]
    return [
        f"{before.name} row {index}: {key} {row[key]!r} -> {new[index].get(key)!r}"
        for index, row in enumerate(old)
        for key in row
        if row[key] != new[index].get(key)
    ]


def compare(reference: Path, out: Path, cases: list[str]) -> list[str]:
    differences = []
    for name in cases:
        for run in (name, f"{name}-resumed"):
            old, new = reference / run, out / run
            differences += [
                f"{run}: {d}"
                for d in checkpoint_differences(
                    old / "checkpoints" / "latest.pt", new / "checkpoints" / "latest.pt"
                )
            ]
            for log in ("metrics.csv", "episodes.csv"):
                differences += [f"{run}: {d}" for d in csv_differences(old / log, new / log)]
    return differences


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("save", "compare"))
    parser.add_argument("reference", type=Path, help="where the old code's runs are (or go)")
    parser.add_argument("--out", type=Path, help="compare: where the new runs go")
    parser.add_argument(
        "--cases", nargs="+", choices=list(CASES), default=list(CASES), help="default: all"
    )
    args = parser.parse_args()
    out = (
        args.reference
        if args.action == "save"
        else (args.out or args.reference.with_name(args.reference.name + "-after"))
    )
    out.mkdir(parents=True, exist_ok=True)
    for name in args.cases:
        train(name, out)
    if args.action == "save":
        print(f"saved {len(args.cases)} cases (and their resumes) in {out}")
        return
    differences = compare(args.reference, out, args.cases)
    for line in differences:
        print(line)
    print(f"{len(args.cases)} cases and their resumes: {len(differences)} difference(s)")
    sys.exit(1 if differences else 0)


if __name__ == "__main__":
    main()
