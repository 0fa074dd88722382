"""rliable's own numbers on a fixed array, kept for ``tests/test_statistics.py`` to check ours
against.

rliable cannot be imported beside this project's dependencies (arch against pandas 3; see
``noisy_agents.experiments.statistics``), so its numbers are computed in a venv of its own and
written, with the array, to ``tests/data/rliable_reference.json``:

    python3 -m venv /tmp/rliable-venv
    /tmp/rliable-venv/bin/pip install "rliable==1.2.0" "pandas<3"
    /tmp/rliable-venv/bin/python benchmarks/rliable_reference.py

The file holds X and Y (``(runs, games)`` scores with a heavy upper tail, from a fixed seed),
and rliable's IQM and mean of X and probability of improvement of X over Y, each with its 95%
stratified-bootstrap interval (50,000 resamples), and X's performance profile.
"""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "rliable_reference.json"
#: Runs per game, games: rliable's ``(runs, games)`` layout.
RUNS, GAMES = 5, 3
RESAMPLES = 50_000
THRESHOLDS = [0.0, 0.25, 0.5, 1.0, 2.0]


def main() -> None:
    from rliable import library, metrics

    rng = np.random.default_rng(2021)
    x = rng.gamma(2.0, 0.5, size=(RUNS, GAMES))
    y = rng.gamma(2.0, 0.35, size=(RUNS, GAMES))
    np.random.seed(0)  # rliable 1.2.0 resamples from NumPy's global state

    def aggregates(scores: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(scores), metrics.aggregate_mean(scores)])

    points, intervals = library.get_interval_estimates(
        {"x": x}, aggregates, reps=RESAMPLES, confidence_interval_size=0.95
    )
    improvement, improvement_interval = library.get_interval_estimates(
        {"x,y": (x, y)}, metrics.probability_of_improvement, reps=RESAMPLES
    )
    profile, _ = library.create_performance_profile({"x": x}, np.array(THRESHOLDS))

    def estimate(point: float, low: float, high: float) -> list[float]:
        return [float(point), float(low), float(high)]

    reference = {
        "made_by": "benchmarks/rliable_reference.py",
        "versions": {name: version(name) for name in ("rliable", "arch", "pandas", "numpy")},
        "resamples": RESAMPLES,
        "x": x.tolist(),
        "y": y.tolist(),
        "thresholds": THRESHOLDS,
        "iqm": estimate(points["x"][0], *intervals["x"][:, 0]),
        "mean": estimate(points["x"][1], *intervals["x"][:, 1]),
        "improvement": estimate(
            np.squeeze(improvement["x,y"]), *np.ravel(improvement_interval["x,y"])
        ),
        "profile": [float(v) for v in profile["x"]],
    }
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(reference, indent=2) + "\n")
    print(json.dumps({k: v for k, v in reference.items() if k not in ("x", "y")}, indent=2))


if __name__ == "__main__":
    main()
