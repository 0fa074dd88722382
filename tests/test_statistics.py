"""The report's statistics on arrays with known answers: bootstrap intervals of the mean, the
interquartile mean with a stratified bootstrap, the probability of improvement, normalisation."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from noisy_agents.experiments.statistics import (
    Estimate,
    holm,
    human_normalised,
    interquartile_mean,
    mean_over_games,
    mean_over_seeds,
    paper_games,
    performance_profile,
    performance_profile_band,
    permutation_p,
    probability_of_improvement,
    published_scores,
    sample_std,
    t_interval,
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


#: rliable 1.2.0's numbers on a fixed array, made in a venv of its own by
#: benchmarks/rliable_reference.py (the versions and the array are in the file).
RLIABLE = json.loads((Path(__file__).parent / "data" / "rliable_reference.json").read_text())


def test_the_aggregates_are_rliables():
    """The same points and profile as rliable to the last digits; intervals within 0.02 (each
    side draws its own resamples: rliable from NumPy's global state, here from SciPy's)."""
    games_x, games_y = list(np.array(RLIABLE["x"]).T), list(np.array(RLIABLE["y"]).T)
    for ours, theirs in (
        (interquartile_mean(games_x), RLIABLE["iqm"]),
        (mean_over_games(games_x), RLIABLE["mean"]),
        (probability_of_improvement(games_x, games_y), RLIABLE["improvement"]),
    ):
        assert ours.value == pytest.approx(theirs[0], abs=1e-12)
        assert (ours.low, ours.high) == pytest.approx(theirs[1:], abs=0.02)
    profile = performance_profile(games_x, np.array(RLIABLE["thresholds"]))
    np.testing.assert_allclose(profile, RLIABLE["profile"], atol=1e-12)


def test_human_normalised_scores_use_the_published_pair_whatever_else_is_in_the_table():
    # Frostbite: random 65.2, human 4334.7 (Mnih et al. 2015).
    np.testing.assert_allclose(human_normalised("Frostbite", np.array([65.2, 4334.7])), [0, 1])
    assert human_normalised("Carnival", np.array([1.0])) is None  # not an Atari-57 game
    assert len(published_scores()) == 57
    assert set(paper_games()) - set(published_scores()) == {"Carnival", "AirRaid"}
    categories = [category for category, _ in paper_games().values()]
    assert Counter(categories) == {"event-driven": 6, "action-driven": 9, "background": 5}
    assert sum(bold for _, bold in paper_games().values()) == 14


# ---------------------------------------------- the tests of a claim, on data with a truth
TRIALS = 2_000


@pytest.mark.parametrize("seeds", [3, 5])
def test_t_intervals_cover_the_true_mean_where_percentile_bootstraps_do_not(seeds):
    """Over 2,000 simulated records of normal scores, the 95% t-interval of the mean covers
    the true mean about 95% of the time; the percentile bootstrap, which knows nothing beyond
    the seeds' range, covers far less (about 85% at 5 seeds, 75% at 3)."""
    rng = np.random.default_rng(seeds)
    samples = rng.normal(10.0, 2.0, size=(TRIALS, seeds))
    t_covered = [t_interval(sample).low <= 10.0 <= t_interval(sample).high for sample in samples]
    assert np.mean(t_covered) >= 0.93
    # The bootstrap on a 300-trial subset (10,000 resamples each): clearly under 95%.
    boot_covered = [
        (e := mean_over_seeds(sample)).low <= 10.0 <= e.high for sample in samples[:300]
    ]
    assert np.mean(boot_covered) <= 0.9


def test_permutation_p_values_are_exact():
    x, y = np.array([5.0, 6.0, 7.0]), np.array([1.0, 2.0, 3.0])
    assert permutation_p(x, y) == pytest.approx(2 / 20)  # the two most extreme of 20 splits
    assert permutation_p(y, x) == pytest.approx(2 / 20)  # two-sided
    assert permutation_p(x, x + 0.0) == 1.0
    five = np.arange(5.0)
    assert permutation_p(five + 10, five) == pytest.approx(2 / 252)
    assert math.isnan(permutation_p([1.0], [2.0, 3.0]))  # fewer than 2 seeds: no test
    # Against SciPy's exact permutation test of the absolute difference of means.
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 1, 4), rng.normal(1, 1, 5)
    reference = scipy.stats.permutation_test(
        (a, b), lambda u, v: abs(np.mean(u) - np.mean(v)), permutation_type="independent",
        n_resamples=np.inf, alternative="greater",
    ).pvalue  # fmt: skip
    assert permutation_p(a, b) == pytest.approx(reference)


def test_holm_keeps_the_familys_error_rate_where_raw_p_values_do_not():
    """Identical arms: 20 games x 3 arms of null p-values per record. Holm calls something
    'above' in at most 5% of 4,000 records; uncorrected p < 0.05, in nearly all of them."""
    rng = np.random.default_rng(1)
    nulls = rng.uniform(size=(4_000, 60))
    assert np.mean([(holm(record) < 0.05).any() for record in nulls]) <= 0.05
    assert np.mean((nulls < 0.05).any(axis=1)) > 0.9
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, math.nan]), [0.03, 0.06, 0.06, math.nan])


def test_identical_arms_at_five_seeds_are_called_apart_in_at_most_five_percent_of_records():
    """The report's own path: permutation p of 5 against 5 seeds, Holm over a record of 20 games
    x 3 arms, on arms of one distribution (200 records)."""
    rng = np.random.default_rng(2)
    called = []
    for _ in range(200):
        scores = rng.lognormal(3.0, 0.5, size=(60, 2, 5))
        called.append((holm([permutation_p(x, y) for x, y in scores]) < 0.05).any())
    assert np.mean(called) <= 0.05


def test_a_one_sigma_gap_at_five_seeds_is_found_as_often_as_the_tests_power_predicts():
    """A real gap of one standard deviation, 5 seeds a side, uncorrected p < 0.05: the exact
    permutation test finds it about as often as the t-test's power (noncentral t) predicts."""
    rng = np.random.default_rng(4)
    found = np.mean(
        [permutation_p(rng.normal(1, 1, 5), rng.normal(0, 1, 5)) < 0.05 for _ in range(TRIALS)]
    )
    df, shift = 8, 1.0 * math.sqrt(5 * 5 / 10)
    critical = scipy.stats.t.ppf(0.975, df)
    power = scipy.stats.nct.sf(critical, df, shift) + scipy.stats.nct.cdf(-critical, df, shift)
    assert abs(found - power) < 0.06, (found, power)


def test_estimates_compare_by_their_intervals():
    assert Estimate(5.0, 4.0, 6.0).above(Estimate(2.0, 1.0, 3.9))
    assert not Estimate(5.0, 4.0, 6.0).above(Estimate(2.0, 1.0, 4.0))  # touching: overlap
    assert not Estimate(5.0, math.nan, math.nan).above(Estimate(0.0, 0.0, 0.0))


def test_profile_bands_resample_within_games_and_hold_the_profile():
    """Stratified: a game of zeros and a game of tens pool four of each in every resample, so
    the band is the profile itself; on spread scores the band holds the profile and widens
    where runs cross tau."""
    taus = np.array([-1.0, 5.0, 11.0])
    low, high = performance_profile_band([np.zeros(4), np.full(4, 10.0)], taus)
    np.testing.assert_array_equal(low, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(high, [1.0, 0.5, 0.0])
    rng = np.random.default_rng(4)
    games = [rng.normal(mu, 1.0, 5) for mu in (0.0, 1.0, 2.0)]
    taus = np.linspace(-3, 5, 33)
    profile = performance_profile(games, taus)
    low, high = performance_profile_band(games, taus)
    assert np.all(low <= profile) and np.all(profile <= high)
    assert np.max(high - low) > 0.2
    assert performance_profile_band([np.zeros(4), np.array([1.0])], taus) is None
