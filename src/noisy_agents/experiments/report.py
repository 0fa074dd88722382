"""A markdown report of a sweep, or of a directory of sweeps (the record): per game, each method's
scores over seeds with Student-t and bootstrap intervals, and AEP against each other method with
its probability of improvement and an exact permutation test, Holm-corrected over the page's
family of comparisons; across games, the IQM and mean of human-normalised scores (fixed published
normalisers), the probabilities of improvement and performance profiles; the runs' provenance;
learning curves and interval plots. The statistics are
:mod:`~noisy_agents.experiments.statistics`'."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from noisy_agents.atomic import replaced_file
from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import (
    CORRUPT,
    COUNTER_WINDOW,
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
from noisy_agents.experiments.claims import claims_section
from noisy_agents.experiments.plots import (
    method_colours,
    plot_counter_curves,
    plot_intervals,
    plot_loaded_runs,
    plot_profiles,
)
from noisy_agents.experiments.sound_sources import SoundSources
from noisy_agents.experiments.spec import SWEEP_FILE, reused_runs, saved_info
from noisy_agents.experiments.statistics import (
    ALPHA,
    CONFIDENCE,
    RANDOM,
    REPS,
    SEED,
    Estimate,
    games_by_label,
    holm,
    human_normalised,
    interquartile_mean,
    mean_over_games,
    mean_over_seeds,
    paper_games,
    permutation_p,
    probability_of_improvement,
    sample_std,
    t_interval,
)
from noisy_agents.experiments.tables import cell, interval, number, p_value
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
    "The primary score, which carries the page's claims, is a run's **end**: the mean over the "
    f"episodes that ended in the last {FINAL_FRACTION:.0%} of its agent steps; the **whole run** "
    "(the mean over all its episodes) is secondary. Per game and method: the mean over seeds "
    f"with its {CONFIDENCE:.0%} Student-t interval [low, high], then (end only) the "
    f"{CONFIDENCE:.0%} percentile-bootstrap interval ({REPS:,} resamples of the seeds, seed "
    f"{SEED}), which at 3-5 seeds covers less than it claims, and the sample std (ddof 1); no "
    f"interval with fewer than 2 seeds. {OURS.upper()} against each other method X: "
    f"P({OURS} > X), the probability that a run of {OURS} scores above a run of X in the same "
    "game (ties count half), with a bootstrap interval; p, the exact two-sided permutation "
    "p-value of the difference of means (its smallest value is 0.1 at 3 seeds a side, 0.008 "
    "at 5); and Holm p, p adjusted by Holm-Bonferroni over the page's whole family (every "
    f"game x arm, for each score). {OURS.upper()} is called above or below X only where Holm "
    f"p < {ALPHA}, and its mean is in bold only where it is above every other method so. "
    "Across games: scores normalised by each game's fixed published random and human scores, "
    "so that no method's score depends on which others are in the table. Time: training wall "
    "time per run, mean over its seeds. What these cannot support: docs/experiments.md, "
    "*Statistics*."
)
#: Runs named in full in a provenance note before the rest are only counted.
LISTED_RUNS = 5
WHOLE = "whole run"

#: One game's scores: score kind (end, whole run) -> method -> one score per seed.
GameScores = dict[str, dict[str, np.ndarray]]
#: The interval plot's panels: title -> (reference line, method -> estimate).
Panels = dict[str, tuple[float, dict[str, Estimate]]]


@dataclass
class SweepScores:
    """One sweep's finished runs and their scores, read before a page is written."""

    path: Path
    info: dict[str, Any]
    metric: str
    runs: list[RunData]
    games: dict[str, GameScores]
    finished_only: bool  #: whether it holds only the runs that trained to their last step

    @property
    def name(self) -> str:
        """The sweep's name, as its ``sweep.json`` says (its directory's, for one without)."""
        return str(self.info.get("name", self.path.name))

    @property
    def end(self) -> str:
        """What a run's end is called in the tables: ``end`` (metric ``mean``) or ``best``."""
        return "end" if self.metric == "mean" else "best"


#: A family's tests: (sweep, game, score kind, X) -> (permutation p, Holm-adjusted p).
Tests = dict[tuple[str, str, str, str], tuple[float, float]]


def write_report(
    sweep_dir: Path, out: Path, metric: str | None = None, finished_only: bool = False
) -> Path:
    """Write a markdown report of the runs under ``sweep_dir`` to ``out``, plots beside it.

    ``metric``: how a run's end is scored, ``mean`` (the mean over the episodes that ended in
    the last 10% of its agent steps) or ``max`` (best episode); ``None`` takes the sweep's own
    (``sweep.json``), else ``mean``. Its whole run is the mean over all its episodes. A run is
    scored on its episodes' extrinsic return, or on Billiard's agent-object contacts
    (collisions for runs made before contacts were counted by kind). Per game the table gives,
    per method, the mean over seeds with Student-t and bootstrap intervals and the sample std,
    then AEP against each other method: the probability of improvement and an exact
    permutation test, Holm-adjusted over the page's family (every sweep's games x arms, per
    score kind); across games, the IQM and mean of human-normalised scores, the mean
    probabilities of improvement and performance profiles.

    A directory of sweeps (a ``results/`` record: sub-directories holding a ``sweep.json``, and
    none of its own) gives one section per sweep. ``finished_only`` keeps the runs a sweep
    marked finished, so a report of a record does not change while runs are still training.
    A sweep's ``reused`` runs (another sweep's, of the same config) count as its own.
    """
    sweeps = [sweep_dir]
    if not saved_info(sweep_dir):
        sweeps = sorted(p.parent for p in sweep_dir.glob(f"*/{SWEEP_FILE}")) or sweeps
    if finished_only and len(sweeps) > 1:
        # A sweep still training its first runs has nothing to report yet.
        sweeps = [
            s for s in sweeps if any(is_finished(p) for p in find_run_dirs([s, *reused_runs(s)]))
        ] or sweeps
    scores = [_read_sweep(path, metric, finished_only) for path in sweeps]
    tests = _family(scores)
    if sweeps == [sweep_dir]:
        lines = _sweep_section(scores[0], tests, out, "#", out.stem, explain=True)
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
            _family_note(tests),
            "",
        ]
        for sweep in scores:
            lines += _sweep_section(sweep, tests, out, "##", f"{out.stem}-{sweep.path.name}")
    with replaced_file(out) as partial:
        partial.write_text("\n".join(lines))
    return out


def _read_sweep(path: Path, metric: str | None, finished_only: bool) -> SweepScores:
    info = saved_info(path)
    metric = metric or info.get("metric") or "mean"
    if metric not in METRICS:
        raise UserError(f"unknown metric '{metric}'; use one of {', '.join(METRICS)}")
    runs = load_runs([path, *reused_runs(path)], finished_only)
    end = "end" if metric == "mean" else "best"
    return SweepScores(path, info, metric, runs, _game_scores(runs, metric, end), finished_only)


def _family(sweeps: list[SweepScores]) -> Tests:
    """AEP against every other method with at least 2 seeds beside AEP's 2, in every game of
    every sweep: the exact permutation p of each comparison, and its Holm-adjusted p over the
    family of its score kind (the end, or the whole run)."""
    keys: list[tuple[str, str, str, str]] = []
    p_values: list[float] = []
    for sweep in sweeps:
        for env, scores in sweep.games.items():
            for kind, methods in scores.items():
                if OURS not in methods:
                    continue
                for method, values in methods.items():
                    p = permutation_p(methods[OURS], values) if method != OURS else np.nan
                    if np.isfinite(p):
                        keys.append((sweep.name, env, kind, method))
                        p_values.append(p)
    tests: Tests = {}
    for kind in dict.fromkeys(key[2] for key in keys):
        members = [i for i, key in enumerate(keys) if key[2] == kind]
        adjusted = holm([p_values[i] for i in members])
        tests.update(
            {keys[i]: (p_values[i], float(a)) for i, a in zip(members, adjusted, strict=True)}
        )
    return tests


def _family_note(tests: Tests) -> str:
    sizes = Counter(kind for _, _, kind, _ in tests)
    if not sizes:
        return f"No comparison of {OURS} with another method has 2 seeds a side: no tests."
    counted = " and ".join(f"{n} for the {kind}" for kind, n in sizes.items())
    return (
        f"The page's family of tests: {counted} ({OURS} against each other arm with at least "
        "2 seeds, in every game of every sweep). Holm's correction over a family this size "
        "multiplies the smallest p by its size: with 5 seeds a side (smallest p 0.008) a "
        f"difference can be called only in a family of at most {int(ALPHA / (2 / 252))}, and "
        "with 3 seeds a side (smallest p 0.1) never."
    )


def _sweep_section(
    sweep: SweepScores,
    tests: Tests,
    out: Path,
    heading: str,
    plot_stem: str,
    explain: bool = False,
) -> list[str]:
    """The report of one sweep; ``explain``: with :data:`STATISTICS_NOTE` and the family."""
    runs, games, end, info = sweep.runs, sweep.games, sweep.end, sweep.info
    curves = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-curves.png"), "auto")
    intrinsic = plot_loaded_runs(runs, out.with_name(f"{plot_stem}-intrinsic.png"), "intrinsic")
    counters = plot_counter_curves(runs, out.with_name(f"{plot_stem}-contacts.png"))
    how = (
        f"the mean over the episodes that ended in the last {FINAL_FRACTION:.0%} of its agent "
        "steps (the primary score)"
        if sweep.metric == "mean"
        else "its best episode (the primary score)"
    )
    which = "finished runs" if sweep.finished_only else "runs"
    reused = len(info.get("reused", {}))
    borrowed = (
        f" ({reused} of them another sweep's of the same config: {_sweeps_of(info)})"
        if reused
        else ""
    )
    lines = [
        f"{heading} Sweep report: {sweep.name}",
        "",
        *([info["description"], ""] if info.get("description") else []),
        f"{len(runs)} {which} in `{sweep.path.name}/`{borrowed}. A run's **{end}**: {how} "
        f"(metric `{sweep.metric}`); its **{WHOLE}**: the mean over all its episodes (the area "
        "under its learning curve). Scores are the episodes' extrinsic return unless a game "
        "says otherwise.",
        "",
        *([STATISTICS_NOTE, "", _family_note(tests), ""] if explain else []),
        _provenance(runs),
        "",
    ]
    lines += _ours_count(sweep, tests)
    lines += claims_section(
        games,
        end,
        lambda env, kind, method: _verdict(sweep, tests, env, kind, method),
        lambda env, kind, method: tests.get((sweep.name, env, kind, method), (np.nan, np.nan)),
        sweep.path,
        out.with_name(f"{plot_stem}-sound-statistics.png"),
        heading + "#",
    )
    lines += _across_games(sweep, heading + "#", out, plot_stem)
    columns = score_columns(runs)
    groups = group(runs)
    for env, scores in games.items():
        lines += _game_section(sweep, env, scores, columns[env], groups, tests, heading + "#")
    lines += [
        f"{heading}# Learning curves",
        "",
        f"![learning curves: mean ± sample std over seeds]({curves.name})",
        "",
        f"![intrinsic reward per step: mean ± sample std over seeds]({intrinsic.name})",
        "",
    ]
    if counters is not None:
        lines += [
            "Contacts per episode of each kind over training (moving average of "
            f"{COUNTER_WINDOW} episodes; mean ± sample std over seeds):",
            "",
            f"![contacts per episode by kind over training]({counters.name})",
            "",
        ]
    return lines


def _sweeps_of(info: dict[str, Any]) -> str:
    """The sweeps a sweep's reused runs come from, as ``cpu-100k``."""
    names = dict.fromkeys(Path(p).parts[1] for p in info.get("reused", {}).values())
    return ", ".join(f"`{name}`" for name in names)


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


def _ours_count(sweep: SweepScores, tests: Tests) -> list[str]:
    """In how many games AEP is above every other method (Holm p < :data:`ALPHA`), per score
    kind, over the games where AEP was tested against another method."""
    compared = [env for env in sweep.games if _tested(sweep, tests, env, sweep.end)]
    if not compared:
        return []
    counts = []
    for kind in (sweep.end, WHOLE):
        wins = [env for env in compared if _above_all(sweep, tests, env, kind)]
        named = f" ({', '.join(wins)})" if wins else ""
        counts.append(f"in {len(wins)} of {len(compared)} games {_kind_phrase(kind)}{named}")
    return [
        f"**{OURS.upper()} is above every other method (Holm-adjusted permutation p < {ALPHA}) "
        f"{counts[0]} and {counts[1]}.**",
        "",
    ]


def _tested(sweep: SweepScores, tests: Tests, env: str, kind: str) -> dict[str, float]:
    """Method -> Holm-adjusted p of AEP against it, in one game, for one score kind."""
    return {
        x: adj
        for (name, e, k, x), (_, adj) in tests.items()
        if (name, e, k) == (sweep.name, env, kind)
    }


def _verdict(sweep: SweepScores, tests: Tests, env: str, kind: str, method: str) -> str:
    """``above``, ``below`` (AEP against ``method``, Holm p < :data:`ALPHA`), ``not
    separated``, or ``not tested`` (fewer than 2 seeds a side)."""
    key = (sweep.name, env, kind, method)
    if key not in tests:
        return "not tested"
    if tests[key][1] >= ALPHA:
        return "not separated"
    scores = sweep.games[env][kind]
    return "above" if np.nanmean(scores[OURS]) > np.nanmean(scores[method]) else "below"


def _kind_phrase(kind: str) -> str:
    return {"end": "at the end", "best": "on the best episode", WHOLE: "over the whole run"}[kind]


def _above_all(sweep: SweepScores, tests: Tests, env: str, kind: str) -> bool:
    """Whether AEP is above every other method of the game with Holm p < :data:`ALPHA`."""
    tested = _tested(sweep, tests, env, kind)
    others = [m for m, v in sweep.games[env][kind].items() if m != OURS and len(_scored(v))]
    return (
        bool(others)
        and all(_verdict(sweep, tests, env, kind, method) == "above" for method in others)
        and set(others) <= set(tested)
    )


def _across_games(sweep: SweepScores, heading: str, out: Path, plot_stem: str) -> list[str]:
    """Over the sweep's games (at least 2): the IQM and mean of human-normalised scores, their
    performance profiles, P(aep > X), the interval plot of these estimates, and then the
    aggregates per sound category of the paper's Table 1."""
    games = sweep.games
    if len(games) < 2:
        return []
    lines = [f"{heading} Across games", ""]
    normalised, note = _human_normalised(games)
    lines += note
    panels: Panels = {}
    by_category: list[str] = []
    if len(normalised) >= 2:
        lines += _aggregate_table(normalised, panels, "")
        profiles = {
            kind: {
                method: [normalised[env][kind][method] for env in normalised]
                for method in _methods_in_all(normalised)
            }
            for kind in next(iter(normalised.values()))
        }
        plot = plot_profiles(
            {f"{kind}, {len(normalised)} games": by_method for kind, by_method in profiles.items()},
            out.with_name(f"{plot_stem}-profiles.png"),
            method_colours(sweep.runs),
            "human-normalised score tau",
        )
        lines += [
            "Performance profiles (rliable's: the fraction of all runs of a method, every "
            "game's seeds pooled, whose human-normalised score is above tau; bands: "
            f"{CONFIDENCE:.0%} stratified-bootstrap intervals, each game's seeds resampled):",
            "",
            f"![performance profiles of human-normalised scores]({plot.name})",
            "",
        ]
        by_category = _category_tables(sweep, normalised, heading)
    lines += _improvement_table(games, panels)
    if panels:
        plot = plot_intervals(
            panels, out.with_name(f"{plot_stem}-intervals.png"), method_colours(sweep.runs)
        )
        lines += [f"![interval estimates: {CONFIDENCE:.0%} bootstrap intervals]({plot.name})", ""]
    return lines + by_category


def _human_normalised(
    games: Mapping[str, GameScores],
) -> tuple[dict[str, GameScores], list[str]]:
    """The games with published random and human scores, each score normalised by them, and a
    note naming the games left out."""
    normalised: dict[str, GameScores] = {}
    for env, scores in games.items():
        by_kind = {
            kind: {m: human_normalised(env, v) for m, v in methods.items()}
            for kind, methods in scores.items()
        }
        if all(v is not None for methods in by_kind.values() for v in methods.values()):
            normalised[env] = by_kind  # type: ignore[assignment]
    left_out = [env for env in games if env not in normalised]
    note = []
    if left_out:
        note = [
            f"Left out of the aggregates: {', '.join(left_out)} (no published random and human "
            "scores to normalise by: not Atari-57 games).",
            "",
        ]
    if len(normalised) < 2:
        note += ["Fewer than 2 games with published scores: no aggregate across games.", ""]
    return normalised, note


def _methods_in_all(games: Mapping[str, GameScores]) -> list[str]:
    """The methods with scores in every game of ``games``, in the first game's order."""
    first = next(iter(games.values()))[WHOLE]
    return [
        m
        for m in first
        if all(len(_scored(scores[WHOLE].get(m, np.zeros(0)))) for scores in games.values())
    ]


def _aggregate_table(
    normalised: Mapping[str, GameScores], panels: Panels | None, label: str
) -> list[str]:
    """The IQM and mean over ``normalised``'s games, per score kind, with stratified-bootstrap
    intervals; the IQMs into ``panels`` (when given) for the interval plot."""
    envs = list(normalised)
    kinds = list(normalised[envs[0]])
    methods = _methods_in_all(normalised)
    lines = [
        f"IQM (the mean of the middle 50% of all runs' scores) and mean over games of "
        f"human-normalised scores{label}, over {len(envs)} games ({', '.join(envs)}): per game, "
        "(score - random) / (human - random) with the game's published random-policy and "
        "human scores (`src/noisy_agents/experiments/data/atari_human_random.csv`), so 0 is a "
        f"random policy and 1 a human tester. {CONFIDENCE:.0%} stratified-bootstrap intervals: "
        f"each game's seeds resampled ({REPS:,} times, seed {SEED}).",
        "",
        "| method | "
        + " | ".join(f"IQM, {kind} [95% CI] | mean, {kind} [95% CI]" for kind in kinds)
        + " |",
        "|---|" + "---:|---:|" * len(kinds),
    ]
    estimates: dict[str, dict[str, Estimate]] = {kind: {} for kind in kinds}
    for method in methods:
        cells = []
        for kind in kinds:
            per_game = [normalised[env][kind][method] for env in envs]
            estimates[kind][method] = interquartile_mean(per_game)
            cells += [cell(estimates[kind][method], 3), cell(mean_over_games(per_game), 3)]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    if panels is not None:
        # The reference line: a random policy's score.
        panels.update(
            {f"IQM of human-normalised scores, {k}": (0.0, v) for k, v in estimates.items()}
        )
    missing = [m for m in next(iter(normalised.values()))[WHOLE] if m not in methods]
    if missing:
        lines += ["", f"Not in the aggregates (no scores in every game): {', '.join(missing)}."]
    return [*lines, ""]


def _category_tables(
    sweep: SweepScores, normalised: Mapping[str, GameScores], heading: str
) -> list[str]:
    """The aggregates and P(aep > X) per sound category of the paper's Table 1, for the
    categories with at least 2 of the sweep's games."""
    table = paper_games()
    labels = {env: table[env][0] for env in sweep.games if env in table}
    categories = {c: envs for c, envs in games_by_label(labels).items() if len(envs) >= 2}
    if not categories:
        return []
    lines = [f"{heading}# By the paper's sound categories (its supplement's Table 1)", ""]
    for category, envs in categories.items():
        lines += [f"**{category}** ({', '.join(envs)})", ""]
        scored = {env: normalised[env] for env in envs if env in normalised}
        if len(scored) >= 2:
            lines += _aggregate_table(scored, None, f" ({category})")
        lines += _improvement_table({env: sweep.games[env] for env in envs})
    return lines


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
        cells = " | ".join(cell(estimates[kind][x], 2) for kind in kinds)
        lines.append(f"| {x} | {cells} |" + ("" if single else f" {len(envs)} |"))
    if panels is not None:
        # The reference line: no difference.
        panels.update(
            {f"P({OURS} > X), mean over games, {k}": (0.5, v) for k, v in estimates.items()}
        )
    return [*lines, ""]


def _game_section(
    sweep: SweepScores,
    env: str,
    scores: GameScores,
    column: str,
    groups: Mapping[tuple[str, str], list[RunData]],
    tests: Tests,
    heading: str,
) -> list[str]:
    """One game's table of scores, AEP against each other method, and (Billiard) its contacts
    by kind."""
    kinds = list(scores)
    means = [
        np.mean(_scored(v)) for kind in kinds for v in scores[kind].values() if len(_scored(v))
    ]
    # Small scores (Doom's kills per episode) need more digits to tell methods apart.
    digits = 2 if means and max(abs(m) for m in means) < 10 else 1
    lines = [f"{heading} {env}", ""]
    if column != "extrinsic_return":
        lines += [_score_note(column), ""]
    primary = kinds[0]
    header = [f"{primary} [95% t-CI]", f"{primary} [95% bootstrap]", f"{primary} std"]
    header += [f"{kind} [95% t-CI] | {kind} std" for kind in kinds[1:]]
    lines += [
        "| method | " + " | ".join(header) + " | seeds | steps | time |",
        "|---|" + "---:|" * (len(header) + len(kinds) - 1) + "---:|---:|---:|",
    ]
    for method, end_scores in scores[primary].items():
        cells = []
        for kind in kinds:
            values = scores[kind][method]
            if len(_scored(values)):
                bold = method == OURS and _above_all(sweep, tests, env, kind)
                cells += [cell(t_interval(values), digits, bold)]
                if kind == primary:
                    cells += [interval(mean_over_seeds(values), digits)]
            else:
                cells += ["no episodes yet"] + (["–"] if kind == primary else [])
            cells += [number(sample_std(values), digits)]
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
    if sweep.metric == "max":
        lines += _best_per_seed(scores[primary], digits)
    if OURS in scores[primary]:
        lines += _comparison_table(sweep, tests, env)
    lines += _counters_table(env, column, groups, sweep.metric, primary)
    lines += _event_sources_tables(env, groups)
    return lines


def _best_per_seed(best: Mapping[str, np.ndarray], digits: int) -> list[str]:
    """Every seed's best episode, and each arm's mean best with AEP's as a multiple of it (the
    paper's measure in its hard-exploration games): at 3 seeds no test can call a game, but a
    gross effect (0 against non-zero on every seed) shows here."""
    seeds = "; ".join(
        f"{method} " + ", ".join(number(value, digits) for value in values)
        for method, values in best.items()
    )
    lines = [f"Each seed's best episode, in seed order: {seeds}."]
    if OURS in best and len(_scored(best[OURS])):
        ours = float(np.mean(_scored(best[OURS])))
        means = [f"{OURS} {number(ours, digits)}"]
        for method, values in best.items():
            if method == OURS or not len(_scored(values)):
                continue
            theirs = float(np.mean(_scored(values)))
            ratio = (
                f"{OURS}/{method} {ours / theirs:.2f}x"
                if theirs > 0
                else f"no ratio: {method}'s is not above 0"
            )
            means.append(f"{method} {number(theirs, digits)} ({ratio})")
        if len(means) > 1:
            lines[0] += f" Mean best: {', '.join(means)}."
    return [*lines, ""]


def _comparison_table(sweep: SweepScores, tests: Tests, env: str) -> list[str]:
    """AEP against each other method of one game: per score kind, P(aep > X) with its
    bootstrap interval, the permutation p, the Holm-adjusted p and the verdict."""
    scores = sweep.games[env]
    kinds = list(scores)
    others = [m for m, v in scores[kinds[0]].items() if m != OURS and len(_scored(v))]
    if not others or not len(_scored(scores[kinds[0]][OURS])):
        return []
    header = " | ".join(f"P({OURS} > X), {k} [95% CI] | p | Holm p | {k}" for k in kinds)
    lines = [f"| X | {header} |", "|---|" + "---:|---:|---:|---|" * len(kinds)]
    for method in others:
        cells = []
        for kind in kinds:
            improvement = probability_of_improvement([scores[kind][OURS]], [scores[kind][method]])
            p, adjusted = tests.get((sweep.name, env, kind, method), (np.nan, np.nan))
            verdict = _verdict(sweep, tests, env, kind, method)
            cells += [cell(improvement, 2), p_value(p), p_value(adjusted), verdict]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return [*lines, ""]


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


def _event_sources_tables(env: str, groups: Mapping[tuple[str, str], list[RunData]]) -> list[str]:
    """What the event classes of the game's AEP runs hear, where the env says what made each
    sound (Billiard's contacts, :class:`SoundSources`): per run, the classes each kind makes most
    of and phase 2's reward earned on each kind, as a share and per step; then every class of
    every run."""
    heard = [
        (run, sources)
        for (game, _), runs in sorted(groups.items())
        if game == env
        for run in sorted(runs, key=lambda r: r.config.seed)
        if (sources := SoundSources.read(run.path / "events" / "summary.json")) is not None
    ]
    if not heard:
        return []
    kinds = heard[0][1].names
    lines = [
        "What the event classes hear: per run, the number of classes of which one kind of contact "
        "makes at least half the phase-1 clips (mixed: none does), the share of phase 2's "
        "intrinsic reward earned on steps with each kind (none: a step without a contact, whose "
        "sound is earlier hits' ringing or silence; a step with two kinds counts in both), and "
        "per step: the mean reward of a phase-2 step with that kind over the mean reward of all "
        "phase-2 steps (above 1x: the kind earns more than the average step):",
        "",
        "| run | classes | "
        + " | ".join(f"{kind}: classes / reward / per step" for kind in kinds)
        + " | mixed |",
        "|---|---:|" + "---:|" * (len(kinds) + 1),
    ]
    for run, sources in heard:
        share, clips = sources.clip_share, sources.clips
        mostly = np.where(share.max(axis=1) >= 0.5, share.argmax(axis=1), len(kinds))[clips > 0]
        unknown = np.full(len(kinds), np.nan)
        reward = unknown if sources.reward_by_source is None else sources.reward_by_source
        per_step = sources.reward_per_step()
        per_step = unknown if per_step is None else per_step
        cells = [
            f"{np.sum(mostly == k)} / {number(reward[k], 2)} / "
            + (f"{per_step[k]:.2f}x" if np.isfinite(per_step[k]) else "–")
            for k in range(len(kinds))
        ]
        lines.append(
            f"| {run.name} | {len(clips)} | "
            + " | ".join(cells)
            + f" | {np.sum(mostly == len(kinds))} |"
        )
    lines += [
        "",
        "Every class: its phase-1 clips, the share of them with each kind, and its share "
        "of phase 2's reward.",
        "",
    ]
    for run, sources in heard:
        lines += [
            f"| {run.name}: class | clips | " + " | ".join(kinds) + " | reward |",
            "|---|---:|" + "---:|" * (len(kinds) + 1),
        ]
        for event, (clips, share) in enumerate(zip(sources.clips, sources.clip_share, strict=True)):
            reward = "–" if sources.reward_share is None else f"{sources.reward_share[event]:.2f}"
            lines.append(
                f"| {event} | {clips:.0f} | "
                + " | ".join(f"{s:.2f}" for s in share)
                + f" | {reward} |"
            )
        lines.append("")
    return lines


def _provenance(runs: Iterable[RunData]) -> str:
    """One line on what trained ``runs``: their commits and CPU models, uncommitted changes,
    inexact resumes, library or precision differences, and the runs that record none."""
    runs = list(runs)
    corrupt = [run.name for run in runs if run.provenance and CORRUPT in run.provenance]
    recorded = [run for run in runs if run.provenance and CORRUPT not in run.provenance]
    missing = [run.name for run in runs if run.provenance is None]
    if not recorded:
        why = [f"{_names(missing)} predate it"] if missing else []
        why += [f"a corrupt `provenance.json` in {_names(corrupt)}"] if corrupt else []
        return (
            f"Provenance: none of the {len(runs)} runs has a readable `provenance.json` "
            f"({'; '.join(why)}): their code versions and resumes are unknown."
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
        # the last bits from the first update on, and a run drifts apart like another seed.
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
    if corrupt:
        parts.append(f"a corrupt `provenance.json` in {_names(corrupt)}")
    # Commas between short parts ("commit abc1234, clean, no inexact resume"), else semicolons.
    joined = ("; " if any("," in part or "(" in part for part in parts) else ", ").join(parts)
    whose = (
        f"all {len(runs)} runs"
        if len(recorded) == len(runs)
        else f"{len(recorded)} of {len(runs)} runs"
    )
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


def _steps(steps: int) -> str:
    for size, suffix in ((1_000_000, "M"), (1_000, "K")):
        if steps >= size:
            return f"{steps / size:.3g}{suffix}"
    return str(steps)
