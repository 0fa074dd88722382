"""Scores over seeds and games as Agarwal et al. (NeurIPS 2021, "Deep Reinforcement Learning at the
Edge of the Statistical Precipice") compute them in ``rliable``: percentile-bootstrap confidence
intervals, the interquartile mean (IQM) with stratified-bootstrap intervals, and the probability
of improvement.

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

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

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
#: The method whose mean score is the zero of normalised scores.
RANDOM = "random"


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
    result = scipy.stats.bootstrap(
        samples,
        statistic,
        n_resamples=REPS,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        paired=False,
        axis=-1,
        # `random_state` (not SciPy 1.15's `rng`) keeps SciPy 1.10-1.14 working.
        random_state=np.random.default_rng(SEED),
    )
    interval = result.confidence_interval
    return Estimate(value, float(interval.low), float(interval.high))


def mean_over_seeds(values: Sequence[float] | np.ndarray) -> Estimate:
    """The mean of ``values`` (one score per seed) with its percentile-bootstrap interval."""
    return bootstrap(_mean, [np.asarray(values, dtype=float)])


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


def probability_of_improvement(x: Sequence[np.ndarray], y: Sequence[np.ndarray]) -> Estimate:
    """P(X > Y): the probability that a run of X scores above a run of Y of the same game (ties
    count half), averaged over games (``x[i]``, ``y[i]``: their seeds' scores in game ``i``),
    with a bootstrap interval that resamples each method's seeds in each game independently.
    Identical score sets give 0.5; X above Y in every pair of runs gives 1."""
    if len(x) != len(y):
        raise ValueError(f"x has {len(x)} games and y {len(y)}")
    return bootstrap(_improvement, [*x, *y])


def random_normalised(scores: Mapping[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """One game's ``method -> per-seed scores``, normalised so that :data:`RANDOM`'s mean is 0
    and the best method's mean is 1: ``(score - random mean) / (best mean - random mean)``.

    ``None`` where there is no scale: no ``random`` scores, or no method's mean above random's
    (by more than rounding: a relative 1e-9).
    """
    means = {m: float(np.nanmean(v)) for m, v in scores.items() if np.isfinite(v).any()}
    if RANDOM not in means:
        return None
    zero, one = means[RANDOM], max(means.values())
    if one - zero <= 1e-9 * max(1.0, abs(zero), abs(one)):
        return None
    return {m: (np.asarray(v, dtype=float) - zero) / (one - zero) for m, v in scores.items()}


def _mean(sample: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(sample, axis=axis)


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
