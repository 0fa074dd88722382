"""Give committed AEP runs back the frames their web pages show, where the ``examples.npz`` that
``events/frames.npz`` is made from was lost: a run trained before AEP kept ``frames.npz``, or one
that finished on a machine that went away before the record committed it.

    python experiments/replay_heard_frames.py results/cpu-100k/Asteroids/aep/seed0 ...

A run trains the same way again at the same commit on the same kind of CPU (README,
Determinism), so this trains each run's config again into a scratch directory, at the commit its
``provenance.json`` names (with the record's worktree and venv for that commit, made if
missing), saving its artefacts after every update, until it has an example clip under every name
in the run's ``events/clips/``. Only if each of those clips is the run's own, byte for byte, does
it write the run's ``events/frames.npz`` from the replay's examples; otherwise it says how many
differ and writes nothing (on another CPU kind a replay drifts like a new seed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Seconds between looks at the replay's artefacts.
POLL = 0.5


def replay(run: Path, into: Path) -> None:
    """Train ``run``'s config again into ``into`` with this interpreter's noisy_agents, saving
    its artefacts after every update; Ctrl-C (SIGINT) stops it quietly."""
    from noisy_agents.agent.trainer import Trainer
    from noisy_agents.config import TrainConfig
    from noisy_agents.runs import RunDirectory

    # A shell's background job starts with SIGINT ignored, and the replay stops at a SIGINT.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    values = json.loads((run / "config.json").read_text())
    # Saving artefacts and skipping TensorBoard audio change no random draw of the training.
    values.update(run_dir=str(into), checkpoint_every=1, progress=False)
    if "tb_audio" in values:  # older commits log no audio
        values["tb_audio"] = False
    config = TrainConfig.from_dict(values)
    with contextlib.suppress(KeyboardInterrupt):
        Trainer(config, RunDirectory.create(into, config)).train()


def snapshot(events: Path, heard: Path) -> bool:
    """Copy a replay's ``events`` to ``heard`` between two of its saves; whether the copy's
    ``examples.npz`` is whole (not caught mid-write)."""
    shutil.rmtree(heard, ignore_errors=True)
    shutil.copytree(events, heard)
    try:
        with np.load(heard / "examples.npz") as examples:
            examples["events"]
    except (OSError, ValueError, KeyError):
        return False
    return True


def replay_until_heard(run: Path, python: Path, heard: Path, scratch: Path) -> str | None:
    """Replay ``run`` with ``python`` into ``scratch`` until its artefacts hold a clip under
    every name of ``run``'s clips, and copy them to ``heard``; ``None``, or why it could not."""
    wanted = {path.name for path in (run / "events" / "clips").glob("*.wav")}
    events = scratch / "events"
    child = subprocess.Popen([str(python), __file__, "--replay-into", str(scratch), str(run)])
    saved = 0.0
    while True:
        ended = child.poll() is not None
        examples = events / "examples.npz"
        if examples.exists() and examples.stat().st_mtime != saved:
            saved = examples.stat().st_mtime
            names = {path.name for path in (events / "clips").glob("*.wav")}
            # A class's first clips never change once kept: this save has the run's clips.
            if wanted <= names and snapshot(events, heard):
                child.send_signal(signal.SIGINT)
                child.wait()
                return None
        if ended:
            if child.returncode:
                return f"the replay failed (exit status {child.returncode}, its error above)"
            return "the replay ended without every clip of the run"
        time.sleep(POLL)


def python_of(run: Path) -> Path:
    """The python of the run's commit: the record's worktree and venv for it."""
    sys.path.insert(0, str(Path(__file__).parent))
    import record
    import yaml

    commit = json.loads((run / "provenance.json").read_text())["git_commit"]
    queue = yaml.safe_load(record.QUEUE.read_text())
    return record.prepare(queue, {"commit": commit})[1]


def restore(run: Path, python: Path) -> str:
    """Replay ``run`` with ``python`` and write its ``events/frames.npz`` if the replay's clips
    are the run's; one line saying what happened."""
    from noisy_agents.rewards.aep.targets import write_heard_frames

    clips = run / "events" / "clips"
    with tempfile.TemporaryDirectory() as scratch:
        heard = Path(scratch) / "heard"
        failure = replay_until_heard(run, python, heard, Path(scratch) / "replay")
        if failure:
            return f"{run}: {failure}; nothing written"
        # A replay that is the run keeps no clip the run lacks: the run's clips are of its last
        # save, and a class's first clips never change once kept.
        mine, theirs = sorted(clips.glob("*.wav")), sorted((heard / "clips").glob("*.wav"))
        differ = [
            path.name
            for path in mine
            if not (heard / "clips" / path.name).is_file()
            or path.read_bytes() != (heard / "clips" / path.name).read_bytes()
        ]
        if differ or len(theirs) != len(mine):
            return (
                f"{run}: the replay's clips are not the run's ({len(differ)} of {len(mine)} "
                f"differ, {len(theirs)} against {len(mine)} clips); nothing written"
            )
        with np.load(heard / "examples.npz") as examples:
            write_heard_frames(run / "events", examples["frames"], examples["events"])
    return f"{run}: its {len(mine)} clips replayed byte for byte; events/frames.npz written"


def main() -> None:
    """Restore the named runs' frames (or, as ``--replay-into``, be one replay)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="committed AEP run directories")
    parser.add_argument(
        "--python",
        type=Path,
        help="replay with this interpreter instead of the run's commit's (its venv)",
    )
    parser.add_argument("--replay-into", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.replay_into is not None:
        replay(args.runs[0].resolve(), args.replay_into)
        return
    for run in args.runs:
        run = run.resolve()
        if not (run / "events" / "clips").is_dir():
            sys.exit(f"error: {run} has no events/clips/: name an AEP run directory")
        if (run / "events" / "frames.npz").exists():
            print(f"{run}: has events/frames.npz already")
            continue
        if args.python is None and not (run / "provenance.json").is_file():
            sys.exit(f"error: {run} has no provenance.json to name its commit: pass --python")
        print(restore(run, args.python or python_of(run)), flush=True)


if __name__ == "__main__":
    main()
