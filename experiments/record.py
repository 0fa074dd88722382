"""Drive the committed record: train its sweeps in order from a fixed commit, and commit each run
as it finishes.

    python experiments/record.py             # go on with the record, wherever it stands
    python experiments/record.py --plan      # what is left, without training anything

The queue (``experiments/record-queue.yaml``) names the commit the record trains with and the
sweeps in the order they run. On a fresh machine this makes a git worktree of that commit and a
venv for it (beside the checkout, as ``../record-wt-<commit>`` and ``../venv-rec-<commit>``;
a step may name a later commit of its own), then runs each sweep
from there into this checkout's ``results/``: two runs at a time, one torch thread each. Finished
runs are skipped and unfinished ones resume from their checkpoints, so a second call goes on
where the first stopped. Every minute, the runs that finished are committed to this checkout with
their ``sweep.json`` and a regenerated ``docs/results.md`` (by this checkout's ``noisy-agents
report``; if it fails, the runs are committed alone and the log says why).

Ctrl-C or SIGTERM stops the sweep in flight (its runs resume next time), commits what finished,
and exits with one line.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from noisy_agents.rewards.aep.targets import write_heard_frames

ROOT = Path(__file__).resolve().parents[1]
QUEUE = ROOT / "experiments" / "record-queue.yaml"
#: Seconds between looks for finished runs to commit.
COMMIT_EVERY = 60.0
#: Runs named in a commit message before the rest are only counted.
NAMED_RUNS = 4


def git(*args: str, check: bool = True) -> str:
    """``git args`` in this checkout; its stdout."""
    done = subprocess.run(
        ["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=False
    )
    if check and done.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout


def log(message: str) -> None:
    """A line of the driver's log, with the time."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


# ------------------------------------------------------------------------- the fixed code
def prepare(queue: dict, step: dict) -> tuple[Path, Path]:
    """The worktree at the step's commit (the queue's, unless the step names its own) and the
    python of its venv, made if missing."""
    commit = git("rev-parse", "--verify", f"{step.get('commit', queue['commit'])}^{{commit}}")
    commit = commit.strip()
    worktree = (ROOT / queue["worktree"].format(commit=commit[:7])).resolve()
    if not worktree.exists():
        log(f"making the worktree {worktree} at {commit[:7]}")
        git("worktree", "prune")
        git("worktree", "add", "--detach", str(worktree), commit)
    head = subprocess.run(
        ["git", "-C", str(worktree), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    if head != commit:
        sys.exit(
            f"error: {worktree} is at {head[:7]}, the queue's commit is {commit[:7]}: move it "
            f"('git -C {worktree} checkout --detach {commit[:7]}') or remove it"
        )
    venv = (ROOT / queue["venv"].format(commit=commit[:7])).resolve()
    python = venv / "bin" / "python"
    if not python.exists():
        log(f"making the venv {venv} (pip install -e {worktree}[dev]; a few minutes)")
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", "-q", "-e", f"{worktree}[dev]"], check=True
        )
    return worktree, python


# ------------------------------------------------------------------------------ committing
def finished_uncommitted() -> list[Path]:
    """Run directories under results/ whose ``done`` marker git does not track yet."""
    untracked = git("ls-files", "--others", "--exclude-standard", "results").splitlines()
    return sorted(ROOT / Path(line).parent for line in untracked if line.endswith("/done"))


def add_heard_frames(run: Path) -> bool:
    """Give a run trained before AEP saved ``events/frames.npz`` (the record's fixed commit may
    be older) the frames its web page shows, from its uncommitted ``examples.npz``; whether it
    wrote them."""
    events = run / "events"
    if not (events / "examples.npz").is_file() or (events / "frames.npz").exists():
        return False
    with np.load(events / "examples.npz") as examples:
        write_heard_frames(events, examples["frames"], examples["events"])
    return True


def commit_finished(report: bool = True) -> int:
    """Commit every finished, uncommitted run with its sweep.json (and the regenerated results
    page); the number of runs committed."""
    runs = finished_uncommitted()
    if not runs:
        return 0
    page = "page not regenerated"
    if report:
        # A run that finishes while the page is made would be on the page but not in the
        # commit: make the page again until the finished runs stand still.
        for _ in range(3):
            made = subprocess.run(
                [sys.executable, "-m", "noisy_agents", "report", "results", "--out",
                 "docs/results.md", "--finished"],
                cwd=ROOT, capture_output=True, text=True, check=False,
            )  # fmt: skip
            now = finished_uncommitted()
            if now == runs:
                break
            runs = now
        if made.returncode == 0:
            page = "docs/results.md regenerated"
        else:
            log(f"report failed, committing the runs alone: {made.stderr.strip()[-300:]}")
    for run in runs:
        add_heard_frames(run)
    sweeps = sorted({run.relative_to(ROOT / "results").parts[0] for run in runs})
    paths = [str(run.relative_to(ROOT)) for run in runs]
    paths += [f"results/{sweep}/sweep.json" for sweep in sweeps]
    if page != "page not regenerated":
        # The page and its plots only: other docs may be someone's work in progress.
        paths += git("ls-files", "--others", "--modified", "--", "docs/results*").split()
    names = [str(run.relative_to(ROOT / "results")) for run in runs]
    listed = ", ".join(names[:NAMED_RUNS])
    if len(names) > NAMED_RUNS:
        listed += f" and {len(names) - NAMED_RUNS} more"
    message = f"record: {len(runs)} more finished run(s) ({listed}); {page}"
    for attempt in range(5):  # another git command may hold the index for a moment
        try:
            git("add", "--", *paths)
            git("commit", "-q", "-m", message, "--", *paths)
            log(message)
            return len(runs)
        except RuntimeError as exc:
            if "index.lock" not in str(exc) or attempt == 4:
                raise
            time.sleep(2.0)
    return 0


class Committer(threading.Thread):
    """Commits finished runs every :data:`COMMIT_EVERY` seconds until stopped."""

    def __init__(self, report: bool) -> None:
        super().__init__(daemon=True)
        self.report = report
        self.stopping = threading.Event()

    def run(self) -> None:
        """Commit, wait, commit... until :attr:`stopping` is set."""
        while not self.stopping.wait(COMMIT_EVERY):
            try:
                commit_finished(self.report)
            except RuntimeError as exc:  # a failed commit is tried again next time
                log(f"commit failed, trying again in {COMMIT_EVERY:.0f} s: {exc}")


# ---------------------------------------------------------------------------------- sweeps
def sweep_command(python: Path, step: dict, queue: dict) -> list[str]:
    """The ``noisy-agents sweep`` command of a queue step, run with the worktree's python."""
    command = [
        str(python), "-m", "noisy_agents", "sweep", step["sweep"],
        "--out", str(ROOT / "results" / step["sweep"]),
        "--max-parallel", str(queue["max_parallel"]),
        "--cpus-per-run", str(queue["cpus_per_run"]),
    ]  # fmt: skip
    if step.get("methods"):
        command += ["--methods", *step["methods"]]
    return command


def step_name(step: dict) -> str:
    """``sweep`` or ``sweep (methods...)``."""
    methods = step.get("methods")
    return step["sweep"] + (f" ({' '.join(methods)})" if methods else "")


def main() -> int:
    """Train the queue's steps in order, committing finished runs as they come."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--queue", type=Path, default=QUEUE, help="the queue file")
    parser.add_argument("--plan", action="store_true", help="list the queue's steps and stop")
    parser.add_argument("--no-report", action="store_true", help="commit runs without the page")
    args = parser.parse_args()
    queue = yaml.safe_load(args.queue.read_text())
    if args.plan:
        for number, step in enumerate(queue["steps"], 1):
            print(f"{number}. {step_name(step)} at {step.get('commit', queue['commit'])}")
        return 0
    logs = (ROOT / queue["logs"]).resolve()
    logs.mkdir(parents=True, exist_ok=True)

    child: subprocess.Popen | None = None
    stopped = threading.Event()

    def stop(signum: int, _frame: object) -> None:
        stopped.set()
        if child is not None and child.poll() is None:
            # SIGTERM, not SIGINT: a driver started in the background (nohup ... &) passes an
            # ignored SIGINT on to its children. The sweep stops Ray; its runs resume next time.
            child.send_signal(signal.SIGTERM)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    committer = Committer(report=not args.no_report)
    committer.start()
    try:
        for step in queue["steps"]:
            if stopped.is_set():
                break
            worktree, python = prepare(queue, step)
            log_file = logs / f"{step['sweep']}-{'-'.join(step.get('methods', ['all']))}.log"
            log(f"sweep {step_name(step)} from {worktree} (log: {log_file})")
            with open(log_file, "a") as out:
                child = subprocess.Popen(
                    sweep_command(python, step, queue), cwd=worktree, stdout=out,
                    stderr=subprocess.STDOUT, start_new_session=True,
                )  # fmt: skip
                code = child.wait()
            log(f"sweep {step_name(step)} ended with exit status {code}")
    finally:
        committer.stopping.set()
        commit_finished(not args.no_report)
    if stopped.is_set():
        print(
            "record: stopped; finished runs are committed, the rest resume with "
            "'python experiments/record.py'",
            file=sys.stderr,
        )
        return 130
    log("the queue is done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
