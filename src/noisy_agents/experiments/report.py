"""A markdown report of a sweep: final scores per game and method, the AEP count, curves."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import (
    FINAL_FRACTION,
    METRICS,
    RunData,
    final_scores,
    find_run_dirs,
    group,
    load_runs,
    mean_std,
    score_column,
    wall_seconds,
)
from noisy_agents.experiments.plots import plot_loaded_runs
from noisy_agents.experiments.spec import SWEEP_FILE, saved_info
from noisy_agents.runs import is_finished

#: The paper's method; every other method in a game counts as its baseline there.
OURS = "aep"
BILLIARD_NOTE = " Billiard is scored on collisions per episode (its extrinsic reward is always 0)."
SCORE_NAMES = {"extrinsic_return": "extrinsic return", "collisions": "collisions / episode"}


def write_report(
    sweep_dir: Path, out: Path, metric: str | None = None, finished_only: bool = False
) -> Path:
    """Write a markdown report of the runs under ``sweep_dir`` to ``out``, plots beside it.

    ``metric``: ``mean`` (mean over the last 10% of each run's episodes) or ``max`` (best
    episode); ``None`` takes the sweep's own (``sweep.json``), else ``mean``. A run is scored
    on its episodes' extrinsic return, or collisions per episode where it logs them (Billiard).
    Per game the table gives the mean ± std over seeds per method, the best in bold.

    A directory of sweeps (a ``results/`` record: sub-directories holding a ``sweep.json``, and
    none of its own) gives one section per sweep. ``finished_only`` keeps the runs a sweep
    marked finished, so a report of a record does not change while runs are still training.
    """
    sweeps = [sweep_dir]
    if not saved_info(sweep_dir):
        sweeps = sorted(p.parent for p in sweep_dir.glob(f"*/{SWEEP_FILE}")) or sweeps
    if finished_only and len(sweeps) > 1:
        # A sweep still training its first runs has nothing to report yet.
        sweeps = [s for s in sweeps if any(is_finished(p) for p in find_run_dirs([s]))] or sweeps
    out.parent.mkdir(parents=True, exist_ok=True)
    if sweeps == [sweep_dir]:
        lines = _sweep_section(sweep_dir, out, metric, finished_only, "#", out.stem)
    else:
        lines = [
            f"# Results: {sweep_dir.name}/",
            "",
            f"Generated from the finished runs of the sweeps in `{sweep_dir.name}/` "
            f"({', '.join(s.name for s in sweeps)}) by `noisy-agents report {sweep_dir.name} "
            "--out FILE --finished`; do not edit by hand.",
            "",
        ]
        for sweep in sweeps:
            lines += _sweep_section(
                sweep, out, metric, finished_only, "##", f"{out.stem}-{sweep.name}"
            )
    out.write_text("\n".join(lines))
    return out


def _sweep_section(
    sweep_dir: Path,
    out: Path,
    metric: str | None,
    finished_only: bool,
    heading: str,
    plot_stem: str,
) -> list[str]:
    info = saved_info(sweep_dir)
    metric = metric or info.get("metric") or "mean"
    if metric not in METRICS:
        raise UserError(f"unknown metric '{metric}'; use one of {', '.join(METRICS)}")
    runs = load_runs([sweep_dir], finished_only)
    curves = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-curves.png"), "auto")
    intrinsic = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-intrinsic.png"), "intrinsic")

    scores = {key: mean_std(values) for key, values in final_scores(runs, metric).items()}
    envs = list(dict.fromkeys(env for env, _ in scores))
    how = (
        f"mean over the last {FINAL_FRACTION:.0%} of each run's episodes"
        if metric == "mean"
        else "best episode of each run"
    )
    which = "finished runs" if finished_only else "runs"
    lines = [
        f"{heading} Sweep report: {info.get('name', sweep_dir.name)}",
        "",
        *([info["description"], ""] if info.get("description") else []),
        f"{len(runs)} {which} in `{sweep_dir.name}/`. Final score: {how} (metric `{metric}`), "
        "then mean ± std over seeds; the best mean per game is in bold. Time: training wall "
        "time per run, mean over its seeds."
        + (BILLIARD_NOTE if any(run.has_collisions for run in runs) else ""),
        "",
    ]
    lines += _aep_count(scores, envs)
    groups = group(runs)
    for env in envs:
        methods = [method for e, method in scores if e == env]
        score_name = SCORE_NAMES[score_column(groups[(env, methods[0])][0])]
        lines += _game_table(env, methods, scores, groups, score_name, heading + "#")
    lines += [
        f"{heading}# Learning curves",
        "",
        f"![learning curves: mean ± std over seeds]({curves.name})",
        "",
        f"![intrinsic reward per step: mean ± std over seeds]({intrinsic.name})",
        "",
    ]
    return lines


def _aep_count(
    scores: dict[tuple[str, str], tuple[float, float, int]], envs: list[str]
) -> list[str]:
    """The 'AEP beats every baseline in X of N games' line, over games where both have scores."""
    compared, wins = 0, 0
    for env in envs:
        ours = scores.get((env, OURS), (math.nan, math.nan, 0))[0]
        theirs = [mean for (e, m), (mean, _, _) in scores.items() if e == env and m != OURS]
        theirs = [mean for mean in theirs if math.isfinite(mean)]
        if math.isfinite(ours) and theirs:
            compared += 1
            wins += ours > max(theirs)
    if not compared:
        return []
    return [f"**AEP beats every baseline in {wins} of {compared} games.**", ""]


def _game_table(
    env: str,
    methods: list[str],
    scores: dict[tuple[str, str], tuple[float, float, int]],
    groups: dict[tuple[str, str], list[RunData]],
    score_name: str,
    heading: str,
) -> list[str]:
    means = [scores[(env, m)][0] for m in methods]
    finite = [mean for mean in means if math.isfinite(mean)]
    best = max(finite) if finite else math.nan
    # Small scores (Doom's kills per episode) need more digits to tell methods apart.
    digits = 2 if finite and max(abs(mean) for mean in finite) < 10 else 1
    lines = [
        f"{heading} {env}",
        "",
        f"| method | {score_name} | seeds | steps | time |",
        "|---|---:|---:|---:|---:|",
    ]
    for method in methods:
        mean, std, count = scores[(env, method)]
        cell = f"{mean:.{digits}f} ± {std:.{digits}f}" if count else "no episodes yet"
        if count and mean == best:
            cell = f"**{cell}**"
        members = groups[(env, method)]
        steps = max(run.global_step for run in members)
        minutes = np.nanmean([wall_seconds(run) for run in members]) / 60
        lines.append(
            f"| {method} | {cell} | {count} of {len(members)} | {_steps(steps)} "
            f"| {minutes:.0f} min |"
        )
    return [*lines, ""]


def _steps(steps: int) -> str:
    for size, suffix in ((1_000_000, "M"), (1_000, "K")):
        if steps >= size:
            return f"{steps / size:.3g}{suffix}"
    return str(steps)
