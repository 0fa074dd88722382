"""A static web report of runs, sweeps and sound analyses: ``noisy-agents report DIR --html OUT``.

The pages open from ``file://`` with no network and no server: HTML with an inline style sheet,
no script, PNG figures drawn with matplotlib (as the markdown report's plots are), and each
event class's example clips as 16-bit WAV files in ``<audio>`` players, at the env's own sample
rate (31,400 Hz Atari, 44,100 Hz Billiard, 22,050 Hz Doom), and one player per class that
strings its clips together (a single 65 ms clip is too short to hear, and Chromium shows its
length as 0:00). Everything a page shows is copied into ``OUT``, so the site can be moved or
zipped whole.

- ``index.html``: what ``noisy-agents report DIR --out OUT/report.md`` writes (that markdown,
  rendered: the same tables, numbers and plots), then a link to every game, run and sound
  analysis;
- ``games/<sweep>/<env>/index.html``: one game of one sweep: the curves of every arm (the
  report's plots, of that game alone), the report's own section on the game (its tables, as
  the index shows them), a link to each of its runs' pages, and the event classes of its AEP
  runs as their pages show them (linking their pages' copies of the clips and figures);
- ``runs/<run>/index.html``: one run: its scores, curves (score, intrinsic reward, and for
  AEP's family the phase, the number of event classes and each class's frequency over time),
  its event classes (frames, spectrogram, frequency, players for its example clips, and where
  the run says what made its sounds, their sources), its config and provenance;
- ``sounds/<analysis>/index.html``: a ``noisy-agents sounds`` output directory: its table and
  figures, and per env each class's numbers (frequency, level, reward and life-loss lifts)
  and clips.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import zipfile
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

import markdown
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import imsave
from matplotlib.ticker import EngFormatter
from scipy.signal import spectrogram

from noisy_agents.atomic import replaced_directory
from noisy_agents.audio.wav import read_wav, write_wav
from noisy_agents.errors import UserError
from noisy_agents.experiments.aggregate import (
    FINAL_FRACTION,
    RunData,
    final_score,
    load_runs,
    run_series,
    score_columns,
    wall_seconds,
    whole_run_score,
)
from noisy_agents.experiments.plots import (
    SCORE_CURVES,
    Y_LABELS,
    method_colours,
    plot_loaded_runs,
)
from noisy_agents.experiments.report import write_report
from noisy_agents.experiments.sound_sources import SoundSources
from noisy_agents.experiments.spec import SWEEP_FILE, reused_runs, saved_info
from noisy_agents.runs import is_finished

#: The markdown report inside the site, which ``index.html`` renders.
REPORT = "report.md"
INDEX = "index.html"
#: How the markdown report heads a sweep's section (``## Sweep report: <name>``); its games'
#: sections are the headings one level below named after a game.
SWEEP_HEADING = "Sweep report: "
HEADING = re.compile(r"(#+) (.+)")
#: A relative link in a page's HTML: a ``src`` or ``href`` with no scheme, anchor or root.
RELATIVE_LINK = re.compile(r'\b(?:src|href)="(?![a-zA-Z][a-zA-Z0-9+.-]*:|[#/])')
#: An event class's example clip, as AEP saves them (``events/clips/``).
CLIP_FILE = re.compile(r"event_(\d+)_(\d+)\.wav")
#: A metrics column of an event class's frequency in a rollout (AEP logs ``reward/...``).
FREQUENCY_COLUMN = re.compile(r"(?:.*/)?event_freq_(\d+)")
#: Where a ``noisy-agents sounds`` output keeps an env's class clips: ``<env>-clips/``.
SOUNDS_CLIPS = "{name}-clips"
#: Frames of a class drawn beside its spectrogram.
FRAMES_PER_CLASS = 4
#: Where a run keeps its classes' example frames, under ``events/``, read in this order: the
#: frames of its clips' steps (small: the committed record keeps it), then every example's
#: (``examples.npz``, which the committed record leaves out; older runs have only this).
FRAMES_FILES = ("frames.npz", "examples.npz")
#: A class's joined player: its clips in turn with this much silence between them, repeated
#: until it lasts :data:`JOIN_SECONDS`.
JOIN_GAP_SECONDS = 0.15
JOIN_SECONDS = 1.0
STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 72em;
       padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; vertical-align: middle; }
th { background: #f3f3f3; }
caption { text-align: left; font-size: 13px; color: #555; padding-bottom: 0.3em; }
img { max-width: 100%; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 13px; }
code { background: #f3f3f3; padding: 0 0.2em; }
nav { margin-bottom: 1em; }
audio { height: 2.2em; width: 15em; display: block; margin: 0.2em 0; }
.clip { font-size: 12px; color: #555; }
img.frames { height: 100px; image-rendering: pixelated; margin-right: 0.5em; }
td img { vertical-align: middle; max-width: none; }
.figures { white-space: nowrap; }
p.curves img { margin-right: 1.5em; }
"""


@dataclass(frozen=True)
class Clip:
    """An event class's example clip as saved: a 16-bit PCM WAV file."""

    event: int
    path: Path
    sample_rate: int
    samples: np.ndarray  #: float in [-1, 1]

    @property
    def seconds(self) -> float:
        """The clip's length in seconds."""
        return len(self.samples) / self.sample_rate


def read_clips(directory: Path) -> dict[int, list[Clip]]:
    """The ``event_<class>_<i>.wav`` clips in ``directory``, by class, in their order; ``{}``
    where there is none."""
    found = sorted(
        (tuple(map(int, match.groups())), path)
        for path in directory.glob("event_*.wav")
        if (match := CLIP_FILE.fullmatch(path.name))
    )
    clips: dict[int, list[Clip]] = {}
    for (event, _), path in found:
        sample_rate, samples = read_wav(path)
        clips.setdefault(event, []).append(Clip(event, path, sample_rate, samples))
    return clips


def write_site(
    root: Path,
    out: Path,
    metric: str | None = None,
    finished_only: bool = False,
    sounds: Sequence[Path] = (),
) -> Path:
    """Write the site of the runs under ``root`` (a run, a sweep or a directory of sweeps, as
    :func:`~noisy_agents.experiments.report.write_report` takes) and of the ``noisy-agents
    sounds`` output directories ``sounds`` into ``out``; returns ``out/index.html``.

    ``metric`` and ``finished_only`` are the report's: the index shows its tables as it
    writes them (``out/report.md``), and only the runs it counts get a page, and only the games
    it has a section on.
    """
    for directory in sounds:
        if not (directory / "sounds.md").is_file():
            raise UserError(f"{directory} is not a 'noisy-agents sounds' output: no sounds.md")
    runs = load_runs([root], finished_only)
    with replaced_directory(out, "the web report", INDEX) as staging:
        report = write_report(root, staging / REPORT, metric, finished_only)
        pages = {run.path: _write_run_page(run, _run_slug(run, root), staging) for run in runs}
        games = _write_game_pages(report.read_text(), runs, pages, root, staging)
        analyses = {
            slug: _write_sounds_page(directory, staging, slug)
            for slug, directory in _unique_slugs(sounds).items()
        }
        nav = [
            _link("#games", "every game's page"),
            _link("#runs", "every run's page"),
            _link(REPORT, "this page as markdown"),
        ]
        nav += [_link(href, f"sounds: {slug}") for slug, href in analyses.items()]
        body = [
            f"<nav>{' · '.join(nav)}</nav>",
            _render_markdown(report.read_text()),
            _games_section(games),
            _runs_section(runs, pages, root),
        ]
        (staging / INDEX).write_text(_page(f"Results: {root.resolve().name}", "".join(body)))
    return out / INDEX


# ------------------------------------------------------------------------------- pages
def _page(title: str, body: str, home: str | None = None) -> str:
    """A whole HTML page; ``home``: the relative link to the index, for a back link."""
    nav = f'<nav><a href="{escape(home)}">&larr; all results</a></nav>' if home else ""
    return (
        '<!doctype html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        # No favicon request: a file:// page has no server to answer one.
        '<link rel="icon" href="data:,">\n'
        f"<title>{escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        f"{nav}\n{body}\n</body>\n</html>\n"
    )


def _render_markdown(text: str) -> str:
    return markdown.markdown(text, extensions=["tables"])


def _link(href: str, text: str) -> str:
    return f'<a href="{escape(href)}">{escape(text)}</a>'


def _relative(target: Path, page_dir: Path) -> str:
    return Path(os.path.relpath(target, page_dir)).as_posix()


def _table(header: Sequence[str], rows: Iterable[Sequence[str]], caption: str = "") -> str:
    """An HTML table, with a caption where one is given; the cells are HTML already."""
    head = "".join(f"<th>{cell}</th>" for cell in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>\n" for row in rows)
    above = f"<caption>{caption}</caption>\n" if caption else ""
    return f"<table>\n{above}<thead><tr>{head}</tr></thead>\n<tbody>\n{body}</tbody>\n</table>\n"


def _number(value: float, form: str) -> str:
    return format(value, form) if math.isfinite(value) else "–"


def _audio(clip: Clip, src: str, kind: str) -> str:
    """A player for ``clip``, copied to ``src``; its data attributes say what it should hold
    (``kind``: ``clip``, one example clip, or ``joined``, a class's clips strung together)."""
    return (
        f'<audio controls preload="metadata" src="{escape(src)}" data-kind="{kind}" '
        f'data-event="{clip.event}" data-samples="{len(clip.samples)}" '
        f'data-rate="{clip.sample_rate}"></audio>'
    )


def _players(clips: Sequence[Clip], page_dir: Path, folder: str) -> str:
    """A class's players, written into ``page_dir/folder``: one of its ``clips`` joined
    (:func:`_joined_clip`), then one per clip (copied), with their rate and length."""
    if not clips:
        return "no example clip"
    (page_dir / folder).mkdir(parents=True, exist_ok=True)
    joined, played = _joined_clip(clips, page_dir / folder)
    which = "its clip" if len(clips) == 1 else f"its {len(clips)} clips in turn"
    repeated = " repeated to" if played > len(clips) else ""
    players = [
        _audio(joined, f"{folder}/{joined.path.name}", "joined"),
        f'<span class="clip">{which}, {JOIN_GAP_SECONDS * 1000:.0f} ms apart,{repeated} '
        f"{joined.seconds:.2f} s</span>",
    ]
    for clip in clips:
        shutil.copyfile(clip.path, page_dir / folder / clip.path.name)
        players.append(_audio(clip, f"{folder}/{clip.path.name}", "clip"))
    first = clips[0]
    caption = f"each: {first.sample_rate:,} Hz, {first.seconds * 1000:.1f} ms"
    return "".join(players) + f'<span class="clip">{caption}</span>'


def _joined_clip(clips: Sequence[Clip], directory: Path) -> tuple[Clip, int]:
    """One event class's ``clips`` strung together, written to
    ``directory/event_<class>_joined.wav``: each in turn, :data:`JOIN_GAP_SECONDS` apart,
    repeated until it lasts :data:`JOIN_SECONDS`, so that a person hears the class (and a
    browser shows its length) where a single clip is too short; and how many clips it plays."""
    first = clips[0]
    if any(clip.sample_rate != first.sample_rate for clip in clips):
        rates = sorted({clip.sample_rate for clip in clips})
        raise UserError(
            f"{first.path.parent}: the clips of class {first.event} differ in sample rate {rates}"
        )
    gap = np.zeros(round(JOIN_GAP_SECONDS * first.sample_rate), dtype=np.float32)
    parts, length, played = [first.samples], len(first.samples), 1
    while played < len(clips) or length < JOIN_SECONDS * first.sample_rate:
        clip = clips[played % len(clips)]
        parts += [gap, clip.samples]
        length += len(gap) + len(clip.samples)
        played += 1
    path = directory / f"event_{first.event:02d}_joined.wav"
    samples = np.concatenate(parts)
    write_wav(path, samples, first.sample_rate)
    return Clip(first.event, path, first.sample_rate, samples), played


def _copy_image(source: Path, page_dir: Path, alt: str) -> str:
    """``source`` copied beside the page, as an ``<img>``; empty where it does not exist."""
    if not source.is_file():
        return ""
    shutil.copyfile(source, page_dir / source.name)
    return f'<p><img src="{escape(source.name)}" alt="{escape(alt)}"></p>'


# ----------------------------------------------------------------------------- the index
def _run_slug(run: RunData, root: Path) -> str:
    """Where the run's page goes under ``runs/``: its path below ``root`` (its name if it is
    ``root``)."""
    relative = run.path.resolve().relative_to(root.resolve()).as_posix()
    return run.name if relative == "." else relative


def _sweep_dir(run: RunData, root: Path) -> Path:
    """The sweep directory the run belongs to (the nearest with a sweep file), or ``root``."""
    root = root.resolve()
    for parent in run.path.resolve().parents:
        if (parent / SWEEP_FILE).is_file():
            return parent
        if parent == root:
            break
    return root


def _run_link(run: RunData, href: str) -> str:
    """A link to the run's page, named by its seed (♪: it has event clips to hear)."""
    heard = " ♪" if any((run.path / "events" / "clips").glob("event_*.wav")) else ""
    finished = "" if is_finished(run.path) else " (unfinished)"
    return _link(href, f"seed{run.config.seed}{heard}{finished}")


def _runs_section(runs: Sequence[RunData], pages: Mapping[Path, RunPage], root: Path) -> str:
    """Per sweep, game and method, a link to each seed's page."""
    cells: dict[tuple[str, str, str], list[str]] = {}
    for run in sorted(runs, key=lambda r: (_sweep_dir(r, root).name, *r.key, r.config.seed)):
        key = (_sweep_dir(run, root).name, *run.key)
        cells.setdefault(key, []).append(_run_link(run, pages[run.path].href))
    rows = [
        (escape(s), escape(e), escape(m), " ".join(links)) for (s, e, m), links in cells.items()
    ]
    return (
        '<h2 id="runs">Runs</h2>\n<p>Every run the tables count; ♪: its event classes can be '
        "heard.</p>\n" + _table(("sweep", "env", "method", "runs"), rows)
    )


def _games_section(games: Mapping[tuple[str, str], str]) -> str:
    """Per sweep, a link to each of its games' pages (``games``: their paths, by sweep and
    env)."""
    cells: dict[str, list[str]] = {}
    for (sweep, env), href in games.items():
        cells.setdefault(sweep, []).append(_link(href, env))
    return (
        '<h2 id="games">Games</h2>\n<p>A page per game of each sweep: the curves of every arm, '
        "the game's tables, its runs, and its AEP runs' event classes to hear.</p>\n"
        + _table(("sweep", "games"), [(escape(s), " · ".join(links)) for s, links in cells.items()])
    )


def _unique_slugs(directories: Sequence[Path]) -> dict[str, Path]:
    """A page name per directory: its name, numbered where two share one."""
    slugs: dict[str, Path] = {}
    for directory in directories:
        name = directory.resolve().name or "sounds"
        slug, count = name, 1
        while slug in slugs:
            count += 1
            slug = f"{name}-{count}"
        slugs[slug] = directory
    return slugs


# ------------------------------------------------------------------------------ run pages
@dataclass(frozen=True)
class RunPage:
    """A run's page, as the pages that link it need it."""

    href: str  #: its path below the site
    #: its event classes' section (:func:`_events_section`; empty for a run without), whose
    #: links are relative to the page's folder: a game's page shows it rebased (:func:`_rebased`)
    events: str


def _write_run_page(run: RunData, slug: str, out: Path) -> RunPage:
    """``runs/<slug>/index.html`` and what it shows."""
    page_dir = out / "runs" / slug
    page_dir.mkdir(parents=True, exist_ok=True)
    _draw_run_curves(run, page_dir / "curves.png")
    events = _events_section(run, page_dir)
    body = [
        f"<h1>{escape(run.name)}</h1>",
        _run_summary(run),
        '<p><img src="curves.png" alt="learning curves of the run"></p>',
        f"<h2>Event classes</h2>\n{events}" if events else "",
        "<h2>Config and provenance</h2>",
        "<details><summary><code>config.json</code>: everything needed to rerun</summary>",
        _table(("key", "value"), _config_rows(run.config.to_dict())),
        "</details>",
        "<details><summary><code>provenance.json</code>: the code, libraries and machine</summary>",
        _provenance(run.provenance),
        "</details>",
    ]
    (page_dir / "index.html").write_text(
        _page(run.name, "\n".join(body), _relative(out / INDEX, page_dir))
    )
    return RunPage(f"runs/{slug}/index.html", events)


def _run_summary(run: RunData) -> str:
    column = score_columns([run])[run.config.env]
    episodes = len(run.episodes.get(column, ()))
    minutes = wall_seconds(run) / 60
    state = "finished" if is_finished(run.path) else "not marked finished"
    scores = (
        f"Scored on <code>{escape(column)}</code> per episode: "
        f"end (mean of the episodes that ended in the last {FINAL_FRACTION:.0%} of its steps) "
        f"{_number(final_score(run, 'mean'), '.2f')}, "
        f"best episode {_number(final_score(run, 'max'), '.2f')}, "
        f"whole run {_number(whole_run_score(run), '.2f')}."
    )
    return (
        f"<p>{run.global_step:,} agent steps in {_number(minutes, '.1f')} min ({state}), "
        f"{episodes:,} episodes. {scores}</p>"
    )


def _config_rows(config: Mapping[str, Any]) -> list[tuple[str, str]]:
    """A row per key; options (dicts) as JSON."""
    rows = []
    for key, value in config.items():
        text = json.dumps(value) if isinstance(value, dict) else str(value)
        rows.append((f"<code>{escape(key)}</code>", escape(text)))
    return rows


def _provenance(provenance: Mapping[str, Any] | None) -> str:
    if provenance is None:
        return "<p>None: the run predates <code>provenance.json</code>.</p>"
    return f"<pre>{escape(json.dumps(provenance, indent=2))}</pre>"


def _class_frequencies(metrics: Mapping[str, np.ndarray]) -> dict[int, np.ndarray]:
    """Each event class's frequency per rollout, from the metrics columns that log it."""
    found = [(FREQUENCY_COLUMN.fullmatch(name), values) for name, values in metrics.items()]
    return dict(sorted((int(match.group(1)), v) for match, v in found if match))


def _events_section(run: RunData, page_dir: Path) -> str:
    """A row per event class: its frames and spectrogram, its mean frequency after phase 1,
    and players for its example clips; then, where the run's summary says what made its
    sounds, their sources (AEP's family; empty for other methods)."""
    clips = read_clips(run.path / "events" / "clips")
    if not clips:
        return ""
    frames = _example_frames(run.path / "events")
    frequencies = _class_frequencies(run.metrics)
    rows = [
        _class_row(event, clips.get(event, []), frames.get(event), frequencies.get(event), page_dir)
        for event in sorted(set(clips) | set(frequencies))
    ]
    sources = (
        "frames of steps that made clips of the class, the spectrogram of its first clip"
        if frames
        else "the spectrogram of its first clip (no frames: the run has neither "
        "<code>events/frames.npz</code> nor the <code>events/examples.npz</code> it is made "
        "from, which the committed record leaves out)"
    )
    gallery = (
        "" if frames else _copy_image(run.path / "events" / "gallery.png", page_dir, "gallery")
    )
    return (
        f"<p>AEP's event classes, with {sources}; frequency: the mean fraction of a rollout's "
        "steps whose clip is of the class, over the rollouts after phase 1.</p>\n"
        + _table(("class", "frequency", "frames and spectrogram", "example clips"), rows)
        + (f"<p>The event gallery, with frames:</p>{gallery}" if gallery else "")
        + _sound_sources_section(SoundSources.read(run.path / "events" / "summary.json"))
    )


def _class_row(
    event: int,
    clips: Sequence[Clip],
    frames: np.ndarray | None,
    frequencies: np.ndarray | None,
    page_dir: Path,
) -> tuple[str, str, str, str]:
    """One event class's cells: its index, mean frequency per rollout, figures (frames and
    the first clip's spectrogram) and players."""
    figures = ""
    if frames is not None:
        name = f"classes/frames_{event:02d}.png"
        _draw_frames(frames, page_dir / name)
        figures += f'<img class="frames" src="{name}" alt="frames of event class {event}">'
    if clips:
        name = f"classes/spectrogram_{event:02d}.png"
        _draw_spectrogram(clips[0], page_dir / name)
        figures += f'<img src="{name}" alt="spectrogram of event class {event}">'
    logged = frequencies is not None and np.isfinite(frequencies).any()
    share = float(np.nanmean(frequencies)) if logged else math.nan
    return (
        str(event),
        _number(share, ".1%"),
        f'<div class="figures">{figures}</div>',
        _players(clips, page_dir, "clips"),
    )


def _example_frames(directory: Path) -> dict[int, np.ndarray]:
    """The frames of each class's examples in the run's ``events/`` ``directory``, from the
    first of :data:`FRAMES_FILES` it holds (``{}`` where it holds none)."""
    path = next((directory / name for name in FRAMES_FILES if (directory / name).is_file()), None)
    if path is None:
        return {}
    try:
        with np.load(path) as examples:
            events, frames = examples["events"], examples["frames"]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise UserError(f"{path}: not a file of event examples ({error})") from None
    return {int(e): frames[events == e] for e in np.unique(events)}


def _sound_sources_section(sources: SoundSources | None) -> str:
    """Tables of what made each event class's sounds (:class:`SoundSources`): per class, its
    phase-1 clips and their sources; over phase 2, its steps, their sources and its share of
    the intrinsic reward, and the reward's share by source. Empty without them."""
    if sources is None:
        return ""
    names = [escape(name) for name in sources.names]
    several = (
        "A step can have several sources, so a class's shares of them can sum above 100%; "
        "none: the step had no source (its sound is earlier impacts' tails, or silence)."
    )
    body = [
        "<h3>What made the classes' sounds</h3>\n",
        _table(
            ("class", "clips", *names),
            (
                (str(event), f"{clips:,.0f}", *(_number(v, ".1%") for v in shares))
                for event, (clips, shares) in enumerate(
                    zip(sources.clips, sources.clip_share, strict=True)
                )
            ),
            "Phase 1: each class's clips (those K-means ran on) and the share of them whose "
            f"step had each sound source. {several}",
        ),
    ]
    if sources.steps is None:
        return "".join([*body, "<p>The run never reached phase 2.</p>\n"])
    rows = zip(sources.steps, sources.step_share, sources.reward_share, strict=True)
    ratios = sources.reward_per_step()
    body += [
        _table(
            ("class", "steps", *names, "share of the reward"),
            (
                (
                    str(event),
                    f"{steps:,.0f}",
                    *(_number(v, ".1%") for v in shares),
                    _number(reward, ".1%"),
                )
                for event, (steps, shares, reward) in enumerate(rows)
            ),
            "Phase 2: the steps of each observed class, the share of them with each sound "
            "source, and the share of phase 2's intrinsic reward (the classifier's error, "
            f"before normalisation) earned on them. {several}",
        ),
        _table(
            ("phase 2's reward", *names),
            [
                ["share", *(_number(v, ".1%") for v in sources.reward_by_source)],
                [
                    "per step",
                    *(_number(v, ".2f") + ("x" if math.isfinite(v) else "") for v in ratios),
                ],
            ],
            "The share of phase 2's intrinsic reward earned on steps with each sound source "
            "(a step with several counts for each), and per step: the mean reward of a step "
            "with the source over that of all phase-2 steps (above 1x: the source earns more "
            "than the average step).",
        ),
    ]
    return "".join(body)


# ----------------------------------------------------------------------------- game pages
def _write_game_pages(
    report: str,
    runs: Sequence[RunData],
    pages: Mapping[Path, RunPage],
    root: Path,
    out: Path,
) -> dict[tuple[str, str], str]:
    """A page per game of each sweep that the markdown ``report`` has a section on
    (:func:`_write_game_page`), of the runs it counts: the sweep's own and those it reused from
    another sweep; returns each page's path below ``out``, by sweep (its directory's name) and
    env, in the report's order."""
    own: dict[Path, list[RunData]] = {}
    for run in runs:
        own.setdefault(_sweep_dir(run, root), []).append(run)
    sweeps: dict[str, tuple[Path, list[RunData]]] = {}
    for sweep, members in own.items():
        reused = {path.resolve() for path in reused_runs(sweep)}
        borrowed = [run for run in runs if run.path.resolve() in reused]
        # The report heads a sweep's section with the name its sweep.json gives.
        sweeps[str(saved_info(sweep).get("name", sweep.name))] = (sweep, members + borrowed)
    sections = _game_sections(
        report, {name: {run.config.env for run in members} for name, (_, members) in sweeps.items()}
    )
    hrefs = {}
    for (name, env), section in sections.items():
        sweep, members = sweeps[name]
        hrefs[(sweep.name, env)] = _write_game_page(sweep.name, env, members, section, pages, out)
    return hrefs


def _game_sections(report: str, games: Mapping[str, Collection[str]]) -> dict[tuple[str, str], str]:
    """Each game's section of the markdown ``report``, without its heading, by the sweep's name
    as the report gives it and the env: from the game's heading, one level below its sweep's
    (:data:`SWEEP_HEADING`), to the next heading at that level or above. ``games``: each
    sweep's envs, which tell its games' headings from its other sections'."""
    sections: dict[tuple[str, str], list[str]] = {}
    sweep, level, section = "", 0, None
    for line in report.splitlines():
        if heading := HEADING.fullmatch(line):
            depth, text = len(heading.group(1)), heading.group(2)
            if text.startswith(SWEEP_HEADING):
                sweep, level, section = text.removeprefix(SWEEP_HEADING), depth, None
                continue
            if depth <= level + 1:
                section = None
                if depth == level + 1 and text in games.get(sweep, ()):
                    section = sections.setdefault((sweep, text), [])
                    continue
        if section is not None:
            section.append(line)
    return {key: "\n".join(lines).strip() + "\n" for key, lines in sections.items()}


def _write_game_page(
    sweep: str,
    env: str,
    runs: Sequence[RunData],
    section: str,
    pages: Mapping[Path, RunPage],
    out: Path,
) -> str:
    """``games/<sweep>/<env>/index.html``: the curves of every arm of the game, on its score
    and (where an arm has one) on the intrinsic reward, drawn as the report draws its curves
    and in the sweep's colours; the report's ``section`` on the game; a link to each run's
    page; and the event classes of each of its runs that has them, as the run's page shows
    them (its clips and figures are the run page's, linked, not copied). ``runs``: the
    sweep's, all games; returns the page's path relative to ``out``."""
    slug = f"games/{sweep}/{env.replace('/', '-')}"
    page_dir = out / slug
    page_dir.mkdir(parents=True, exist_ok=True)
    game = [run for run in runs if run.config.env == env]
    # (file, curve kind, what it shows)
    plots = [("curves.png", "auto", "score")]
    if any(np.any(run_series(run, "intrinsic")[1] != 0) for run in game):
        plots.append(("intrinsic.png", "intrinsic", "intrinsic reward"))
    figures, colours = [], method_colours(runs)
    for name, kind, what in plots:
        plot_loaded_runs(game, page_dir / name, kind, colours)
        figures.append(f'<img src="{name}" alt="{what} of every arm">')
    links: dict[str, list[str]] = {}
    heard = []
    for run in sorted(game, key=lambda r: (r.config.method, r.config.seed)):
        page = pages[run.path]
        href = _relative(out / page.href, page_dir)
        links.setdefault(run.config.method, []).append(_run_link(run, href))
        if page.events:
            folder = _relative((out / page.href).parent, page_dir)
            heard.append(
                f"<h3>{_link(href, f'{run.config.method}, seed {run.config.seed}')}</h3>\n"
                + _rebased(page.events, f"{folder}/")
            )
    body = [
        f"<h1>{escape(sweep)}: {escape(env)}</h1>",
        "<h2>Curves</h2>",
        "<p>Every arm of the game: the mean over its seeds with a band of ±1 sample std (none "
        "where a step has one seed), as the report's learning curves.</p>",
        f'<p class="figures curves">{"".join(figures)}</p>',
        "<h2>Scores</h2>",
        "<p>The report's section on the game (the index's tables, with their numbers).</p>",
        _render_markdown(section),
        "<h2>Runs</h2>",
        _table(("method", "runs"), [(escape(m), " ".join(ls)) for m, ls in links.items()]),
    ]
    if heard:
        body += [
            "<h2>Event classes</h2>",
            "<p>The event classes of each of the game's runs that has them (AEP's family), as "
            "its page shows them.</p>",
            *heard,
        ]
    (page_dir / INDEX).write_text(
        _page(f"{sweep}: {env}", "\n".join(body), _relative(out / INDEX, page_dir))
    )
    return f"{slug}/{INDEX}"


def _rebased(html: str, prefix: str) -> str:
    """``html`` written for a page in one folder, for a page in another: each relative link
    with ``prefix`` (the way from the other folder to the first) before it."""
    return RELATIVE_LINK.sub(lambda match: match.group(0) + escape(prefix), html)


# -------------------------------------------------------------------------------- figures
def _draw_frames(frames: np.ndarray, out: Path) -> None:
    """Up to :data:`FRAMES_PER_CLASS` grayscale frames side by side, 2 pixels apart."""
    frames = frames[:FRAMES_PER_CLASS]
    gap = np.full((frames.shape[1], 2), 255, dtype=np.uint8)
    strip = np.hstack([part for frame in frames for part in (frame, gap)][:-1])
    out.parent.mkdir(parents=True, exist_ok=True)
    imsave(out, strip, cmap="gray", vmin=0, vmax=255)


def _draw_spectrogram(clip: Clip, out: Path) -> None:
    """The spectrogram of ``clip`` as the event gallery draws it (dB, -100 to 0)."""
    figure = Figure(figsize=(2.4, 1.5))
    axis = figure.add_axes((0.22, 0.26, 0.74, 0.68))
    freqs, times, power = spectrogram(clip.samples, fs=clip.sample_rate, nperseg=256, noverlap=192)
    axis.pcolormesh(
        times * 1000, freqs / 1000, 10 * np.log10(power + 1e-10), shading="auto", vmin=-100, vmax=0
    )
    axis.set_xlabel("ms", fontsize=7)
    axis.set_ylabel("kHz", fontsize=7)
    axis.tick_params(labelsize=6)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)


def _draw_run_curves(run: RunData, out: Path) -> None:
    """The run's score and intrinsic reward over steps; for AEP's family also its phase and
    number of event classes, and the classes' frequencies per rollout."""
    frequencies = _class_frequencies(run.metrics)
    panels = 4 if frequencies else 2
    figure = Figure(figsize=(3.6 * panels, 2.8), layout="constrained")
    axes = figure.subplots(1, panels, squeeze=False)[0]
    score = SCORE_CURVES[score_columns([run])[run.config.env]]
    for axis, kind in zip(axes, (score, "intrinsic"), strict=False):
        _line(axis, *run_series(run, kind), Y_LABELS[kind])
    if frequencies:
        _draw_phases(axes[2], run.metrics)
        _draw_frequencies(axes[3], run.metrics["global_step"], frequencies)
    for axis in axes:
        axis.set_xlabel("agent steps")
        axis.xaxis.set_major_formatter(EngFormatter(sep=""))
        axis.grid(alpha=0.3)
    figure.savefig(out, dpi=100)


def _line(axis: Axes, steps: np.ndarray, values: np.ndarray, label: str) -> None:
    if len(steps):
        axis.plot(steps, values, color="C0", linewidth=1.5, marker="." if len(steps) < 20 else "")
    else:
        axis.text(0.5, 0.5, "no data yet", ha="center", va="center", transform=axis.transAxes)
    axis.set_ylabel(label)


def _draw_phases(axis: Axes, metrics: Mapping[str, np.ndarray]) -> None:
    """AEP's phase (1: clustering sounds, 2: predicting event classes) and ``n_events`` (its
    sound clusters in phase 1, then its event classes), per update."""
    steps = metrics["global_step"]
    axis.step(steps, metrics["n_events"], where="post", color="C2")
    axis.set_ylabel("clusters, then event classes", color="C2")
    phase = axis.twinx()
    phase.step(steps, metrics["phase"], where="post", color="C1", linestyle="--")
    phase.set_ylim(0.5, 2.5)
    phase.set_yticks([1, 2])
    phase.set_ylabel("phase", color="C1")


def _draw_frequencies(axis: Axes, steps: np.ndarray, frequencies: Mapping[int, np.ndarray]) -> None:
    """Each class's share of a rollout's steps, stacked, a bar per rollout after phase 1."""
    values = np.stack(list(frequencies.values()))
    logged = np.isfinite(values).any(axis=0)
    # A rollout's bar spans its own steps: those since the update before.
    widths = np.diff(np.concatenate([[0.0], steps]))[logged]
    bottom = np.zeros(int(logged.sum()))
    for event, shares in zip(frequencies, np.nan_to_num(values[:, logged]), strict=True):
        axis.bar(steps[logged] - widths, shares, widths, bottom, align="edge",
                 color=f"C{event % 10}", linewidth=0)  # fmt: skip
        bottom += shares
    axis.set_ylabel("event-class frequency")
    axis.set_ylim(0, 1)


# ---------------------------------------------------------------------------- sound pages
def _write_sounds_page(directory: Path, out: Path, slug: str) -> str:
    """``sounds/<slug>/index.html`` of one ``noisy-agents sounds`` output directory; returns
    its path relative to ``out``."""
    page_dir = out / "sounds" / slug
    page_dir.mkdir(parents=True, exist_ok=True)
    profiles = {
        path.stem: json.loads(path.read_text()) for path in sorted(directory.glob("*.json"))
    }
    profiles = {name: p for name, p in profiles.items() if isinstance(p, dict) and "classes" in p}
    contents = " · ".join(_link(f"#{name}", p["env"]) for name, p in profiles.items())
    body = [
        f"<h1>What the games' sounds mean: {escape(slug)}</h1>",
        "<p>Measured by <code>noisy-agents sounds</code> (docs/sounds.md says how).</p>",
        _render_markdown((directory / "sounds.md").read_text()),
        f"<p>Each env's classes: {contents}</p>",
        *(_sound_profile(p, directory, name, page_dir) for name, p in profiles.items()),
    ]
    (page_dir / "index.html").write_text(
        _page(f"Sounds: {slug}", "\n".join(body), _relative(out / INDEX, page_dir))
    )
    return f"sounds/{slug}/index.html"


def _sound_profile(profile: Mapping[str, Any], directory: Path, name: str, page_dir: Path) -> str:
    """One env of a sound analysis: its figures, and a row per AEP event class with its
    numbers and its clips (where the analysis kept them)."""
    folder = SOUNDS_CLIPS.format(name=name)
    clips = read_clips(directory / folder)
    rows = [
        (
            str(c["index"]),
            _number(c["frequency"], ".1%"),
            _number(c["level_db"], ".1f"),
            _number(c["reward_lift"], ".2f"),
            _number(c["life_loss_lift"], ".2f"),
            f"{c['top_action']} ({_number(c['top_action_lift'], '.2f')})",
            _number(c["separation"], ".2f"),
            *([_players(clips.get(c["index"], []), page_dir, folder)] if clips else []),
        )
        for c in profile["classes"]
    ]
    header = ("class", "frequency", "level (dB)", "reward lift", "life-loss lift",
              "top action (lift)", "separation", *(["example clips"] if clips else []))  # fmt: skip
    kept = "" if clips else " The analysis kept no clips of this env to hear."
    return (
        f'<h2 id="{escape(name)}">{escape(profile["env"])}: {escape(profile["category"])}</h2>\n'
        f"<p>{escape(profile['reason'])}; policy {escape(str(profile['policy']))}, "
        f"{profile['steps']:,} steps. Lift: how much more often the class occurs with a "
        "reward (or a life loss, or an episode end) in its step or the one before than "
        f"overall; 1 is chance.{kept}</p>\n"
        + _copy_image(directory / f"{name}.png", page_dir, f"{profile['env']}: level and classes")
        + _copy_image(directory / f"{name}-classes.png", page_dir, f"{profile['env']}: classes")
        + _table(header, rows)
    )
