"""The run directory: config, CSV logs, TensorBoard, checkpoints, event artefacts.

Layout::

    config.json          everything needed to rerun (a TrainConfig, every method and env option
                         resolved: defaults filled in)
    provenance.json      the code, libraries and machine that trained it, and each resume
    metrics.csv          one row per update
    episodes.csv         one row per finished episode
    tb/                  TensorBoard scalars
    checkpoints/         latest.pt (every update) and update_<N>.pt (every checkpoint_every)
    events/              cluster centres and the event gallery (methods that define events)
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import math
import os
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
import torch.utils.serialization

from noisy_agents.atomic import replaced_file
from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError, stops_deferred

#: The file the trainer writes into a run directory whose run trained to its last step.
DONE_MARKER = "done"
#: Where a run that stopped on a failure (a NaN) leaves its state, beside the last good one.
FAILURE_CHECKPOINT = "failure.pt"
#: Held (``flock``) by the process that trains a run, so that no second one writes to it.
LOCK_FILE = ".lock"
#: What trained the run (``noisy_agents.provenance``).
PROVENANCE_FILE = "provenance.json"
#: Keys every training checkpoint has.
CHECKPOINT_KEYS = {"config", "update", "global_step", "policy", "optimizer", "reward", "rng"}

METRICS_COLUMNS = (
    "update",
    "global_step",
    "sps",
    "intrinsic_reward_mean",
    "extrinsic_return_mean",
)
EPISODE_COLUMNS = ("global_step", "env_index", "extrinsic_return", "length")


class CsvLog:
    """An append-only CSV file whose header grows when rows bring new keys."""

    def __init__(self, path: Path, columns: Iterable[str]) -> None:
        self.path = path
        header: list[str] = []
        if path.exists():
            with path.open(newline="") as handle:
                header = next(csv.reader(handle), [])
        self.columns = list(dict.fromkeys([*header, *columns]))

    def rows(self) -> list[dict[str, str]]:
        """The complete rows: a last line still being written (no newline yet) is left out."""
        if not self.path.exists():
            return []
        text = self.path.read_text()
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        return list(csv.DictReader(io.StringIO(text, newline="")))

    def append(self, row: dict[str, Any]) -> None:
        """Add one row (a new column rewrites the file with it). A failed write (full disk)
        raises :class:`UserError`; a half-written row is skipped by readers."""
        try:
            new = [key for key in row if key not in self.columns]
            if new or not self.path.exists():
                self.columns += new
                self._rewrite(self.rows())
            with self.path.open("a", newline="") as handle:
                csv.DictWriter(handle, self.columns, restval="").writerow(
                    {key: _format(value) for key, value in row.items()}
                )
        except OSError as exc:
            raise UserError(
                f"cannot write {self.path} ({exc.strerror}); the checkpoints are intact: free "
                "space, then 'noisy-agents resume'"
            ) from None

    def create(self) -> None:
        """Write the header if the file does not exist yet, so readers find the columns."""
        if not self.path.exists():
            self._rewrite([])

    def keep_rows(self, keep: Any) -> None:
        """Drop the rows for which ``keep(row)`` is false (used when resuming)."""
        self._rewrite([row for row in self.rows() if keep(row)])

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        with replaced_file(self.path) as partial, partial.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, self.columns, restval="")
            writer.writeheader()
            writer.writerows(rows)


def _format(value: Any) -> Any:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return value


class CorruptProvenanceError(UserError):
    """A run's ``provenance.json`` exists but cannot be read."""


class RunDirectory:
    """Paths and I/O of one run directory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.config_path = self.path / "config.json"
        self.provenance_path = self.path / PROVENANCE_FILE
        self.checkpoints = self.path / "checkpoints"
        self.events = self.path / "events"
        self.tensorboard = self.path / "tb"

    @classmethod
    def create(cls, path: str | Path, config: TrainConfig) -> RunDirectory:
        """A new run directory at ``path``: a new or empty directory, or the directory of a run
        that stopped before its first checkpoint (a failed start, which it starts afresh).
        ``config`` is saved as given: resolve it first
        (:func:`~noisy_agents.resolution.create_run` does), so that config.json holds every
        option of the run. It is validated first: a config that cannot run gets no directory."""
        config.validate()
        run = cls(path)
        if run.path.exists() and not run.path.is_dir():
            raise UserError(f"--run-dir {run.path} is a file; choose a directory")
        if run.config_path.exists() and not run.failed_start():
            raise UserError(
                f"{run.path} already holds a run; use 'noisy-agents resume {run.path}' or "
                "choose another --run-dir"
            )
        if run.path.is_dir() and any(run.path.iterdir()) and not run.config_path.exists():
            raise UserError(
                f"--run-dir {run.path} is a directory with other files and no run; choose a new "
                "or empty directory"
            )
        try:
            for directory in (run.path, run.checkpoints, run.events, run.tensorboard):
                directory.mkdir(parents=True, exist_ok=True)
            # A failed start another process is starting again right now is its run, not ours.
            with run.lock():
                for log in (run.path / "metrics.csv", run.path / "episodes.csv"):
                    log.unlink(missing_ok=True)  # a failed start's partial files
                run.provenance_path.unlink(missing_ok=True)
                config.save(run.config_path)
        except OSError as exc:
            raise UserError(f"cannot write the run directory {run.path}: {exc.strerror}") from None
        return run

    def discard(self) -> None:
        """Undo :meth:`create` for a run that could not start (its env or method failed to
        build): the files a run writes go, then each of its directories that is left empty.
        A directory another process holds (:meth:`lock`) is that process's run: it stays."""
        try:
            held = self.lock()
        except UserError:
            return
        with held:
            for name in ("config.json", "metrics.csv", "episodes.csv", PROVENANCE_FILE, LOCK_FILE):
                (self.path / name).unlink(missing_ok=True)
        for directory in (self.checkpoints, self.events, self.tensorboard, self.path):
            with contextlib.suppress(OSError):  # not empty: something else lives there
                directory.rmdir()

    def lock(self) -> Any:
        """Hold this run directory for the calling process (an open file with an exclusive
        ``flock``, released when it is closed or the process dies); raises :class:`UserError`
        if another process holds it (two sweeps, or a sweep and a resume, on one run)."""
        handle = open(self.path / LOCK_FILE, "a+")  # noqa: SIM115 - held for the run's life
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise UserError(
                f"{self.path} is being written by {holder}; wait for it, or stop it first"
            ) from None
        handle.truncate(0)
        handle.write(f"process {os.getpid()}\n")
        handle.flush()
        return handle

    def failed_start(self) -> bool:
        """A run directory whose run stopped before its first checkpoint."""
        return (
            self.config_path.exists()
            and not self.latest_checkpoint.exists()
            and not self.periodic_checkpoints()
        )

    @classmethod
    def open(cls, path: str | Path) -> RunDirectory:
        """An existing run directory; raises :class:`UserError` if ``path`` holds no run."""
        run = cls(path)
        if run.path.is_file():
            raise UserError(f"{run.path} is a file, not a run directory")
        if not run.path.is_dir():
            raise UserError(f"run directory {run.path} does not exist")
        if not run.config_path.exists():
            raise UserError(f"{run.path} has no config.json: it is not a run directory")
        return run

    def config(self) -> TrainConfig:
        """The run's config.json."""
        return TrainConfig.load(self.config_path)

    def write_provenance(self, provenance: dict[str, Any]) -> None:
        """Write ``provenance.json`` (atomically: a reader never sees half of it)."""
        with replaced_file(self.provenance_path) as partial:
            partial.write_text(json.dumps(provenance, indent=2) + "\n")

    def provenance(self) -> dict[str, Any] | None:
        """``provenance.json``, or ``None`` for a run that has none (it predates them); raises
        :class:`CorruptProvenanceError` for a file that is there but unreadable, which no command
        replaces."""
        if not self.provenance_path.exists():
            return None
        try:
            provenance = json.loads(self.provenance_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            reason = f"{type(exc).__name__}: {str(exc)[:80]}"
        else:
            if isinstance(provenance, dict):
                return provenance
            reason = f"a JSON {type(provenance).__name__}, not an object"
        raise CorruptProvenanceError(
            f"{self.provenance_path} is corrupt ({reason}); nothing rewrites it: restore it "
            "from a backup or git, or move it aside to go on without the run's provenance"
        )

    def record_resume(self, resume: dict[str, Any]) -> None:
        """Add a resume (``noisy_agents.provenance.resume_record``) to ``provenance.json``; a
        run without one gets a file that says its start was not recorded. Only a resume that
        trains records one."""
        provenance = self.provenance() or {"started": None, "resumes": []}
        provenance.setdefault("resumes", []).append(resume)
        self.write_provenance(provenance)

    def metrics_log(self) -> CsvLog:
        """The per-update log, ``metrics.csv``."""
        return CsvLog(self.path / "metrics.csv", METRICS_COLUMNS)

    def episodes_log(self, extra_columns: Iterable[str] = ()) -> CsvLog:
        """The per-episode log, ``episodes.csv`` (``extra_columns``: env counters)."""
        return CsvLog(self.path / "episodes.csv", (*EPISODE_COLUMNS, *extra_columns))

    def mark_finished(self, global_step: int) -> None:
        """Mark the run trained to its last step (:data:`DONE_MARKER`, with its step count)."""
        (self.path / DONE_MARKER).write_text(json.dumps({"global_step": global_step}) + "\n")

    def finished_steps(self) -> int | None:
        """The steps of a run marked finished (0 if the marker is unreadable); ``None`` for a
        run that is not."""
        try:
            text = (self.path / DONE_MARKER).read_text()
        except FileNotFoundError:
            return None
        try:
            return int(json.loads(text)["global_step"])
        except (ValueError, KeyError, TypeError):
            return 0

    @property
    def latest_checkpoint(self) -> Path:
        """``checkpoints/latest.pt``, written after every update."""
        return self.checkpoints / "latest.pt"

    def save_checkpoint(
        self, state: dict[str, Any], update: int, periodic: bool, keep: int = 0
    ) -> Path:
        """Write ``latest.pt`` (and ``update_<N>.pt`` if periodic) atomically (temp + rename);
        keep the newest ``keep`` periodic checkpoints (0: all).

        Only periodic checkpoints are forced to disk (``fsync``): a process that dies leaves
        ``latest.pt`` whole in the page cache, and if the machine itself goes down before
        the kernel wrote it, :meth:`load_checkpoint` falls back to the newest periodic one.
        Syncing ``latest.pt`` after every update took a noticeable share of a large module's
        iteration (``BENCHMARKS.md``, "What was changed")."""
        try:
            with stops_deferred():
                _atomic_torch_save(state, self.latest_checkpoint, durable=False)
                if periodic:
                    _atomic_torch_save(state, self.checkpoints / f"update_{update:06d}.pt")
        except (OSError, RuntimeError) as exc:
            raise UserError(
                f"cannot write a checkpoint in {self.checkpoints} ({_write_error(exc)}); the last "
                "one written is intact: free space, then 'noisy-agents resume'"
            ) from None
        if keep:
            for old in self.periodic_checkpoints()[:-keep]:
                old.unlink(missing_ok=True)
        return self.latest_checkpoint

    def save_failure(self, state: dict[str, Any]) -> Path:
        """The state at a failure (say a NaN), for debugging; ``latest.pt`` stays the last good."""
        path = self.checkpoints / FAILURE_CHECKPOINT
        _atomic_torch_save(state, path)
        return path

    def periodic_checkpoints(self) -> list[Path]:
        """``update_<N>.pt`` files, oldest first."""
        return sorted(self.checkpoints.glob("update_*.pt"))

    def load_checkpoint(self, path: Path | None = None) -> dict[str, Any]:
        """Load a checkpoint without running any code from it (``weights_only=True``).

        Without ``path``: ``latest.pt``, or if that is unreadable the newest readable
        ``update_<N>.pt`` (with a warning on stderr).
        """
        if path is not None:
            return _load(path)
        if not self.latest_checkpoint.exists() and not self.periodic_checkpoints():
            raise UserError(
                f"no checkpoint in {self.checkpoints}; the run saved none yet, start it again "
                "with the same 'noisy-agents train' command"
            )
        candidates = [self.latest_checkpoint, *reversed(self.periodic_checkpoints())]
        problems = []
        for candidate in candidates:
            if not candidate.exists():
                continue
            try:
                state = _load(candidate)
            except UserError as exc:
                problems.append(str(exc))
                continue
            if candidate != self.latest_checkpoint:
                print(
                    f"warning: {self.latest_checkpoint.name} is unreadable; resuming from "
                    f"{candidate.name}",
                    file=sys.stderr,
                )
            return state
        raise UserError(f"no readable checkpoint in {self.checkpoints}: {problems[0]}")


def _load(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise UserError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise UserError(
            f"checkpoint {path} is corrupt or not a noisy-agents checkpoint ({type(exc).__name__})"
        ) from None
    if not isinstance(state, dict) or not set(state) >= CHECKPOINT_KEYS:
        raise UserError(f"checkpoint {path} is not a noisy-agents training checkpoint")
    return state


def enclosing_run(path: str | Path) -> Path | None:
    """The run directory that ``path`` is or lies inside (a directory holding a run's
    ``config.json``), if any; ``path`` need not exist."""
    path = Path(path).resolve()
    for candidate in (path, *path.parents):
        if (candidate / "config.json").is_file() and (candidate / "metrics.csv").is_file():
            return candidate
    return None


def check_output(path: str | Path, what: str, suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` as a place a command may write its output ``what`` to, or a :class:`UserError`
    that names it and says why not: a path in a run directory (a run's files are written only
    by the command that trains it), a suffix not in ``suffixes`` (when given), or a folder that
    cannot be written (the nearest existing one, for a path not made yet)."""
    path = Path(path)
    run = enclosing_run(path)
    if run is not None:
        raise UserError(
            f"{what} {path} lies in the run directory {run}, whose files only training writes: "
            "write it elsewhere"
        )
    if suffixes and path.suffix.lower() not in suffixes:
        raise UserError(f"{what} {path}: name a {' or '.join(suffixes)} file")
    existing = next(p for p in (path.resolve(), *path.resolve().parents) if p.exists())
    folder = existing if existing.is_dir() else existing.parent
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"{what} {path}: cannot write in {folder} (permission denied)")
    return path


def is_finished(run_dir: Path) -> bool:
    """Whether the run trained to its last step (its :data:`DONE_MARKER` file)."""
    return (run_dir / DONE_MARKER).is_file()


def _write_error(exc: BaseException) -> str:
    """The OS's reason for a failed write: torch.save reports a full disk as a RuntimeError
    raised while it handles the OSError."""
    while exc is not None and not isinstance(exc, OSError):
        exc = exc.__context__
    return exc.strerror if exc is not None and exc.strerror else "the write failed"


def _atomic_torch_save(state: dict[str, Any], path: Path, durable: bool = True) -> None:
    # torch.load checks no zip CRC (a flipped byte loads silently): computing them took a third
    # of the time torch.save spends on a 191 MB state. A file object, not a path: torch's own
    # writer reports a full disk without the OS's reason, Python's file keeps it.
    with (
        replaced_file(path, durable) as partial,
        partial.open("wb") as file,
        torch.utils.serialization.config.patch({"save.compute_crc32": False}),
    ):
        torch.save(state, file)
