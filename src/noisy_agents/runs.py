"""The run directory: config, CSV logs, TensorBoard, checkpoints, event artefacts.

Layout::

    config.json          everything needed to rerun (a TrainConfig)
    metrics.csv          one row per update
    episodes.csv         one row per finished episode
    tb/                  TensorBoard scalars
    checkpoints/         latest.pt (every update) and update_<N>.pt (every checkpoint_every)
    events/              cluster centres and the event gallery (methods that define events)
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError

#: The file a sweep writes into a run directory whose run trained to its last step.
DONE_MARKER = "done"

METRICS_COLUMNS = (
    "update",
    "global_step",
    "sps",
    "intrinsic_reward_mean",
    "extrinsic_return_mean",
    "phase",
    "n_events",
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
        if not self.path.exists():
            return []
        with self.path.open(newline="") as handle:
            return list(csv.DictReader(handle))

    def append(self, row: dict[str, Any]) -> None:
        new = [key for key in row if key not in self.columns]
        if new or not self.path.exists():
            self.columns += new
            self._rewrite(self.rows())
        with self.path.open("a", newline="") as handle:
            csv.DictWriter(handle, self.columns, restval="").writerow(
                {key: _format(value) for key, value in row.items()}
            )

    def create(self) -> None:
        """Write the header if the file does not exist yet, so readers find the columns."""
        if not self.path.exists():
            self._rewrite([])

    def keep_rows(self, keep: Any) -> None:
        """Drop the rows for which ``keep(row)`` is false (used when resuming)."""
        self._rewrite([row for row in self.rows() if keep(row)])

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        temporary = self.path.with_suffix(".tmp")
        with temporary.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, self.columns, restval="")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(temporary, self.path)


def _format(value: Any) -> Any:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return value


class RunDirectory:
    """Paths and I/O of one run directory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.config_path = self.path / "config.json"
        self.checkpoints = self.path / "checkpoints"
        self.events = self.path / "events"
        self.tensorboard = self.path / "tb"

    @classmethod
    def create(cls, path: str | Path, config: TrainConfig) -> RunDirectory:
        run = cls(path)
        if run.config_path.exists():
            raise UserError(
                f"{run.path} already holds a run; use 'noisy-agents resume {run.path}' or "
                "choose another --run-dir"
            )
        for directory in (run.path, run.checkpoints, run.events, run.tensorboard):
            directory.mkdir(parents=True, exist_ok=True)
        config.save(run.config_path)
        return run

    @classmethod
    def open(cls, path: str | Path) -> RunDirectory:
        run = cls(path)
        if not run.path.is_dir():
            raise UserError(f"run directory {run.path} does not exist")
        if not run.config_path.exists():
            raise UserError(f"{run.path} has no config.json: it is not a run directory")
        return run

    def config(self) -> TrainConfig:
        return TrainConfig.load(self.config_path)

    def metrics_log(self) -> CsvLog:
        return CsvLog(self.path / "metrics.csv", METRICS_COLUMNS)

    def episodes_log(self, extra_columns: Iterable[str] = ()) -> CsvLog:
        return CsvLog(self.path / "episodes.csv", (*EPISODE_COLUMNS, *extra_columns))

    @property
    def latest_checkpoint(self) -> Path:
        return self.checkpoints / "latest.pt"

    def save_checkpoint(self, state: dict[str, Any], update: int, periodic: bool) -> Path:
        """Write ``latest.pt`` (and ``update_<N>.pt`` if periodic) atomically (temp + rename)."""
        _atomic_torch_save(state, self.latest_checkpoint)
        if periodic:
            _atomic_torch_save(state, self.checkpoints / f"update_{update:06d}.pt")
        return self.latest_checkpoint

    def load_checkpoint(self, path: Path | None = None) -> dict[str, Any]:
        """Load a checkpoint without running any code from it (``weights_only=True``)."""
        path = path or self.latest_checkpoint
        if not path.exists():
            raise UserError(f"no checkpoint at {path}; the run saved none yet, start it again")
        try:
            return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
            raise UserError(
                f"checkpoint {path} is corrupt or not a noisy-agents checkpoint "
                f"({type(exc).__name__}); delete it to fall back to an earlier one"
            ) from None


def is_finished(run_dir: Path) -> bool:
    """Whether a sweep marked the run finished (its :data:`DONE_MARKER` file)."""
    return (run_dir / DONE_MARKER).is_file()


def _atomic_torch_save(state: dict[str, Any], path: Path) -> None:
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(handle, "wb") as file:
            torch.save(state, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
