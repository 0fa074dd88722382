"""Scores over seeds and games: per game, Student-t intervals of the mean, exact permutation tests
and Holm's correction over a family of comparisons; across games, as Agarwal et al. (NeurIPS
2021, "Deep Reinforcement Learning at the Edge of the Statistical Precipice") compute them in
``rliable``, the interquartile mean (IQM) with stratified-bootstrap intervals, the probability of
improvement and performance profiles, on scores normalised by fixed published random and human
scores (:func:`human_normalised`).

Why t-intervals per game: a percentile bootstrap of a mean over 3-5 seeds knows nothing beyond
the seeds' own range and covers less than it claims (about 85% for a nominal 95% at 5 normal
seeds, ``tests/test_statistics.py``); Student's t covers 95% for normal scores at any number of
seeds. Why an exact permutation test: it assumes nothing about the scores' distribution, and
its p-values are exact at 3 seeds (the smallest two-sided p is then 2/20 = 0.1, so 3 seeds
cannot separate two methods in one game at 5%) and 5 seeds (2/252 = 0.008).

Every interval comes from :func:`bootstrap`: SciPy's ``scipy.stats.bootstrap`` with each sample
(one method's seeds in one game) resampled independently, which is rliable's stratified
bootstrap (``StratifiedBootstrap`` / ``StratifiedIndependentBootstrap``: runs resampled within
each game), percentile intervals, :data:`REPS` resamples from a generator seeded with
:data:`SEED` afresh for every estimate, so a report is the same byte for byte on every run and
an estimate does not change when another is added.

Why not ``rliable`` itself: ``pip install rliable`` (1.2.0, which pins ``arch<8``) installs
here, but importing it fails with the pandas the resolver picks (3.1.2):
``TypeError: deprecate_kwarg() missing 1 required positional argument: 'new_arg_name'``
(``arch`` 7.2.0's ``univariate/base.py`` against pandas 3). It works with ``pandas<3``, which
would be a pin on a package this project does not otherwise use (with seaborn, statsmodels and
arch beside it), and rliable 1.2.0 draws its resamples from NumPy's global random state
(``np.random.choice`` in ``update_indices``, whatever ``random_state`` it is given), so a fixed
seed would mean seeding global state. The estimators here are rliable's: ``aggregate_iqm`` is
``scipy.stats.trim_mean(scores, 0.25)`` over all runs of all games, ``probability_of_improvement``
the Mann-Whitney U statistic over ``n x m`` per game, averaged over games.
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import scipy.stats

#: Bootstrap resamples per interval.
REPS = 10_000
#: The seed of every bootstrap: reports are reproducible byte for byte.
SEED = 0
#: Coverage of every interval.
CONFIDENCE = 0.95
#: The fraction of the pooled scores cut from each end for the interquartile mean.
IQM_CUT = 0.25
#: The method of the random-policy reference row.
RANDOM = "random"
#: Where the published Atari scores and the paper's game table lie.
DATA = Path(__file__).parent / "data"
#: A family's adjusted p below which a comparison is called a difference.
ALPHA = 0.05


@dataclass(frozen=True)
class Estimate:
    """A point estimate and its :data:`CONFIDENCE` bootstrap interval (NaN bounds: none, as
    for a sample of one seed)."""

    value: float
    low: float
    high: float

    @property
    def has_interval(self) -> bool:
        """Whether the interval was computed (every sample had at least two values)."""
        return bool(np.isfinite(self.low) and np.isfinite(self.high))

    def above(self, other: Estimate) -> bool:
        """Whether this interval lies entirely above ``other``'s (false without intervals)."""
        return self.has_interval and other.has_interval and self.low > other.high


def bootstrap(
    statistic: Callable[..., np.ndarray | float], samples: Sequence[np.ndarray]
) -> Estimate:
    """``statistic(*samples, axis=-1)`` with a percentile-bootstrap interval, each sample
    resampled independently (a stratified bootstrap: one stratum per sample).

    ``statistic`` must be vectorised: it gets arrays whose last axis holds a (resampled) sample
    and reduces that axis. NaN values are dropped first; with fewer than two values in some
    sample there is no interval (NaN bounds).
    """
    samples = [np.asarray(s, dtype=float)[np.isfinite(s)] for s in samples]
    if not samples or any(len(s) == 0 for s in samples):
        return Estimate(np.nan, np.nan, np.nan)
    value = float(statistic(*samples, axis=-1))
    if any(len(s) < 2 for s in samples):
        return Estimate(value, np.nan, np.nan)
    low, high = _percentile_interval(statistic, samples)
    return Estimate(value, float(low), float(high))


def _percentile_interval(
    statistic: Callable[..., np.ndarray | float],
    samples: Sequence[np.ndarray],
    batch: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The :data:`CONFIDENCE` percentile-bootstrap interval of ``statistic`` (a scalar or a
    vector of values), each sample resampled independently; ``batch``: resamples computed at
    once, to bound memory."""
    result = scipy.stats.bootstrap(
        samples,
        statistic,
        n_resamples=REPS,
        batch=batch,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        paired=False,
        axis=-1,
        # `random_state` (not SciPy 1.15's `rng`) keeps SciPy 1.10-1.14 working.
        random_state=np.random.default_rng(SEED),
    )
    return result.confidence_interval.low, result.confidence_interval.high


def mean_over_seeds(values: Sequence[float] | np.ndarray) -> Estimate:
    """The mean of ``values`` (one score per seed) with its percentile-bootstrap interval."""
    return bootstrap(_mean, [np.asarray(values, dtype=float)])


def t_interval(values: Sequence[float] | np.ndarray) -> Estimate:
    """The mean of the finite ``values`` (one score per seed) with its Student-t
    :data:`CONFIDENCE` interval, ``mean ± t(n-1) s / sqrt(n)``; no interval below 2 seeds."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    if not len(finite):
        return Estimate(np.nan, np.nan, np.nan)
    mean = float(finite.mean())
    if len(finite) < 2:
        return Estimate(mean, np.nan, np.nan)
    half = scipy.stats.t.ppf(0.5 + CONFIDENCE / 2, len(finite) - 1) * scipy.stats.sem(finite)
    return Estimate(mean, mean - float(half), mean + float(half))


def permutation_p(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """The exact two-sided permutation p-value of the difference of means of ``x`` and ``y``
    (the finite values; NaN with fewer than 2 in either): the share of all ways to split the
    pooled scores into groups of their sizes whose difference is at least as large in size."""
    x, y = (np.asarray(v, dtype=float) for v in (x, y))
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if len(x) < 2 or len(y) < 2:
        return float("nan")
    pooled = np.concatenate([x, y])
    splits = np.array(list(itertools.combinations(range(len(pooled)), len(x))))
    chosen = np.zeros((len(splits), len(pooled)), dtype=bool)
    chosen[np.arange(len(splits))[:, None], splits] = True
    sums = chosen @ pooled
    differences = sums / len(x) - (pooled.sum() - sums) / len(y)
    observed = abs(x.mean() - y.mean())
    # A relative tolerance: equal differences computed in another order count as equal.
    return float(np.mean(np.abs(differences) >= observed * (1 - 1e-12) - 1e-12))


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values of a family (NaN entries are not in it): the k-th
    smallest of m is multiplied by m - k + 1, made non-decreasing, capped at 1. A comparison is
    significant at level a where its adjusted p < a; the family's error rate is then <= a."""
    p = np.asarray(p_values, dtype=float)
    adjusted = np.full(len(p), np.nan)
    tested = np.flatnonzero(np.isfinite(p))
    order = tested[np.argsort(p[tested], kind="stable")]
    factors = len(order) - np.arange(len(order))
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(p[order] * factors))
    return adjusted


@cache
def published_scores() -> dict[str, tuple[float, float]]:
    """Game -> (random, human) published scores of the Atari-57 games
    (``data/atari_human_random.csv``, its sources in its header)."""
    with open(DATA / "atari_human_random.csv") as table:
        rows = csv.DictReader(line for line in table if not line.startswith("#"))
        return {row["game"]: (float(row["random"]), float(row["human"])) for row in rows}


@cache
def paper_games() -> dict[str, tuple[str, bool]]:
    """The paper's 20 Figure-3 games -> (sound category, bold in Table 1)
    (``data/paper_table1.csv``)."""
    with open(DATA / "paper_table1.csv") as table:
        rows = csv.DictReader(line for line in table if not line.startswith("#"))
        return {row["game"]: (row["category"], row["bold"] == "1") for row in rows}


def games_by_label(labels: Mapping[str, str]) -> dict[str, list[str]]:
    """Label -> its games, in the order of ``labels`` (a game -> its sound category)."""
    groups: dict[str, list[str]] = {}
    for env, label in labels.items():
        groups.setdefault(label, []).append(env)
    return groups


def human_normalised(game: str, scores: np.ndarray) -> np.ndarray | None:
    """``(scores - random) / (human - random)`` with the game's published scores (0: a random
    policy, 1: a human tester), whatever the other methods scored; ``None`` for a game without
    published scores (not an Atari-57 game)."""
    if game not in published_scores():
        return None
    random, human = published_scores()[game]
    return (np.asarray(scores, dtype=float) - random) / (human - random)


def performance_profile(scores: Sequence[np.ndarray], thresholds: np.ndarray) -> np.ndarray:
    """rliable's performance profile: for each threshold tau, the fraction of all runs (every
    game's seeds pooled) whose normalised score is above tau."""
    pooled = np.concatenate([np.asarray(s, dtype=float) for s in scores])
    pooled = pooled[np.isfinite(pooled)]
    return (pooled[None, :] > np.asarray(thresholds)[:, None]).mean(axis=1)


def performance_profile_band(
    scores: Sequence[np.ndarray], thresholds: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """The :data:`CONFIDENCE` band of :func:`performance_profile` at each threshold (rliable's
    profile bands): a stratified bootstrap, each game's runs resampled within the game;
    ``None`` where some game has fewer than two finite scores."""
    games = [np.asarray(s, dtype=float) for s in scores]
    games = [game[np.isfinite(game)] for game in games]
    if not games or any(len(game) < 2 for game in games):
        return None
    taus = np.asarray(thresholds, dtype=float)

    def profile(*resampled: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = np.moveaxis(np.concatenate(resampled, axis=axis), axis, -1)
        # SciPy takes a vector statistic's values along the first axis, the resamples after.
        return np.moveaxis((pooled[..., None, :] > taus[:, None]).mean(axis=-1), -1, 0)

    # A batch of resamples x thresholds x runs booleans: 500 keeps it to tens of megabytes.
    return _percentile_interval(profile, games, batch=500)


def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """The sample standard deviation (ddof 1) of the finite ``values``; NaN for fewer than 2."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    return float(finite.std(ddof=1)) if len(finite) >= 2 else float("nan")


def interquartile_mean(games: Sequence[np.ndarray]) -> Estimate:
    """The IQM of one method's scores, ``games[i]`` its seeds' scores in game ``i``: the mean of
    the middle 50% of all the scores pooled (``trim_mean`` cutting :data:`IQM_CUT` of them from
    each end, as rliable's ``aggregate_iqm``), with a stratified-bootstrap interval that
    resamples the seeds of each game."""
    return bootstrap(_iqm, list(games))


def mean_over_games(games: Sequence[np.ndarray]) -> Estimate:
    """The mean over games of each game's mean score (rliable's ``aggregate_mean``), with a
    stratified-bootstrap interval that resamples the seeds of each game."""
    return bootstrap(_mean_of_means, list(games))


def probability_of_improvement(x: Sequence[np.ndarray], y: Sequence[np.ndarray]) -> Estimate:
    """P(X > Y): the probability that a run of X scores above a run of Y of the same game (ties
    count half), averaged over games (``x[i]``, ``y[i]``: their seeds' scores in game ``i``),
    with a bootstrap interval that resamples each method's seeds in each game independently.
    Identical score sets give 0.5; X above Y in every pair of runs gives 1."""
    if len(x) != len(y):
        raise ValueError(f"x has {len(x)} games and y {len(y)}")
    return bootstrap(_improvement, [*x, *y])


def _mean(sample: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(sample, axis=axis)


def _mean_of_means(*games: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean([np.mean(game, axis=axis) for game in games], axis=0)


def _iqm(*games: np.ndarray, axis: int = -1) -> np.ndarray:
    return scipy.stats.trim_mean(np.concatenate(games, axis=axis), IQM_CUT, axis=axis)


def _improvement(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    """The mean over games of P(x > y) + P(x = y) / 2; ``samples``: the x of every game, then
    the y of every game, each along ``axis``."""
    half = len(samples) // 2
    per_game = []
    for x, y in zip(samples[:half], samples[half:], strict=True):
        x, y = np.moveaxis(x, axis, -1)[..., :, None], np.moveaxis(y, axis, -1)[..., None, :]
        per_game.append(((x > y) + 0.5 * (x == y)).mean(axis=(-2, -1)))
    return np.mean(per_game, axis=0)
