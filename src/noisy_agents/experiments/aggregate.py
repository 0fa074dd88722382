"""Many run directories -> learning curves and final scores per (env, method), over seeds.

Curves are mean ± std over seeds on a common step grid (the union of the seeds' steps, each
seed linearly interpolated inside its own range and absent outside it), so runs of different
lengths or batch sizes can be averaged; ``Curve.count`` says how many seeds each point has.
The std is the sample std (ddof 1): a point with a single seed has none (NaN).

A run has two scores, both on its episodes' :func:`score_columns` value: its end
(:func:`final_score`, the mean over the episodes that ended in its last 10% of agent steps) and
its whole run (:func:`whole_run_score`, the mean over all its episodes: the area under its
learning curve).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from noisy_agents.config import TrainConfig
from noisy_agents.errors import UserError
from noisy_agents.runs import (
    EPISODE_COLUMNS,
    CorruptProvenanceError,
    CsvLog,
    RunDirectory,
    is_finished,
)

#: What a game's runs are scored on, per episode: the first of these every run logs. Billiard
#: logs ``agent_object_contacts`` (the paper's claim: the agent interacts with objects) and
#: ``collisions`` (every audible contact, the only count of runs made before the split by kind);
#: other games score the extrinsic return.
SCORE_COLUMNS = ("agent_object_contacts", "collisions", "extrinsic_return")
#: Curve kinds of per-episode counters -> the ``episodes.csv`` column they average: Billiard's
#: contacts of each kind, and all of them.
EPISODE_CURVES = {
    "agent-object": "agent_object_contacts",
    "object-object": "object_object_contacts",
    "agent-cushion": "agent_cushion_contacts",
    "object-cushion": "object_cushion_contacts",
    "felt": "felt_contacts",
    "collisions": "collisions",
}
CURVE_KINDS = ("return", "intrinsic", *EPISODE_CURVES)
METRICS = ("mean", "max")
#: The last this fraction of a run's episodes make its final score (metric mean).
FINAL_FRACTION = 0.1
#: Episodes in the moving average of the per-episode counter curves (the trainer's return window).
COUNTER_WINDOW = 20


@dataclass(frozen=True)
class RunData:
    """One run directory's config and logs, as float columns (NaN where a cell is blank), and
    its ``provenance.json`` (``None``: the run has none, it predates them)."""

    path: Path
    config: TrainConfig
    metrics: dict[str, np.ndarray]
    episodes: dict[str, np.ndarray]
    provenance: dict[str, Any] | None = None

    @property
    def key(self) -> tuple[str, str]:
        """``(env, method)``: the group the run's seeds are aggregated in."""
        return (self.config.env, self.config.method)

    @property
    def name(self) -> str:
        """``env/method/seed<k>``, as a sweep names its runs."""
        return f"{self.config.env}/{self.config.method}/seed{self.config.seed}"

    def logs(self, column: str) -> bool:
        """Whether every one of its episodes has a value in ``episodes.csv``'s ``column``."""
        values = self.episodes.get(column)
        return values is not None and len(values) > 0 and bool(np.isfinite(values).all())

    @property
    def counters(self) -> list[str]:
        """The per-episode counters it logs beyond the standard columns (Billiard's contacts)."""
        return [name for name in self.episodes if name not in EPISODE_COLUMNS and self.logs(name)]

    @property
    def global_step(self) -> int:
        """Agent steps the run has trained, by its last metrics row."""
        steps = self.metrics.get("global_step")
        return int(steps[-1]) if steps is not None and len(steps) else 0


@dataclass(frozen=True)
class Curve:
    """Mean and std over seeds at each step of a common grid; ``count``: seeds at each step."""

    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray


def find_run_dirs(paths: Iterable[Path]) -> list[Path]:
    """Run directories (holding config.json and metrics.csv) at or below each of ``paths``."""
    found: list[Path] = []
    for path in paths:
        if not path.exists():
            raise UserError(f"{path} does not exist")
        candidates = [path, *sorted(p.parent for p in path.rglob("config.json"))]
        for candidate in candidates:
            is_run = (candidate / "config.json").is_file() and (candidate / "metrics.csv").is_file()
            if is_run and candidate not in found:
                found.append(candidate)
    return found


#: The key of a :class:`RunData` provenance that stands for a corrupt ``provenance.json``.
CORRUPT = "corrupt"


def load_run(path: Path) -> RunData:
    """Read one run directory."""
    run = RunDirectory.open(path)
    try:
        provenance = run.provenance()
    except CorruptProvenanceError as exc:
        provenance = {CORRUPT: str(exc)}
    return RunData(
        path=path,
        config=run.config(),
        metrics=_columns(run.metrics_log()),
        episodes=_columns(run.episodes_log()),
        provenance=provenance,
    )


def load_runs(paths: Iterable[Path], finished_only: bool = False) -> list[RunData]:
    """Every run directory at or below ``paths`` (with ``finished_only``, those that trained to
    their last step); raises :class:`UserError` if there is none."""
    paths = list(paths)
    run_dirs = [p for p in find_run_dirs(paths) if is_finished(p) or not finished_only]
    if not run_dirs:
        where = ", ".join(str(p) for p in paths)
        which = "finished run directories" if finished_only else "run directories"
        raise UserError(f"no {which} (config.json + metrics.csv) in {where}")
    return [load_run(path) for path in run_dirs]


def wall_seconds(run: RunData) -> float:
    """The run's training time: each update's batch divided by its steps/s, summed."""
    steps, sps = run.metrics.get("global_step"), run.metrics.get("sps")
    if steps is None or sps is None or not len(steps):
        return math.nan
    batches = np.diff(np.concatenate([[0.0], steps]))
    return float(np.nansum(batches / sps))


def _columns(log: CsvLog) -> dict[str, np.ndarray]:
    rows = log.rows()
    columns = log.columns if rows else []
    return {name: np.array([_number(row.get(name)) for row in rows]) for name in columns}


def _number(cell: str | None) -> float:
    try:
        return float(cell) if cell else math.nan
    except ValueError:
        return math.nan


def group(runs: Iterable[RunData]) -> dict[tuple[str, str], list[RunData]]:
    """Runs by (env, method), in the order they first appear."""
    groups: dict[tuple[str, str], list[RunData]] = {}
    for run in runs:
        groups.setdefault(run.key, []).append(run)
    return groups


def run_series(run: RunData, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """``(global_step, value)`` of one run for curve ``kind``, without NaN values.

    ``return``: ``extrinsic_return_mean`` (the trainer's mean of the last 20 episodes);
    ``intrinsic``: ``intrinsic_reward_mean``; :data:`EPISODE_CURVES` (``agent-object``...,
    ``collisions``): Billiard's contacts of that kind, or all of them, per episode, a moving
    average over :data:`COUNTER_WINDOW` episodes.
    """
    if kind == "return":
        x, y = _column(run.metrics, "global_step"), _column(run.metrics, "extrinsic_return_mean")
    elif kind == "intrinsic":
        x, y = _column(run.metrics, "global_step"), _column(run.metrics, "intrinsic_reward_mean")
    elif kind in EPISODE_CURVES:
        x, y = _column(run.episodes, "global_step"), _column(run.episodes, EPISODE_CURVES[kind])
        keep = ~np.isnan(y)
        x, y = x[keep], _moving_average(y[keep], COUNTER_WINDOW)
    else:
        raise UserError(f"unknown curve kind '{kind}'; use one of {', '.join(CURVE_KINDS)}")
    keep = ~np.isnan(x) & ~np.isnan(y)
    return _last_per_step(x[keep], y[keep])


def _column(columns: dict[str, np.ndarray], name: str) -> np.ndarray:
    first = next(iter(columns.values()), np.zeros(0))
    return columns.get(name, np.full(len(first), math.nan))


def _moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of each value and the up to ``window - 1`` before it."""
    sums = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(0, ends - window)
    return (sums[ends] - sums[starts]) / (ends - starts)


def _last_per_step(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One point per step (several episodes can end at one step): the last one logged."""
    if len(x) == 0:
        return x, y
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    last = np.append(x[1:] != x[:-1], True)
    return x[last], y[last]


def mean_curve(series: Sequence[tuple[np.ndarray, np.ndarray]]) -> Curve:
    """Mean ± sample std over ``series`` of ``(steps, values)``; empty series are left out."""
    series = [(x, y) for x, y in series if len(x)]
    if not series:
        empty = np.zeros(0)
        return Curve(empty, empty, empty, np.zeros(0, dtype=int))
    grid = np.unique(np.concatenate([x for x, _ in series]))
    values = np.full((len(series), len(grid)), math.nan)
    for row, (x, y) in enumerate(series):
        inside = (grid >= x[0]) & (grid <= x[-1])
        values[row, inside] = np.interp(grid[inside], x, y)
    # Every grid step is some series' own step, so no column is all NaN.
    count = (~np.isnan(values)).sum(0)
    mean = np.nanmean(values, axis=0)
    variance = np.nansum((values - mean) ** 2, axis=0) / np.maximum(count - 1, 1)
    std = np.where(count > 1, np.sqrt(variance), math.nan)
    return Curve(grid, mean, std, count)


def curves(runs: Iterable[RunData], kind: str) -> dict[tuple[str, str], Curve]:
    """Curve ``kind`` (see :func:`run_series`) per (env, method), over its seeds."""
    return {
        key: mean_curve([run_series(run, kind) for run in members])
        for key, members in group(runs).items()
    }


def score_columns(runs: Iterable[RunData]) -> dict[str, str]:
    """What each game's runs are scored on, per env: the first of :data:`SCORE_COLUMNS` that
    every run of the game with episodes logs (so that one table compares like with like)."""
    columns: dict[str, str] = {}
    for env, members in _by_env(runs).items():
        scored = [run for run in members if run.episodes]  # with an episode
        columns[env] = next(
            (c for c in SCORE_COLUMNS if scored and all(run.logs(c) for run in scored)),
            "extrinsic_return",
        )
    return columns


def _episode_values(run: RunData, column: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The run's per-episode ``column`` (default: its game's), in the order the episodes
    ended, without blanks, and the agent step at which each ended."""
    values = _column(run.episodes, column or score_columns([run])[run.config.env])
    steps = _column(run.episodes, "global_step")
    kept = ~np.isnan(values)
    return values[kept], steps[kept]


def final_score(run: RunData, metric: str = "mean", column: str | None = None) -> float:
    """The run's end: with ``mean``, the mean over the episodes that ended in the last
    :data:`FINAL_FRACTION` of its agent steps (by steps, not by episode count: envs whose
    episodes end together, as Billiard's, are counted once each), NaN if none did; with ``max``,
    its best episode, NaN if none ended. ``column``: what is scored (default: its game's
    :func:`score_columns`)."""
    if metric not in METRICS:
        raise UserError(f"unknown metric '{metric}'; use one of {', '.join(METRICS)}")
    values, steps = _episode_values(run, column)
    if metric == "max":
        return float(values.max()) if len(values) else math.nan
    last = values[steps > (1 - FINAL_FRACTION) * run.global_step]
    return float(last.mean()) if len(last) else math.nan


def whole_run_score(run: RunData, column: str | None = None) -> float:
    """The mean over all the run's episodes (the area under its learning curve, per episode);
    NaN if no episode finished."""
    values, _ = _episode_values(run, column)
    return float(values.mean()) if len(values) else math.nan


def final_scores(
    runs: Iterable[RunData], metric: str = "mean"
) -> dict[tuple[str, str], list[float]]:
    """:func:`final_score` of each run, per (env, method), in seed order."""
    return _scores(runs, lambda run, column: final_score(run, metric, column))


def whole_run_scores(runs: Iterable[RunData]) -> dict[tuple[str, str], list[float]]:
    """:func:`whole_run_score` of each run, per (env, method), in seed order."""
    return _scores(runs, whole_run_score)


def _scores(
    runs: Iterable[RunData], score: Callable[[RunData, str], float]
) -> dict[tuple[str, str], list[float]]:
    runs = list(runs)
    columns = score_columns(runs)
    return {
        key: [score(run, columns[key[0]]) for run in sorted(members, key=lambda r: r.config.seed)]
        for key, members in group(runs).items()
    }


def _by_env(runs: Iterable[RunData]) -> dict[str, list[RunData]]:
    envs: dict[str, list[RunData]] = {}
    for run in runs:
        envs.setdefault(run.config.env, []).append(run)
    return envs


def run_summary(path: Path) -> str:
    """What a finished (or stopped) run did, in a few lines, and the commands to look further."""
    run = load_run(path)
    steps = run.global_step
    seconds = wall_seconds(run)
    minutes, secs = divmod(round(seconds), 60) if math.isfinite(seconds) else (0, 0)
    rate = steps / seconds if seconds else math.nan
    lines = [f"done: {steps:,} steps in {minutes} min {secs:02d} s ({rate:.0f} steps/s), in {path}"]
    phases = run.metrics.get("phase")
    if phases is not None and len(phases) and np.nanmax(phases) >= 2:
        # A row holds the phase after its update: the rollout that ended phase 1 logs 2.
        collected = int(run.metrics["global_step"][np.argmax(phases >= 2)])
        events = int(run.metrics["n_events"][-1])
        lines.append(
            f"  phase 1 (sound clustering): {collected:,} steps, then {events} event classes"
        )
    returns = run.episodes.get("extrinsic_return")
    if returns is not None and len(returns):
        recent = returns[-20:]
        lines.append(
            f"  extrinsic return: {np.mean(recent):.1f} over the last {len(recent)} of "
            f"{len(returns)} episodes (best {np.max(returns):.1f})"
        )
    # Only the commands that work for this run: the gallery needs phase 2's event examples.
    commands = [f"noisy-agents evaluate {path}"]
    if (path / "events" / "examples.npz").exists():
        commands.append(f"noisy-agents events {path}")
    commands.append(f"tensorboard --logdir {path / 'tb'}")
    lines.append("next: " + "  |  ".join(commands))
    return "\n".join(lines)
