"""A markdown report of a sweep: per game, each method's scores over seeds with bootstrap intervals
and AEP's probability of improvement on each other method; across games, the interquartile mean
of random-normalised scores and the probabilities of improvement; the runs' provenance; learning
curves and an interval plot. The statistics are :mod:`~noisy_agents.experiments.statistics`'."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import (
    FINAL_FRACTION,
    METRICS,
    RunData,
    final_score,
    final_scores,
    find_run_dirs,
    group,
    load_runs,
    score_columns,
    wall_seconds,
    whole_run_score,
    whole_run_scores,
)
from noisy_agents.experiments.plots import method_colours, plot_intervals, plot_loaded_runs
from noisy_agents.experiments.spec import SWEEP_FILE, reused_runs, saved_info
from noisy_agents.experiments.statistics import (
    CONFIDENCE,
    RANDOM,
    REPS,
    SEED,
    Estimate,
    interquartile_mean,
    mean_over_seeds,
    probability_of_improvement,
    random_normalised,
    sample_std,
)
from noisy_agents.runs import is_finished

#: The paper's method; every other method in a game, ``random`` included, is compared with it.
OURS = "aep"
#: Billiard's per-episode counters, as its contacts table heads them.
COUNTER_NAMES = {
    "agent_object_contacts": "agent-object",
    "object_object_contacts": "object-object",
    "agent_cushion_contacts": "agent-cushion",
    "object_cushion_contacts": "object-cushion",
    "felt_contacts": "felt",
    "collisions": "all (collisions)",
}
#: How the tables' numbers are computed, once per report (docs/experiments.md says more).
STATISTICS_NOTE = (
    f"Per game and method: the mean over seeds with a {CONFIDENCE:.0%} percentile-bootstrap "
    f"interval of that mean [low, high] ({REPS:,} resamples of the seeds, seed {SEED}; none with "
    "fewer than 2 seeds, and with 2 it is their range), and the sample std (ddof 1) over seeds. "
    "A mean is in bold where its interval lies above every other method's. "
    f"P({OURS} > X): the probability that a run of {OURS} scores above a run of X in the same "
    "game (ties count half), with a bootstrap interval that resamples both methods' seeds. "
    "Time: training wall time per run, mean over its seeds. How these are computed, and what "
    "they cannot support: docs/experiments.md, *Statistics*."
)
#: Runs named in full in a provenance note before the rest are only counted.
LISTED_RUNS = 5
WHOLE = "whole run"

#: One game's scores: score kind (end, whole run) -> method -> one score per seed.
GameScores = dict[str, dict[str, np.ndarray]]
#: The interval plot's panels: title -> (reference line, method -> estimate).
Panels = dict[str, tuple[float, dict[str, Estimate]]]


def write_report(
    sweep_dir: Path, out: Path, metric: str | None = None, finished_only: bool = False
) -> Path:
    """Write a markdown report of the runs under ``sweep_dir`` to ``out``, plots beside it.

    ``metric``: how a run's end is scored, ``mean`` (mean over the last 10% of its episodes) or
    ``max`` (best episode); ``None`` takes the sweep's own (``sweep.json``), else ``mean``. Its
    whole run is the mean over all its episodes. A run is scored on its episodes' extrinsic
    return, or on Billiard's agent-object contacts (collisions for runs made before contacts
    were counted by kind). Per game the table gives, per method, the mean over seeds with a
    95% bootstrap interval and the sample std, a mean in bold where its interval lies above
    every other method's, then AEP's probability of improvement on each other method; across
    games, the IQM of random-normalised scores and the mean probabilities of improvement.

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
        lines = _sweep_section(sweep_dir, out, metric, finished_only, "#", out.stem, explain=True)
    else:
        lines = [
            f"# Results: {sweep_dir.name}/",
            "",
            f"Generated from the finished runs of the sweeps in `{sweep_dir.name}/` "
            f"({', '.join(s.name for s in sweeps)}) by `noisy-agents report {sweep_dir.name} "
            "--out FILE --finished`; do not edit by hand.",
            "",
            STATISTICS_NOTE,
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
    explain: bool = False,
) -> list[str]:
    """The report of one sweep; ``explain``: with :data:`STATISTICS_NOTE`."""
    info = saved_info(sweep_dir)
    metric = metric or info.get("metric") or "mean"
    if metric not in METRICS:
        raise UserError(f"unknown metric '{metric}'; use one of {', '.join(METRICS)}")
    runs = load_runs([sweep_dir, *reused_runs(sweep_dir)], finished_only)
    curves = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-curves.png"), "auto")
    intrinsic = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-intrinsic.png"), "intrinsic")

    end = "end" if metric == "mean" else "best"
    games = _game_scores(runs, metric, end)
    how = (
        f"the mean over the last {FINAL_FRACTION:.0%} of its episodes"
        if metric == "mean"
        else "its best episode"
    )
    which = "finished runs" if finished_only else "runs"
    lines = [
        f"{heading} Sweep report: {info.get('name', sweep_dir.name)}",
        "",
        *([info["description"], ""] if info.get("description") else []),
        f"{len(runs)} {which} in `{sweep_dir.name}/`. A run's **{end}**: {how} (metric "
        f"`{metric}`); its **{WHOLE}**: the mean over all its episodes (the area under its "
        "learning curve). Scores are the episodes' extrinsic return unless a game says otherwise.",
        "",
        *([STATISTICS_NOTE, ""] if explain else []),
        _provenance(runs),
        "",
    ]
    lines += _ours_count(games, end)
    panels: Panels = {}
    lines += _across_games(games, heading + "#", panels)
    if panels:
        plot = plot_intervals(
            panels, out.with_name(f"{plot_stem}-intervals.png"), method_colours(runs)
        )
        lines += [f"![interval estimates: {CONFIDENCE:.0%} bootstrap intervals]({plot.name})", ""]
    columns = score_columns(runs)
    groups = group(runs)
    for env, scores in games.items():
        lines += _game_section(env, scores, columns[env], groups, metric, heading + "#")
    lines += [
        f"{heading}# Learning curves",
        "",
        f"![learning curves: mean ± sample std over seeds]({curves.name})",
        "",
        f"![intrinsic reward per step: mean ± sample std over seeds]({intrinsic.name})",
        "",
    ]
    return lines


def _game_scores(runs: list[RunData], metric: str, end: str) -> dict[str, GameScores]:
    """Per game, per score kind, per method (``random`` last): its seeds' scores in seed
    order, NaN for a run with no episode yet."""
    kinds = {end: final_scores(runs, metric), WHOLE: whole_run_scores(runs)}
    games: dict[str, GameScores] = {}
    for env, method in sorted(kinds[end], key=lambda key: key[1] == RANDOM):
        scores = games.setdefault(env, {kind: {} for kind in kinds})
        for kind, by_key in kinds.items():
            scores[kind][method] = np.array(by_key[(env, method)])
    return dict(sorted(games.items()))


def _scored(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _ours_count(games: Mapping[str, GameScores], end: str) -> list[str]:
    """How many games AEP's interval lies above every other method's in, per score kind, over
    the games where AEP and another method have scores."""
    compared = [
        env
        for env, scores in games.items()
        if len(_scored(scores[end].get(OURS, np.zeros(0))))
        and any(len(_scored(v)) for m, v in scores[end].items() if m != OURS)
    ]
    if not compared:
        return []
    counts = []
    for kind in (end, WHOLE):
        wins = [env for env in compared if _above_all(games[env][kind], OURS)]
        named = f" ({', '.join(wins)})" if wins else ""
        counts.append(f"in {len(wins)} of {len(compared)} games {_kind_phrase(kind)}{named}")
    return [
        f"**{OURS.upper()}'s {CONFIDENCE:.0%} interval lies above every other method's "
        f"{counts[0]} and {counts[1]}.**",
        "",
    ]


def _kind_phrase(kind: str) -> str:
    return {"end": "at the end", "best": "on the best episode", WHOLE: "over the whole run"}[kind]


def _above_all(scores: Mapping[str, np.ndarray], method: str) -> bool:
    """Whether ``method``'s mean interval lies above that of every other method with scores."""
    others = [mean_over_seeds(v) for m, v in scores.items() if m != method and len(_scored(v))]
    ours = mean_over_seeds(scores[method])
    return bool(others) and all(ours.above(other) for other in others)


def _across_games(games: Mapping[str, GameScores], heading: str, panels: Panels) -> list[str]:
    """The IQM of random-normalised scores and P(aep > X) over games (at least 2), and their
    estimates into ``panels`` for the interval plot."""
    if len(games) < 2:
        return []
    lines = [f"{heading} Across games", ""]
    lines += _iqm_table(games, panels)
    lines += _improvement_table(games, panels)
    return lines


def _iqm_table(games: Mapping[str, GameScores], panels: Panels) -> list[str]:
    if not any(RANDOM in scores[WHOLE] for scores in games.values()):
        return [
            f"No `{RANDOM}` runs: scores are not normalised, and there is no IQM across games.",
            "",
        ]
    kinds = list(next(iter(games.values())))
    normalised = {
        env: {kind: random_normalised(scores[kind]) for kind in kinds}
        for env, scores in games.items()
    }
    kept = [env for env, by_kind in normalised.items() if all(by_kind.values())]
    left_out = [env for env in games if env not in kept]
    lines = []
    if left_out:
        lines += [
            f"Left out of the IQM: {', '.join(left_out)} (no `{RANDOM}` scores, or no method's "
            f"mean above `{RANDOM}`'s: no scale to normalise by).",
            "",
        ]
    if len(kept) < 2:
        return [*lines, "Fewer than 2 games to normalise: no IQM across games.", ""]
    methods = [
        method
        for method in games[kept[0]][WHOLE]
        if all(len(_scored(games[env][WHOLE].get(method, np.zeros(0)))) for env in kept)
    ]
    best = {
        kind: ", ".join(f"{env} {_best_method(games[env][kind])}" for env in kept) for kind in kinds
    }
    lines += [
        f"Interquartile mean (IQM: the mean of the middle 50% of all runs' scores) of "
        f"random-normalised scores over {', '.join(kept)}: per game, 0 is `{RANDOM}`'s mean "
        "score and 1 the best method's mean ("
        + "; ".join(f"{kind}: {names}" for kind, names in best.items())
        + f"). {CONFIDENCE:.0%} stratified-bootstrap intervals: each game's seeds resampled "
        f"({REPS:,} times, seed {SEED}).",
        "",
        "| method | " + " | ".join(f"IQM, {kind} [95% CI]" for kind in kinds) + " |",
        "|---|" + "---:|" * len(kinds),
    ]
    estimates = {
        kind: {
            method: interquartile_mean([normalised[env][kind][method] for env in kept])
            for method in methods
        }
        for kind in kinds
    }
    for method in methods:
        cells = [_cell(estimates[kind][method], 2) for kind in kinds]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    # The reference line: random's IQM.
    panels.update({f"IQM of random-normalised scores, {k}": (0.0, v) for k, v in estimates.items()})
    missing = [m for m in games[kept[0]][WHOLE] if m not in methods]
    if missing:
        lines += ["", f"Not in the IQM (no scores in every game): {', '.join(missing)}."]
    return [*lines, ""]


def _best_method(scores: Mapping[str, np.ndarray]) -> str:
    means = {m: float(np.mean(_scored(v))) for m, v in scores.items() if len(_scored(v))}
    return max(means, key=lambda m: means[m])


def _improvement_table(games: Mapping[str, GameScores], panels: Panels | None = None) -> list[str]:
    """P(aep > X) for every other method X: in the one game of ``games``, or averaged over the
    games (at least 2) in which both have scores, with a games column; estimates of the latter
    go into ``panels`` for the interval plot."""
    single = len(games) == 1
    kinds = list(next(iter(games.values())))
    has = {
        env: {m for m, v in scores[WHOLE].items() if len(_scored(v))}
        for env, scores in games.items()
    }
    baselines = dict.fromkeys(m for scores in games.values() for m in scores[WHOLE] if m != OURS)
    shared = {x: [env for env in games if {OURS, x} <= has[env]] for x in baselines}
    shared = {x: envs for x, envs in shared.items() if len(envs) >= (1 if single else 2)}
    if not shared:
        return []
    lines = [] if single else [
        f"P({OURS} > X), mean over games: the probability that a run of {OURS} scores above a "
        "run of X in the same game, averaged over the games in which both have scores "
        "(stratified bootstrap: each method's seeds in each game resampled).",
        "",
    ]  # fmt: skip
    title = f"P({OURS} > X)" if single else f"P({OURS} > X), mean over games"
    games_column = ("", "") if single else (" games |", "---:|")
    lines += [
        f"| {title} | " + " | ".join(f"{kind} [95% CI]" for kind in kinds) + " |" + games_column[0],
        "|---|" + "---:|" * len(kinds) + games_column[1],
    ]
    estimates: dict[str, dict[str, Estimate]] = {kind: {} for kind in kinds}
    for x, envs in shared.items():
        for kind in kinds:
            estimates[kind][x] = probability_of_improvement(
                [games[env][kind][OURS] for env in envs], [games[env][kind][x] for env in envs]
            )
        cells = " | ".join(_cell(estimates[kind][x], 2) for kind in kinds)
        lines.append(f"| {x} | {cells} |" + ("" if single else f" {len(envs)} |"))
    if panels is not None:
        # The reference line: no difference.
        panels.update(
            {f"P({OURS} > X), mean over games, {k}": (0.5, v) for k, v in estimates.items()}
        )
    return [*lines, ""]


def _game_section(
    env: str,
    scores: GameScores,
    column: str,
    groups: Mapping[tuple[str, str], list[RunData]],
    metric: str,
    heading: str,
) -> list[str]:
    """One game's table of scores, AEP's probabilities of improvement, and (Billiard) its
    contacts by kind."""
    kinds = list(scores)
    means = [
        np.mean(_scored(v)) for kind in kinds for v in scores[kind].values() if len(_scored(v))
    ]
    # Small scores (Doom's kills per episode) need more digits to tell methods apart.
    digits = 2 if means and max(abs(m) for m in means) < 10 else 1
    lines = [f"{heading} {env}", ""]
    if column != "extrinsic_return":
        lines += [_score_note(column), ""]
    lines += [
        "| method | "
        + " | ".join(f"{kind} [95% CI] | {kind} std" for kind in kinds)
        + " | seeds | steps | time |",
        "|---|" + "---:|---:|" * len(kinds) + "---:|---:|---:|",
    ]
    for method, end_scores in scores[kinds[0]].items():
        cells = []
        for kind in kinds:
            values = scores[kind][method]
            if len(_scored(values)):
                bold = _above_all(scores[kind], method)
                cells += [_cell(mean_over_seeds(values), digits, bold)]
            else:
                cells += ["no episodes yet"]
            cells += [_number(sample_std(values), digits)]
        members = groups[(env, method)]
        steps = max(run.global_step for run in members)
        minutes = np.nanmean([wall_seconds(run) for run in members]) / 60
        lines.append(
            f"| {method} | "
            + " | ".join(cells)
            + f" | {len(_scored(end_scores))} of {len(members)} | {_steps(steps)} "
            f"| {minutes:.0f} min |"
        )
    lines.append("")
    if OURS in scores[kinds[0]]:
        lines += _improvement_table({env: scores})
    lines += _counters_table(env, column, groups, metric, kinds[0])
    return lines


def _score_note(column: str) -> str:
    if column == "agent_object_contacts":
        return (
            "Scored on agent-object contacts per episode (the agent hitting an object; the "
            "extrinsic reward is always 0); every kind of contact is in the contacts table."
        )
    return (
        f"Scored on {column} per episode: these runs predate contacts counted by kind, so the "
        "score counts every audible contact (cushions and felt bounces included)."
    )


def _counters_table(
    env: str,
    column: str,
    groups: Mapping[tuple[str, str], list[RunData]],
    metric: str,
    end: str,
) -> list[str]:
    """Each per-episode counter every run of the game logs (Billiard's contacts by kind), beside
    its score ``column``: per method, the mean over seeds of each run's end and whole-run
    scores on that counter."""
    members = {m: runs for (e, m), runs in groups.items() if e == env}
    runs = [run for runs in members.values() for run in runs if run.episodes]
    counters = list(dict.fromkeys(c for r in runs for c in r.counters))
    counters = [c for c in counters if all(r.logs(c) for r in runs)]
    # Known kinds in COUNTER_NAMES' order (agent-object first, the sum last), then the others.
    known = list(COUNTER_NAMES)
    counters.sort(key=lambda c: known.index(c) if c in known else len(known))
    if counters in ([], [column]):
        return []
    lines = [
        f"Contacts per episode by kind, mean over seeds ({end} / {WHOLE}):",
        "",
        "| method | " + " | ".join(COUNTER_NAMES.get(c, c) for c in counters) + " |",
        "|---|" + "---:|" * len(counters),
    ]
    for method in sorted(members, key=lambda m: m == RANDOM):
        cells = []
        for counter in counters:
            ends = [final_score(r, metric, counter) for r in members[method]]
            wholes = [whole_run_score(r, counter) for r in members[method]]
            cells.append(
                f"{np.nanmean(ends):.2f} / {np.nanmean(wholes):.2f}"
                if np.isfinite(ends).any()
                else "no episodes yet"
            )
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _provenance(runs: Iterable[RunData]) -> str:
    """One line on what trained ``runs``: their commits and CPU models, uncommitted changes,
    inexact resumes, library or precision differences, and the runs that record none."""
    runs = list(runs)
    recorded = [run for run in runs if run.provenance is not None]
    missing = [run.name for run in runs if run.provenance is None]
    if not recorded:
        return (
            f"Provenance: none of the {len(runs)} runs has a `provenance.json` (they predate "
            "it): their code versions and resumes are unknown."
        )
    commits: Counter[str] = Counter()
    cpus: Counter[str] = Counter()
    spanning, other_cpu, dirty, inexact = [], [], [], []
    for run in recorded:
        provenance: dict[str, Any] = run.provenance or {}
        resumes = list(provenance.get("resumes") or [])
        # A file first written at a resume (the run predates provenance) has no start.
        segments = ([provenance] if "git_commit" in provenance else []) + resumes
        own = list(dict.fromkeys(_short_commit(s.get("git_commit")) for s in segments))
        commits.update(own)
        if len(own) > 1:
            spanning.append(run.name)
        # Resumes written before they recorded their CPU say nothing about it.
        own_cpus = list(dict.fromkeys(s["cpu"] for s in segments if s.get("cpu")))
        cpus.update(own_cpus)
        if len(own_cpus) > 1:
            other_cpu.append(run.name)
        if any(s.get("git_dirty") for s in segments):
            dirty.append(run.name)
        inexact += [
            f"{run.name} at step {int(r.get('global_step', 0)):,} "
            f"({r.get('reason') or 'fresh episodes'})"
            for r in resumes
            if r.get("exact") is False
        ]
    parts = []
    if len(commits) == 1:
        parts.append(f"commit {next(iter(commits))}")
    else:
        parts.append(
            "more than one commit: "
            + ", ".join(f"{c} ({_runs(n)})" for c, n in sorted(commits.items()))
        )
    if spanning:
        parts.append(f"resumed under another commit: {_names(spanning)}")
    if len(cpus) > 1:
        # oneDNN picks other float32 kernels on other CPUs (AVX-512 or AVX2): results differ in
        # the last bits, and the runs are not bit-reproducible on one machine.
        parts.append(
            "more than one CPU model: "
            + ", ".join(f"{c} ({_runs(n)})" for c, n in sorted(cpus.items()))
        )
    if other_cpu:
        parts.append(f"resumed on another CPU: {_names(other_cpu)}")
    parts.append(f"uncommitted changes in {_names(dirty)}" if dirty else "clean")
    parts.append(
        f"inexact resumes (fresh episodes): {'; '.join(inexact)}" if inexact else
        "no inexact resume"
    )  # fmt: skip
    parts += _differences(recorded)
    if missing:
        parts.append(f"no `provenance.json` (they predate it) in the other {_names(missing)}")
    # Commas between short parts ("commit abc1234, clean, no inexact resume"), else semicolons.
    joined = ("; " if any("," in part or "(" in part for part in parts) else ", ").join(parts)
    whose = f"all {len(runs)} runs" if not missing else f"{len(recorded)} of {len(runs)} runs"
    return f"Provenance: {whose}: {joined}."


def _differences(runs: list[RunData]) -> list[str]:
    """What differs between runs that should not: precision, device, Python, the package and
    its libraries' versions."""
    values: dict[str, Counter[str]] = {}
    for run in runs:
        provenance = run.provenance or {}
        fields = {
            k: provenance.get(k) for k in ("precision", "device", "python", "package_version")
        }
        fields |= dict((provenance.get("packages") or {}).items())
        for name, value in fields.items():
            if value is not None:
                values.setdefault(name, Counter())[str(value)] += 1
    return [
        f"{name} differs ({', '.join(f'{v}: {n}' for v, n in sorted(counts.items()))})"
        for name, counts in values.items()
        if len(counts) > 1
    ]


def _short_commit(commit: str | None) -> str:
    return commit[:7] if commit else "unknown (not a git checkout)"


def _names(names: list[str]) -> str:
    """``2 runs (a, b)``: a count of runs, the first :data:`LISTED_RUNS` named."""
    listed = ", ".join(names[:LISTED_RUNS])
    more = f" and {len(names) - LISTED_RUNS} more" if len(names) > LISTED_RUNS else ""
    return f"{_runs(len(names))} ({listed}{more})"


def _runs(count: int) -> str:
    return f"{count} run{'s' if count != 1 else ''}"


def _cell(estimate: Estimate, digits: int, bold: bool = False) -> str:
    """``value [low, high]`` (the value in bold with ``bold``), or the value alone without an
    interval."""
    value = _number(estimate.value, digits)
    value = f"**{value}**" if bold else value
    if not estimate.has_interval:
        return value
    return f"{value} [{_number(estimate.low, digits)}, {_number(estimate.high, digits)}]"


def _number(value: float, digits: int) -> str:
    return f"{value:.{digits}f}" if np.isfinite(value) else "–"


def _steps(steps: int) -> str:
    for size, suffix in ((1_000_000, "M"), (1_000, "K")):
        if steps >= size:
            return f"{steps / size:.3g}{suffix}"
    return str(steps)
