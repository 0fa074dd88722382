"""Learning curves in the style of the paper's Figure 3 (one panel per game, one colour per method,
mean over seeds with a ±1 sample-std band), interval estimates of a report's aggregates, and
performance profiles."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import EngFormatter

from noisy_agents.atomic import replaced_file
from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import (
    CURVE_KINDS,
    EPISODE_CURVES,
    Curve,
    RunData,
    group,
    load_runs,
    mean_curve,
    run_series,
    score_columns,
)
from noisy_agents.experiments.statistics import (
    Estimate,
    performance_profile,
    performance_profile_band,
)

PLOT_KINDS = (*CURVE_KINDS, "auto")
Y_LABELS = {
    "return": "extrinsic return",
    "intrinsic": "intrinsic reward",
    **{kind: f"{kind} contacts / episode" for kind in EPISODE_CURVES},
    "collisions": "collisions / episode",
}
#: The curve ``auto`` draws for a game scored on each of ``aggregate.SCORE_COLUMNS``.
SCORE_CURVES = {column: kind for kind, column in EPISODE_CURVES.items()} | {
    "extrinsic_return": "return"
}
MAX_COLUMNS = 5


def plot_runs(run_dirs: Sequence[Path], out: Path, kind: str = "auto") -> Path:
    """Plot the runs at or below ``run_dirs`` into the PNG ``out`` and return its path.

    ``kind``: ``return`` (extrinsic return, mean of the last 20 episodes), ``intrinsic`` (raw
    intrinsic reward per step), ``agent-object`` (agent-object contacts per episode, Billiard),
    ``collisions`` (every contact per episode, Billiard), or ``auto``: what each game is scored
    on (:func:`~.aggregate.score_columns`: agent-object contacts for Billiard, collisions for
    Billiard runs made before contacts were counted by kind, the return for the others).
    """
    return plot_loaded_runs(load_runs(run_dirs), out, kind)


def plot_loaded_runs(
    runs: Sequence[RunData],
    out: Path,
    kind: str = "auto",
    colours: Mapping[str, str] | None = None,
) -> Path:
    """:func:`plot_runs` on runs already loaded with :func:`~.aggregate.load_runs`.

    ``colours``: each method's colour, default :func:`method_colours` of ``runs``; a plot of
    some of a sweep's runs (the web report's page of one game) passes the sweep's, so that a
    method has the colour it has in the sweep's plots.
    """
    if kind not in PLOT_KINDS:
        raise UserError(f"unknown plot kind '{kind}'; use one of {', '.join(PLOT_KINDS)}")
    if kind in EPISODE_CURVES and not any(run.logs(EPISODE_CURVES[kind]) for run in runs):
        raise UserError(
            f"no run logged {EPISODE_CURVES[kind]} (only Billiard does); use --kind return"
        )
    groups = group(runs)
    scored_on = score_columns(runs)
    envs = list(dict.fromkeys(env for env, _ in groups))
    own = method_colours(runs)
    methods = list(own)
    colours = colours or own

    columns = min(MAX_COLUMNS, len(envs))
    rows = math.ceil(len(envs) / columns)
    legend_rows = math.ceil(len(methods) / (3 * columns))
    figure = Figure(
        figsize=(3.4 * columns, 2.7 * rows + 0.35 * legend_rows + 0.35), layout="constrained"
    )
    axes = figure.subplots(rows, columns, squeeze=False).ravel()
    for ax, env in zip(axes, envs, strict=False):
        members = {m: groups[(env, m)] for m in methods if (env, m) in groups}
        panel_kind = SCORE_CURVES[scored_on[env]] if kind == "auto" else kind
        drawn = 0
        for method, method_runs in members.items():  # seeds of one method in one game
            curve = mean_curve([run_series(run, panel_kind) for run in method_runs])
            drawn += _draw(ax, curve, panel_kind, colours[method])
        if not drawn:
            ax.text(0.5, 0.5, "no data yet", ha="center", va="center", transform=ax.transAxes)
        _label_curve_panel(ax, env, panel_kind)
    for ax in axes[len(envs) :]:
        ax.set_visible(False)
    # About three legend entries fit under each panel's width.
    return _save_with_legend(figure, colours, methods, min(len(methods), 3 * columns), out)


def _label_curve_panel(ax: Axes, title: str, kind: str) -> None:
    """Title, axis labels and grid of a panel of curves over agent steps."""
    ax.set_title(title)
    ax.set_ylabel(Y_LABELS[kind])
    ax.set_xlabel("agent steps")
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax.grid(alpha=0.3)


def _save_with_legend(
    figure: Figure, colours: Mapping[str, str], methods: Sequence[str], columns: int, out: Path
) -> Path:
    """One legend for the figure (a method has the same colour in every panel), then the file."""
    handles = [Line2D([], [], color=colours[m], linewidth=2, label=m) for m in methods]
    figure.legend(handles=handles, loc="outside lower center", ncol=columns)
    with replaced_file(out) as partial:
        figure.savefig(partial, dpi=120)
    return out


def plot_counter_curves(
    runs: Sequence[RunData], out: Path, colours: Mapping[str, str] | None = None
) -> Path | None:
    """Each per-episode counter of :data:`~.aggregate.EPISODE_CURVES` over agent steps, one
    panel per counter and one row per game that logs several (Billiard's contacts by kind),
    mean over seeds with a ±1 sample-std band: whether a method turns from one kind of contact
    to another as it trains. ``None`` (no file) when no game logs several."""
    groups = group(runs)
    rows = {}
    for env in dict.fromkeys(env for env, _ in groups):
        members = [run for run in runs if run.config.env == env]
        logged = [
            kind for kind, column in EPISODE_CURVES.items() if all(r.logs(column) for r in members)
        ]
        if len(logged) > 1:
            rows[env] = logged
    if not rows:
        return None
    colours = colours or method_colours(runs)
    columns = max(len(kinds) for kinds in rows.values())
    figure = Figure(figsize=(3.0 * columns, 2.6 * len(rows) + 0.7), layout="constrained")
    axes = figure.subplots(len(rows), columns, squeeze=False)
    for row, (env, kinds) in zip(axes, rows.items(), strict=True):
        for ax, kind in zip(row, kinds, strict=False):
            for method, colour in colours.items():
                if (env, method) in groups:
                    curve = mean_curve([run_series(r, kind) for r in groups[(env, method)]])
                    _draw(ax, curve, kind, colour)
            _label_curve_panel(ax, f"{env}: {kind}", kind)
        for ax in row[len(kinds) :]:
            ax.set_visible(False)
    shown = [m for m in colours if any((env, m) in groups for env in rows)]
    return _save_with_legend(figure, colours, shown, min(len(shown), 6), out)


def method_colours(runs: Sequence[RunData]) -> dict[str, str]:
    """Each method's colour in every plot of ``runs``, in the order the methods first appear."""
    methods = dict.fromkeys(run.config.method for run in runs)
    return {method: f"C{index % 10}" for index, method in enumerate(methods)}


def plot_intervals(
    panels: Mapping[str, tuple[float, Mapping[str, Estimate]]],
    out: Path,
    colours: Mapping[str, str],
) -> Path:
    """Interval estimates as horizontal bars into the PNG ``out``: one panel per title of
    ``panels``, each ``(reference, method -> Estimate)``, the reference a dashed line (say 0.5
    for a probability of improvement); a method without an interval is a point. ``colours``:
    each method's colour, as in the learning curves."""
    columns = min(2, len(panels))
    rows = math.ceil(len(panels) / columns)
    height = max(len(estimates) for _, estimates in panels.values())
    figure = Figure(figsize=(4.2 * columns, (0.4 * height + 1.0) * rows), layout="constrained")
    axes = figure.subplots(rows, columns, squeeze=False).ravel()
    for ax, (title, (reference, estimates)) in zip(axes, panels.items(), strict=False):
        methods = list(estimates)[::-1]  # the first method at the top
        for row, method in enumerate(methods):
            estimate = estimates[method]
            if estimate.has_interval:
                ax.barh(row, estimate.high - estimate.low, left=estimate.low, height=0.6,
                        color=colours[method], alpha=0.6)  # fmt: skip
            ax.plot([estimate.value], [row], "|", color="black", markersize=14)
        ax.axvline(reference, color="grey", linestyle="--", linewidth=1)
        ax.margins(x=0.05)
        ax.set_yticks(range(len(methods)), methods)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    with replaced_file(out) as partial:
        figure.savefig(partial, dpi=120)
    return out


def plot_profiles(
    panels: Mapping[str, Mapping[str, Sequence[np.ndarray]]],
    out: Path,
    colours: Mapping[str, str],
    x_label: str,
) -> Path:
    """Performance profiles into the PNG ``out``: one panel per title of ``panels``, each
    ``method -> one array of normalised scores per game``, drawn as the fraction of all the
    method's runs above each score tau, with its stratified-bootstrap band where every game
    has two runs or more (rliable's ``plot_performance_profiles``)."""
    pooled = np.concatenate(
        [np.asarray(s, dtype=float) for p in panels.values() for g in p.values() for s in g]
    )
    pooled = pooled[np.isfinite(pooled)]
    low, high = (float(pooled.min()), float(pooled.max())) if len(pooled) else (0.0, 1.0)
    thresholds = np.linspace(low - 0.05 * (high - low), high, 200)
    figure = Figure(figsize=(4.6 * len(panels), 3.4), layout="constrained")
    for ax, (title, methods) in zip(
        figure.subplots(1, len(panels), squeeze=False)[0], panels.items(), strict=True
    ):
        for method, games in methods.items():
            ax.plot(thresholds, performance_profile(games, thresholds), color=colours[method],
                    label=method, drawstyle="steps-post")  # fmt: skip
            band = performance_profile_band(games, thresholds)
            if band is not None:
                ax.fill_between(thresholds, *band, step="post", color=colours[method], alpha=0.2)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(x_label)
        ax.set_ylabel("fraction of runs above tau")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    with replaced_file(out) as partial:
        figure.savefig(partial, dpi=120)
    return out


def _draw(ax: Axes, curve: Curve, kind: str, colour: str) -> int:
    """Mean line and ±std band (none where a point has one seed) of a curve of ``kind``; the
    band of a contact count stops at 0, which a count near 0 would otherwise cross. 0 if the
    curve has no points."""
    if not len(curve.steps):
        return 0
    ax.plot(curve.steps, curve.mean, color=colour, linewidth=1.5)
    low = curve.mean - curve.std
    if kind in EPISODE_CURVES:
        low = np.maximum(low, 0.0)
    ax.fill_between(curve.steps, low, curve.mean + curve.std, color=colour, alpha=0.2)
    return 1
