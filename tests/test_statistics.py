"""The report's statistics on arrays with known answers: bootstrap intervals of the mean, the
interquartile mean with a stratified bootstrap, the probability of improvement, normalisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from noisy_agents.experiments.statistics import (
    Estimate,
    interquartile_mean,
    mean_over_seeds,
    probability_of_improvement,
    random_normalised,
    sample_std,
)


def test_mean_over_seeds_has_a_reproducible_interval_around_the_mean():
    estimate = mean_over_seeds([1.0, 2.0, 3.0, 4.0, 5.0])
    assert estimate.value == 3.0
    assert 1.0 <= estimate.low < 3.0 < estimate.high <= 5.0
    assert mean_over_seeds([1.0, 2.0, 3.0, 4.0, 5.0]) == estimate  # seeded: the same resamples
    assert mean_over_seeds([1.0, math.nan, 3.0]).value == 2.0  # a run with no episode is left out
    # Two seeds: the percentile interval is their range (resampled means a, (a+b)/2, b).
    assert mean_over_seeds([2.0, 6.0]) == Estimate(4.0, 2.0, 6.0)
    one = mean_over_seeds([7.0])
    assert one.value == 7.0 and not one.has_interval
    assert math.isnan(mean_over_seeds([]).value)


def test_sample_std_divides_by_n_minus_one():
    assert sample_std([1.0, 2.0, 3.0, 4.0, 5.0]) == pytest.approx(math.sqrt(2.5))
    assert sample_std([1.0, 3.0, math.nan]) == pytest.approx(math.sqrt(2.0))  # not 1.0
    assert math.isnan(sample_std([4.0]))


def test_interquartile_mean_of_known_scores():
    # 8 runs: the 2 lowest and 2 highest are cut, IQM = mean(3, 4, 5, 6).
    assert interquartile_mean([np.arange(1.0, 9.0)]).value == 4.5
    # Pooled over games, as rliable's aggregate_iqm: the outliers 100 and -50 are cut.
    games = [np.array([0.0, 0.0, 10.0, 100.0]), np.array([-50.0, 10.0, 0.0, 10.0])]
    assert interquartile_mean(games).value == 5.0  # mean(0, 0, 10, 10)
    estimate = interquartile_mean([np.array([0.1, 0.4, 0.5, 0.9]), np.array([0.2, 0.3, 0.8])])
    assert estimate.low <= estimate.value <= estimate.high


def test_the_bootstrap_is_stratified_by_game():
    """Each game's seeds are resampled within the game: a game of zeros and a game of tens
    always pool four of each, so the IQM never moves; resampling the pooled runs would."""
    estimate = interquartile_mean([np.zeros(4), np.full(4, 10.0)])
    assert estimate == Estimate(5.0, 5.0, 5.0)


def test_probability_of_improvement_of_known_sets():
    high, low = np.array([5.0, 6.0, 7.0]), np.array([1.0, 2.0, 3.0])
    assert probability_of_improvement([high], [low]) == Estimate(1.0, 1.0, 1.0)
    assert probability_of_improvement([low], [high]).value == 0.0
    assert probability_of_improvement([low], [low.copy()]).value == 0.5
    # x = (2, 3), y = (1, 2): 2 > 1, 2 = 2 (half), 3 > 1, 3 > 2 -> 3.5 of 4 pairs.
    assert probability_of_improvement([np.array([2.0, 3.0])], [np.array([1.0, 2.0])]).value == 0.875
    # Averaged over games: 1 in the first, 0 in the second.
    mixed = probability_of_improvement([high, low], [low, high])
    assert mixed.value == 0.5 and 0.0 <= mixed.low <= 0.5 <= mixed.high <= 1.0
    with pytest.raises(ValueError, match="games"):
        probability_of_improvement([high], [low, high])


def test_probability_of_improvement_is_the_mann_whitney_statistic():
    """What rliable computes: U / (n m) per game (scipy's Mann-Whitney U counts ties half)."""
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 6, 7).astype(float), rng.integers(0, 6, 5).astype(float)
    u = scipy.stats.mannwhitneyu(x, y, alternative="greater").statistic
    assert probability_of_improvement([x], [y]).value == pytest.approx(u / (7 * 5))


def test_random_normalised_puts_random_at_zero_and_the_best_at_one():
    scores = {"aep": np.array([8.0, 12.0]), "icm": np.array([4.0, 6.0]), "random": np.array([2.0])}
    normalised = random_normalised(scores)
    assert normalised is not None
    assert normalised["random"].mean() == 0.0 and normalised["aep"].mean() == 1.0
    np.testing.assert_allclose(normalised["icm"], [0.25, 0.5])
    assert random_normalised({"aep": np.array([1.0])}) is None  # no random runs
    # No method above random: no scale to normalise by.
    assert random_normalised({"aep": np.array([1.0, 3.0]), "random": np.array([2.0])}) is None


def test_estimates_compare_by_their_intervals():
    assert Estimate(5.0, 4.0, 6.0).above(Estimate(2.0, 1.0, 3.9))
    assert not Estimate(5.0, 4.0, 6.0).above(Estimate(2.0, 1.0, 4.0))  # touching: overlap
    assert not Estimate(5.0, math.nan, math.nan).above(Estimate(0.0, 0.0, 0.0))
