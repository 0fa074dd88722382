"""The paper's two Atari claims, checked against a sweep of its 20 Figure-3 games.

1. AEP beats the vision-only baselines significantly "in 15 out of 20 games" (Figure 3; its
   supplement's Table 1 sets 14 of them in bold). Per game the section gives AEP against RND
   (the vision-only baseline of the record) and against See, Hear, Explore's audio-visual
   association, with the report's Holm-adjusted permutation tests, and a verdict on the paper's
   mark: *supported*, *contradicted* or *not separated*.
2. AEP helps most where a game's sounds follow events, less where they follow actions, and falls
   short where they are background. The section sets each game's P(aep > rnd) beside the
   statistics that ``noisy-agents sounds`` measures on it (when the sweep directory holds that
   analysis in ``sounds/sounds.csv``): event share, action information and sound fraction, with
   Spearman's rank correlation and a bootstrap interval over games, groups the games by
   Table 1's category and by the measured one, and says which grouping separates AEP's wins
   (a Kruskal-Wallis permutation test of each, Holm-adjusted over the two).

The report (:mod:`~noisy_agents.experiments.report`) adds this section to any sweep holding at
least 2 of the paper's games and an ``aep`` arm.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import scipy.stats
from matplotlib.figure import Figure

from noisy_agents.atomic import replaced_file
from noisy_agents.experiments.statistics import (
    ALPHA,
    CONFIDENCE,
    RANDOM,
    REPS,
    SEED,
    Estimate,
    games_by_label,
    holm,
    paper_games,
    probability_of_improvement,
)
from noisy_agents.experiments.tables import cell, p_value

#: The vision-only baseline of the paper's claim, and the other audio-curiosity method.
BASELINE, AUDIO_VISUAL = "rnd", "audio-visual"
#: What the paper's main text says AEP wins; its Table 1 bolds one game fewer.
PAPER_WINS = 15
#: The measured statistics set beside each game's P(aep > rnd): sounds.csv column -> label.
STATISTICS = {
    "event_share": "event share",
    "action_information": "action information",
    "sound_fraction": "sound fraction",
}
#: The paper's second claim: AEP helps most in the first kind of game, least in the last.
PAPER_ORDER = ("event-driven", "action-driven", "background")
#: Where a sweep keeps ``noisy-agents sounds``'s analysis of its games.
SOUNDS = Path("sounds") / "sounds.csv"

#: One game's scores: score kind -> method -> one score per seed (the report's ``GameScores``).
Scores = Mapping[str, Mapping[str, np.ndarray]]
#: AEP's verdict against a method in a game for a score kind (the report's ``_verdict``).
Verdict = Callable[[str, str, str], str]


def claims_section(
    games: Mapping[str, Scores],
    kind: str,
    verdict: Verdict,
    tested: Callable[[str, str, str], tuple[float, float]],
    sweep_dir: Path,
    plot: Path,
    heading: str,
) -> list[str]:
    """The section's markdown: the per-game table, the count beside the paper's, P(X >
    random) across games, and the sound-statistics analysis; ``kind``: the primary score;
    ``tested(env, kind, method)``: the permutation and Holm-adjusted p of AEP against it."""
    table = paper_games()
    envs = [env for env in table if env in games and "aep" in games[env][kind]]
    if len(envs) < 2:
        return []
    lines = [
        f"{heading} The paper's claims, game by game",
        "",
        f"Per game (the {kind}): AEP against RND and against audio-visual, with P(aep > X), the "
        f"exact permutation p and the verdict under the page's Holm correction (p < {ALPHA}); "
        "Table 1's sound category and whether it sets the game in bold (AEP best); and whether "
        "this record supports the paper's mark: *supported* where AEP is above RND in a bold "
        "game or below it in another, *contradicted* the other way, *not separated* where the "
        f"test cannot tell. {len(envs)} of the paper's 20 games have AEP runs here.",
        "",
        "| game | Table 1 | bold | P(aep > rnd) [95% CI] | p | vs rnd | "
        "P(aep > audio-visual) [95% CI] | p | vs audio-visual | the paper's mark |",
        "|---|---|---|---:|---:|---|---:|---:|---|---|",
    ]
    counts = {BASELINE: [0, 0], AUDIO_VISUAL: [0, 0]}  # games above, games tested
    for env in envs:
        category, bold = table[env]
        cells = []
        for method in (BASELINE, AUDIO_VISUAL):
            scores = games[env][kind]
            if method not in scores:
                cells += ["–", "–", "no runs yet"]
                continue
            improvement = probability_of_improvement([scores["aep"]], [scores[method]])
            said = verdict(env, kind, method)
            cells += [cell(improvement, 2), p_value(tested(env, kind, method)[0]), said]
            counts[method][0] += said == "above"
            counts[method][1] += said != "not tested"
        lines.append(
            f"| {env} | {category} | {'yes' if bold else 'no'} | "
            + " | ".join(cells)
            + f" | {_mark(verdict(env, kind, BASELINE), bold)} |"
        )
    missing = [env for env in table if env not in envs]
    if missing:
        lines += ["", f"No AEP runs yet: {', '.join(missing)}."]
    above, tested_games = counts[BASELINE]
    versus_av = counts[AUDIO_VISUAL]
    lines += [
        "",
        f"**AEP above RND in {above} of {tested_games} games (Holm-adjusted), beside the paper's "
        f"{PAPER_WINS} of 20** (its Table 1 bolds {sum(b for _, b in table.values())}). AEP above "
        f"audio-visual in {versus_av[0]} of {versus_av[1]} games. {_callable(games, envs, kind)}",
        "",
        *_sign_count(games, envs, kind),
    ]
    lines += _against_random(games, envs, kind)
    lines += _sound_statistics(games, envs, kind, sweep_dir, plot, heading)
    return lines


def _callable(games: Mapping[str, Scores], envs: list[str], kind: str) -> str:
    """How many games have the seeds for the per-game test to call AEP against RND at all: an
    exact permutation p of n against m seeds is never below 1 / C(n + m, n) (2 / C(2n, n) at n
    a side, where a split and its mirror are equally far apart)."""
    sizes = [
        (len(games[env][kind]["aep"]), len(games[env][kind][BASELINE]))
        for env in envs
        if BASELINE in games[env][kind]
    ]
    can = sum(
        (2 if n == m else 1) / math.comb(n + m, n) < ALPHA for n, m in sizes if min(n, m) >= 2
    )
    return (
        f"{can} of these {len(sizes)} games have the seeds for a call against RND at all (a "
        f"game's smallest p, 2 / C(2n, n) at n seeds a side, must be below {ALPHA} before "
        "Holm's correction: 4 seeds a side or more)."
    )


def _sign_count(games: Mapping[str, Scores], envs: list[str], kind: str) -> list[str]:
    """Each game one unit, as the paper's count is: in how many games AEP's mean over seeds is
    above RND's, with a two-sided sign test over the games whose means differ."""
    differences = [
        np.mean(games[env][kind]["aep"]) - np.mean(games[env][kind][BASELINE])
        for env in envs
        if BASELINE in games[env][kind]
    ]
    above, unequal = sum(d > 0 for d in differences), sum(d != 0 for d in differences)
    if unequal < 2:
        return []
    p = scipy.stats.binomtest(above, unequal).pvalue
    return [
        f"Each game one unit instead: AEP's mean is above RND's in {above} of "
        f"{len(differences)} games (a two-sided sign test over the {unequal} games whose means "
        f"differ: p = {p_value(p)}).",
        "",
    ]


def _mark(against_baseline: str, bold: bool) -> str:
    if against_baseline in ("not separated", "not tested"):
        return against_baseline
    return "supported" if (against_baseline == "above") == bold else "contradicted"


def _against_random(games: Mapping[str, Scores], envs: list[str], kind: str) -> list[str]:
    """P(X > random), mean over the games in which both have scores, for every learning arm."""
    methods = dict.fromkeys(m for env in envs for m in games[env][kind] if m != RANDOM)
    rows = []
    for method in methods:
        shared = [env for env in envs if {method, RANDOM} <= set(games[env][kind])]
        if len(shared) < 2:
            continue
        estimate = probability_of_improvement(
            [games[env][kind][method] for env in shared],
            [games[env][kind][RANDOM] for env in shared],
        )
        rows.append(f"| {method} | {cell(estimate, 2)} | {len(shared)} |")
    if not rows:
        return []
    return [
        f"P(X > random), mean over games (the {kind}; stratified bootstrap):",
        "",
        "| X | P(X > random) [95% CI] | games |",
        "|---|---:|---:|",
        *rows,
        "",
    ]


def read_sound_statistics(sweep_dir: Path) -> dict[str, dict[str, str]]:
    """Env -> its row of ``<sweep_dir>/sounds/sounds.csv`` (``noisy-agents sounds``'s table),
    empty if the sweep has no such analysis."""
    path = sweep_dir / SOUNDS
    if not path.is_file():
        return {}
    with open(path, newline="") as table:
        return {row["env"]: row for row in csv.DictReader(table)}


def _sound_statistics(
    games: Mapping[str, Scores],
    envs: list[str],
    kind: str,
    sweep_dir: Path,
    plot: Path,
    heading: str,
) -> list[str]:
    """Per game, P(aep > rnd) against each measured statistic (a plot, Spearman's rho with a
    bootstrap interval over games), and P(aep > rnd) per Table-1 and per measured category."""
    measured = read_sound_statistics(sweep_dir)
    envs = [env for env in envs if BASELINE in games[env][kind]]
    lines = [f"{heading}# Does the kind of sound predict the win?", ""]
    if not measured:
        return [
            *lines,
            f"No sound analysis in `{sweep_dir.name}/{SOUNDS}` (make it with `noisy-agents "
            f"sounds GAME... --out {sweep_dir.name}/sounds`): the measured statistics are left "
            "out.",
            "",
        ]
    envs = [env for env in envs if env in measured]
    if len(envs) < 3:
        return [*lines, "Fewer than 3 games with both AEP, RND and a sound analysis.", ""]
    wins = {
        env: probability_of_improvement(
            [games[env][kind]["aep"]], [games[env][kind][BASELINE]]
        ).value
        for env in envs
    }
    lines += [
        f"P(aep > rnd) per game (the {kind}) against what `noisy-agents sounds` measures in "
        f"it ({measured[envs[0]]['policy']} policy, {measured[envs[0]]['steps']} steps a game): "
        f"Spearman's rank correlation over the {len(envs)} games, with a {CONFIDENCE:.0%} "
        f"bootstrap interval that resamples the games ({REPS:,} times, seed {SEED}).",
        "",
        "| statistic | Spearman's rho [95% CI] |",
        "|---|---:|",
    ]
    values = {
        column: np.array([float(measured[env][column]) for env in envs]) for column in STATISTICS
    }
    y = np.array([wins[env] for env in envs])
    for column, label in STATISTICS.items():
        lines.append(f"| {label} | {cell(_spearman(values[column], y), 2)} |")
    _plot_statistics(values, y, envs, plot)
    lines += ["", f"![P(aep > rnd) against the measured sound statistics]({plot.name})", ""]
    lines += [
        "P(aep > rnd) per category, mean over its games (stratified bootstrap), by Table 1's "
        "category and by the one `noisy-agents sounds` measures:",
        "",
        "| category | Table 1: P(aep > rnd) [95% CI] | games | measured: P(aep > rnd) [95% CI] "
        "| games |",
        "|---|---:|---:|---:|---:|",
    ]
    labellings = {
        "Table 1's": {env: paper_games()[env][0] for env in envs},
        "the measured": {env: measured[env]["category"] for env in envs},
    }
    grouped = [_by_category(games, kind, labels) for labels in labellings.values()]
    for category in dict.fromkeys(label for by in grouped for label in by):
        cells = []
        for by in grouped:
            estimate, count = by.get(category, (None, 0))
            cells += [cell(estimate, 2) if estimate else "–", str(count)]
        lines.append(f"| {category} | " + " | ".join(cells) + " |")
    return [*lines, "", *_separation_lines(wins, labellings)]


def _separation_lines(
    wins: Mapping[str, float], labellings: Mapping[str, Mapping[str, str]]
) -> list[str]:
    """Whether each labelling of the games into sound categories separates their P(aep > rnd):
    a Kruskal-Wallis test with a permutation p (the labels shuffled over the games) and Holm's
    correction over the labellings, then one plain sentence on which separates AEP's wins."""
    tests = {name: _kruskal_wallis(wins, labels) for name, labels in labellings.items()}
    tests = {name: test for name, test in tests.items() if test is not None}
    if not tests:
        return ["No labelling puts the games in 2 categories with unequal P(aep > rnd).", ""]
    adjusted = dict(zip(tests, holm([p for _, _, p in tests.values()]), strict=True))
    lines = [
        "Does a labelling separate AEP's wins? The Kruskal-Wallis H of the games' P(aep > rnd) "
        "across its categories, its effect size epsilon^2 = H / (games - 1), and H's "
        f"permutation p (the games' labels shuffled, {REPS:,} times, seed {SEED}), "
        "Holm-adjusted over the labellings:",
        "",
        "| categories | H | epsilon^2 | p | adjusted p |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, (statistic, effect, p) in tests.items():
        lines.append(
            f"| {name} | {statistic:.2f} | {effect:.2f} | {p_value(p)} | "
            f"{p_value(adjusted[name])} |"
        )
    lines.append("")
    lines += [_order_line(name, wins, labellings[name]) for name in tests]
    separating = [name for name in tests if adjusted[name] < ALPHA]
    if not separating:
        subject = (
            f"Neither {' nor '.join(tests)} categories separate"
            if len(tests) > 1
            else f"{next(iter(tests)).capitalize()} categories do not separate"
        )
        verdict = f"**{subject} AEP's wins over RND** (adjusted p >= {ALPHA})."
    elif len(separating) == 1:
        verdict = f"**Only {separating[0]} categories separate AEP's wins over RND.**"
    else:
        stronger = max(separating, key=lambda name: tests[name][1])
        verdict = f"**Both separate AEP's wins over RND; {stronger} categories more strongly.**"
    return [*lines, "", verdict, ""]


def _order_line(name: str, wins: Mapping[str, float], labels: Mapping[str, str]) -> str:
    """The labelling's categories by their mean P(aep > rnd), AEP's best first, set beside the
    paper's order (a test that separates the categories does not say in which order)."""
    means = sorted(
        (
            (np.mean([wins[env] for env in members]), label)
            for label, members in games_by_label(labels).items()
        ),
        reverse=True,
    )
    order = [label for _, label in means if label in PAPER_ORDER]
    matches = order == [label for label in PAPER_ORDER if label in order]
    return (
        f"- {name.capitalize()} categories, AEP's best first: "
        + ", ".join(f"{label} {mean:.2f}" for mean, label in means)
        + f": {'the' if matches else 'not the'} paper's order ({', '.join(PAPER_ORDER)})."
    )


def _kruskal_wallis(
    wins: Mapping[str, float], labels: Mapping[str, str]
) -> tuple[float, float, float] | None:
    """H, epsilon^2 and H's permutation p for the games' ``wins`` grouped by ``labels``; None
    with fewer than 2 groups or all wins equal (H is undefined). The permutations shuffle the
    labels against the wins (scipy's pairings), so a category may hold a single game."""
    envs = list(labels)
    values = np.array([wins[env] for env in envs])
    codes = np.unique([labels[env] for env in envs], return_inverse=True)[1]
    if codes.max() < 1 or values.min() == values.max():
        return None

    def statistic(wins_: np.ndarray, codes_: np.ndarray) -> float:
        return scipy.stats.kruskal(*(wins_[codes_ == c] for c in np.unique(codes_))).statistic

    test = scipy.stats.permutation_test(
        (values, codes),
        statistic,
        permutation_type="pairings",
        n_resamples=REPS,
        alternative="greater",
        rng=SEED,
    )
    return float(test.statistic), float(test.statistic) / (len(values) - 1), float(test.pvalue)


def _by_category(
    games: Mapping[str, Scores], kind: str, labels: Mapping[str, str]
) -> dict[str, tuple[Estimate, int]]:
    """Category -> (P(aep > rnd) over its games, how many games) for ``labels``' games."""
    return {
        name: (
            probability_of_improvement(
                [games[env][kind]["aep"] for env in members],
                [games[env][kind][BASELINE] for env in members],
            ),
            len(members),
        )
        for name, members in games_by_label(labels).items()
    }


def _spearman(x: np.ndarray, y: np.ndarray) -> Estimate:
    """Spearman's rho of paired values with a percentile-bootstrap interval over the pairs
    (all resamples at once: the Pearson correlation of each resample's ranks)."""
    value = float(scipy.stats.spearmanr(x, y).statistic)
    rng = np.random.default_rng(SEED)
    index = rng.integers(0, len(x), (REPS, len(x)))
    ranks = [scipy.stats.rankdata(v[index], axis=1) for v in (x, y)]
    centred = [r - r.mean(axis=1, keepdims=True) for r in ranks]
    spread = np.sqrt((centred[0] ** 2).sum(1) * (centred[1] ** 2).sum(1))
    with np.errstate(invalid="ignore", divide="ignore"):
        resampled = (centred[0] * centred[1]).sum(1) / spread
    resampled = resampled[np.isfinite(resampled)]  # a resample with one rank has no rho
    low, high = np.quantile(resampled, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2])
    return Estimate(value, float(low), float(high))


def _plot_statistics(
    values: Mapping[str, np.ndarray], wins: np.ndarray, envs: list[str], path: Path
) -> Path:
    figure = Figure(figsize=(4.2 * len(values), 3.6), layout="constrained")
    axes = figure.subplots(1, len(values), squeeze=False)[0]
    for ax, (column, x) in zip(axes, values.items(), strict=True):
        ax.scatter(x, wins, color="tab:blue")
        for env, xi, yi in zip(envs, x, wins, strict=True):
            ax.annotate(env, (xi, yi), fontsize=6, xytext=(2, 2), textcoords="offset points")
        ax.axhline(0.5, color="grey", linestyle="--", linewidth=1)
        ax.set_xlabel(STATISTICS[column])
        ax.set_ylabel("P(aep > rnd)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    with replaced_file(path) as partial:
        figure.savefig(partial, dpi=120)
    return path
