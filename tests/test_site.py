"""The web report (``noisy-agents report DIR --html OUT``) of real tiny runs and a real sound
analysis, opened from ``file://`` in headless Chromium (Debian's, driven by Playwright): every
page loads with no console error and no failed request, every image and clip loads, the clips
are those of their event class, the tables hold the markdown report's numbers, and every link
resolves; each class also has one player of its clips strung together, long enough to hear.
A page per game shows every arm's curves as the report draws them, the report's tables of the
game and its AEP run's classes, playing the run page's own copies of the clips.
A run directory as a fresh checkout has it (no ``events/examples.npz``) still shows its classes'
frames, and the sound sources of its classes where its summary has them; one that lost both
frames files gets them back from a replay of its training checked against its clips.
Screenshots of every page go to the tests' temp dir. Also: TensorBoard's audio tab."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest
from matplotlib.image import imread
from rollouts import tiny_config, train
from scipy.io import wavfile
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from noisy_agents.cli import main
from noisy_agents.experiments.aggregate import load_runs
from noisy_agents.experiments.plots import method_colours, plot_loaded_runs
from noisy_agents.experiments.report import write_report
from noisy_agents.experiments.site import JOIN_GAP_SECONDS, JOIN_SECONDS
from noisy_agents.experiments.sounds import analyse, profile_sounds, record_sounds
from noisy_agents.runs import DONE_MARKER

CHROMIUM = shutil.which("chromium")
REPLAY = Path(__file__).parents[1] / "experiments" / "replay_heard_frames.py"
#: Episodes of 30 steps, so that tiny runs have scores in the tables.
SHORT_EPISODES = {"max_episode_steps": 30}
SOUND_STEPS = 256
SOUND_ENVS = 4
#: Each <audio>'s duration, the <img>s and links, and its clips as decoded by the browser:
#: fetched from the element's own source and decoded by the Web Audio API at its sample rate.
READ_PAGE = """async () => {
  const audios = [...document.querySelectorAll('audio')];
  // A clip that failed before this ran (a missing file) fires no more events: wait for none.
  await Promise.all(audios.map(a => a.readyState >= 1 || a.error ? null : new Promise(done => {
    a.addEventListener('loadedmetadata', done, {once: true});
    a.addEventListener('error', done, {once: true});
  })));
  const load = src => new Promise((done, fail) => {
    const request = new XMLHttpRequest();
    request.open('GET', src);
    request.responseType = 'arraybuffer';
    request.onload = () => done(request.response);
    request.onerror = () => fail(new Error('cannot read ' + src));
    request.send();
  });
  const clips = [];
  for (const a of audios) {
    const rate = Number(a.dataset.rate);
    const context = new OfflineAudioContext(1, 1, rate);
    const decoded = await context.decodeAudioData(await load(a.currentSrc));
    clips.push({
      src: a.currentSrc, duration: a.duration, error: a.error && a.error.code, kind: a.dataset.kind,
      event: Number(a.dataset.event), samples: Number(a.dataset.samples), rate: rate,
      row: a.closest('tr').cells[0].innerText.trim(),
      decoded: Array.from(decoded.getChannelData(0)),
    });
  }
  return {
    clips: clips,
    images: [...document.images].map(i => [i.currentSrc, i.complete && i.naturalWidth]),
    links: [...document.querySelectorAll('a[href]')].map(a => a.href),
    sources: [...document.querySelectorAll('[src], [href]')].map(e => e.src || e.href),
    tables: [...document.querySelectorAll('table')].map(t =>
      [...t.rows].map(r => [...r.cells].map(c => c.innerText.trim()))),
    captions: [...document.querySelectorAll('table')].map(t =>
      t.caption ? t.caption.innerText.trim() : ''),
  };
}"""


@dataclass
class Page:
    """What the browser found on one page."""

    path: Path
    problems: list[str] = field(default_factory=list)
    clips: list[dict] = field(default_factory=list)
    images: list[list] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)  #: every src and href, resolved
    tables: list[list[list[str]]] = field(default_factory=list)
    captions: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.fail(
            "error: the web report's tests need Chromium: apt-get install chromium", pytrace=False
        )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        # File access from a file:// page lets the test read a player's clip as the page does.
        chromium = playwright.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--allow-file-access-from-files"]
        )
        yield chromium
        chromium.close()


def train_record(root: Path, runs: list[tuple[str, str, int, dict]]) -> Path:
    """A record of one sweep, ``tiny``, of finished real runs (env, method, seed, overrides)."""
    sweep = root / "tiny"
    for env, method, seed, overrides in runs:
        run_dir = sweep / env.replace("/", "-") / method / f"seed{seed}"  # as sweeps name them
        train(
            tiny_config(root, env=env, method=method, seed=seed, run_dir=str(run_dir), **overrides)
        )
    (sweep / "sweep.json").write_text(json.dumps({"name": "tiny", "metric": "mean"}))
    return root


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    """An AEP run (phase 2 from its second rollout) and two random-policy runs on Frostbite,
    one without TensorBoard audio, and a random-policy run on Amidar (a second game, with no
    intrinsic reward); and an unfinished run, which ``--finished`` leaves out."""
    short = {"steps": 128, "env_options": SHORT_EPISODES}
    root = train_record(tmp_path_factory.mktemp("record"), [
        ("Frostbite", "aep", 0, short),
        ("Frostbite", "random", 0, short),
        ("Frostbite", "random", 1, {**short, "tb_audio": False}),
        ("Amidar", "random", 0, short),
    ])  # fmt: skip
    unfinished = root / "tiny" / "Frostbite" / "random" / "seed2"
    train(tiny_config(root, method="random", seed=2, run_dir=str(unfinished), **short))
    (unfinished / DONE_MARKER).unlink()  # as a run still training has none
    return root


def expected_class_clips(env: str) -> dict[int, np.ndarray]:
    """What ``noisy-agents sounds`` should keep of each class to hear: the first 3 clips of each
    class, from the same recording and classes as :func:`analyse`'s (same seed), as 16-bit PCM."""
    recording = record_sounds(env, SOUND_STEPS, SOUND_ENVS)
    _, labels, _ = profile_sounds(recording)
    clips = recording.clips.reshape(labels.size, -1)
    return {
        int(event): np.round(np.clip(clips[labels.ravel() == event][:3], -1, 1) * 32767).astype(
            np.int16
        )
        for event in np.unique(labels)
    }


@pytest.fixture(scope="module")
def sounds(tmp_path_factory) -> tuple[Path, dict[int, np.ndarray]]:
    out = tmp_path_factory.mktemp("sounds") / "frostbite-sounds"
    analyse(["Frostbite"], out, SOUND_STEPS, SOUND_ENVS)
    expected = expected_class_clips("Frostbite")
    for event, pcm in expected.items():  # analyse wrote them: the same samples, as WAV
        for i, clip in enumerate(pcm):
            rate, written = wavfile.read(out / "Frostbite-clips" / f"event_{event:02d}_{i}.wav")
            assert rate == 31_400 and np.array_equal(written, clip)
    return out, expected


@pytest.fixture(scope="module")
def site(record, sounds, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site") / "site"
    argv = ["report", str(record), "--html", str(out), "--finished", "--sounds", str(sounds[0])]
    assert main(argv) == 0
    return out


def visit(browser, path: Path, screenshot: Path) -> Page:
    """Open ``path`` from file://, wait for its clips' metadata, read it and screenshot it."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    found = Page(path)
    page.on("console", lambda m: found.problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)  # fmt: skip
    page.on("pageerror", lambda error: found.problems.append(f"script error: {error}"))
    page.on("requestfailed", lambda r: found.problems.append(f"failed: {r.url} ({r.failure})"))
    page.goto(path.as_uri(), wait_until="load")
    read = page.evaluate(READ_PAGE)
    found.clips, found.images, found.links = read["clips"], read["images"], read["links"]
    found.sources = read["sources"]
    found.tables, found.captions = read["tables"], read["captions"]
    page.screenshot(path=screenshot, full_page=True)
    page.close()
    return found


@pytest.fixture(scope="module")
def pages(site, browser, tmp_path_factory) -> dict[str, Page]:
    """Every page reachable from the index by its links, by path below the site."""
    shots = tmp_path_factory.mktemp("screenshots")
    found: dict[str, Page] = {}
    queue = [site / "index.html"]
    while queue:
        path = queue.pop()
        name = path.relative_to(site).as_posix()
        if name in found:
            continue
        found[name] = visit(browser, path, shots / (name.replace("/", "_") + ".png"))
        for link in found[name].links:
            target = Path(unquote(urlparse(link).path))
            if target.suffix == ".html":
                queue.append(target)
    return found


def file_of(url: str) -> Path:
    assert url.startswith("file://"), url
    return Path(unquote(urlparse(url).path))


def single_clips(page: Page) -> list[dict]:
    """The page's players of one example clip each (not the classes' joined players)."""
    return [clip for clip in page.clips if clip["kind"] == "clip"]


def same_samples(decoded: list[float], pcm: np.ndarray) -> bool:
    """Whether the browser's decoding of a clip is the 16-bit ``pcm``, sample for sample (within
    one step: decoders scale by 2**15 or 2**15 - 1)."""
    return len(decoded) == len(pcm) and np.abs(np.array(decoded) * 32768 - pcm).max() <= 1.0


# --------------------------------------------------------------------------------- tests
def test_every_page_loads_with_its_images_clips_and_links(pages, site):
    assert sorted(pages) == [
        "games/tiny/Amidar/index.html",
        "games/tiny/Frostbite/index.html",
        "index.html",
        "runs/tiny/Amidar/random/seed0/index.html",
        "runs/tiny/Frostbite/aep/seed0/index.html",
        "runs/tiny/Frostbite/random/seed0/index.html",
        "runs/tiny/Frostbite/random/seed1/index.html",
        "sounds/frostbite-sounds/index.html",
    ]  # the unfinished run is not in a --finished report
    for name, page in pages.items():
        assert page.problems == [], name
        assert page.images and all(width > 0 for _, width in page.images), (name, page.images)
        # Every link, image and clip (the favicon aside: none, inline).
        for source in page.sources:
            if source != "data:,":
                assert file_of(source).is_file(), (name, source)
                assert site in file_of(source).parents, (name, source)  # the site holds it
        for clip in page.clips:
            assert clip["error"] is None, (name, clip["src"])
            length = clip["samples"] / clip["rate"]
            assert abs(clip["duration"] - length) <= 1 / clip["rate"], (name, clip["src"])
            assert len(clip["decoded"]) == clip["samples"]
    assert not pages["runs/tiny/Frostbite/random/seed0/index.html"].clips
    aep = pages["runs/tiny/Frostbite/aep/seed0/index.html"].clips
    assert aep and {clip["rate"] for clip in aep} == {31_400}


def test_a_class_row_plays_that_class_clips(pages, record):
    """Each player sits in its class's row, and what the browser decodes from its source is,
    sample for sample, the next of that class's examples that AEP kept (examples.npz)."""
    with np.load(record / "tiny/Frostbite/aep/seed0/events/examples.npz") as examples:
        events, clips = examples["events"], examples["clips"]
    pcm = np.round(np.clip(clips, -1, 1) * 32767)
    played = single_clips(pages["runs/tiny/Frostbite/aep/seed0/index.html"])
    assert {clip["event"] for clip in played} == set(np.unique(events).tolist())
    heard: dict[int, int] = {}
    for clip in played:
        event = clip["event"]
        assert clip["row"] == str(event)
        index = heard.get(event, 0)
        assert same_samples(clip["decoded"], pcm[events == event][index]), (event, index)
        heard[event] = index + 1


def test_the_sound_analysis_page_plays_each_class_clips(pages, sounds):
    _, kept = sounds
    page = pages["sounds/frostbite-sounds/index.html"]
    assert {clip["event"] for clip in single_clips(page)} == set(kept)
    for clip in single_clips(page):
        index = int(re.search(r"_(\d+)\.wav$", clip["src"]).group(1))
        assert clip["row"] == str(clip["event"])
        assert same_samples(clip["decoded"], kept[clip["event"]][index])
    # Its tables: the analysis's own table first, then a row per class of the env.
    profile = json.loads((sounds[0] / "Frostbite.json").read_text())
    assert page.tables[0][1][:2] == ["Frostbite", profile["category"]]
    assert len(page.tables[1]) == 1 + len(profile["classes"])


@pytest.mark.parametrize(
    "name",
    [
        "runs/tiny/Frostbite/aep/seed0/index.html",
        "sounds/frostbite-sounds/index.html",
        "games/tiny/Frostbite/index.html",
    ],
)
def test_each_class_has_one_player_of_its_clips_strung_together(pages, name):
    """One joined player per class, in its row: as the browser decodes it, the class's clips
    in turn with silence between them, each at least once, to at least JOIN_SECONDS; and
    Chromium reports its length (a lone 65 ms clip shows as 0:00 / 0:00)."""
    page = pages[name]
    singles: dict[int, list[np.ndarray]] = {}
    for clip in single_clips(page):
        singles.setdefault(clip["event"], []).append(np.array(clip["decoded"]))
    joined = [clip for clip in page.clips if clip["kind"] == "joined"]
    assert sorted(clip["event"] for clip in joined) == sorted(singles)
    for clip in joined:
        assert clip["row"] == str(clip["event"])
        assert math.isfinite(clip["duration"]) and clip["duration"] > max(0.5, JOIN_SECONDS)
        decoded, clips = np.array(clip["decoded"]), singles[clip["event"]]
        gap = np.zeros(round(JOIN_GAP_SECONDS * clip["rate"]))
        expected, played = [clips[0]], 1
        while sum(map(len, expected)) < len(decoded):
            expected += [gap, clips[played % len(clips)]]
            played += 1
        assert played >= len(clips)
        assert np.array_equal(np.concatenate(expected), decoded)


#: Billiard's sound sources, as its AEP runs name them in ``events/summary.json``.
SOURCE_NAMES = [
    "agent_object_contacts", "object_object_contacts", "agent_cushion_contacts",
    "object_cushion_contacts", "felt_contacts", "none",
]  # fmt: skip
#: As the run page shows them.
SHOWN_SOURCES = ["agent-object", "object-object", "agent-cushion", "object-cushion", "felt", "none"]


def sound_sources(classes: int) -> dict:
    """A ``sound_sources`` entry for ``classes`` event classes, of distinct numbers (a class's
    shares can sum above 1: a step can have several sources)."""
    rng = np.random.default_rng(0)
    shares = (classes, len(SOURCE_NAMES))
    return {
        "names": SOURCE_NAMES,
        "phase_one": {
            "clips": rng.integers(1, 5_000, classes).tolist(),
            "share": rng.random(shares).tolist(),
        },
        "phase_two": {
            "steps": rng.integers(1, 50_000, classes).tolist(),
            "share": rng.random(shares).tolist(),
            "reward_share": rng.dirichlet(np.ones(classes)).tolist(),
            "reward_share_by_source": rng.random(len(SOURCE_NAMES)).tolist(),
        },
    }


@pytest.fixture(scope="module")
def checkout(record, tmp_path_factory) -> Path:
    """The AEP run as a fresh checkout of the committed record has it (``.gitignore`` leaves out
    its checkpoints, TensorBoard files and ``events/examples.npz``), in sweep ``tiny``, with
    sound sources added to its ``events/summary.json``; and in sweep ``old`` as a run from
    before ``events/frames.npz`` has it."""
    root = tmp_path_factory.mktemp("checkout")
    for sweep, left_out in (("tiny", ()), ("old", ("frames.npz",))):
        shutil.copytree(
            record / "tiny" / "Frostbite" / "aep" / "seed0",
            root / sweep / "Frostbite" / "aep" / "seed0",
            ignore=shutil.ignore_patterns("checkpoints", "tb", "examples.npz", *left_out),
        )
        (root / sweep / "sweep.json").write_text(json.dumps({"name": sweep, "metric": "mean"}))
    summary_path = root / "tiny" / "Frostbite" / "aep" / "seed0" / "events" / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary["sound_sources"] = sound_sources(summary["n_events"])
    summary_path.write_text(json.dumps(summary))
    return root


@pytest.fixture(scope="module")
def checkout_pages(checkout, browser, tmp_path_factory) -> dict[str, Page]:
    """The AEP run's page of each sweep in the web report of :func:`checkout`, as Chromium
    shows it."""
    out = tmp_path_factory.mktemp("checkout-site") / "site"
    assert main(["report", str(checkout), "--html", str(out)]) == 0
    return {
        sweep: visit(
            browser,
            out / "runs" / sweep / "Frostbite" / "aep" / "seed0" / "index.html",
            out.parent / f"checkout-{sweep}.png",
        )
        for sweep in ("tiny", "old")
    }


@pytest.fixture(scope="module")
def checkout_page(checkout_pages) -> Page:
    """The page of the run as a fresh checkout has it."""
    return checkout_pages["tiny"]


def test_a_run_from_before_frames_npz_still_has_its_page(checkout_pages):
    """With neither frames file, the page shows no frames, but every class's spectrogram and
    players, and no sound-source table where its summary has none."""
    page = checkout_pages["old"]
    assert page.problems == [] and page.clips
    shown = [file_of(src).name for src, width in page.images if width]
    assert not [name for name in shown if name.startswith("frames_")]
    events = {clip["event"] for clip in page.clips}
    assert {f"spectrogram_{event:02d}.png" for event in events} <= set(shown)
    headers = [table[0][:2] for table in page.tables]
    assert headers[0] == ["class", "frequency"] and ["class", "clips"] not in headers


def test_a_fresh_checkouts_run_page_shows_each_class_frames(checkout, checkout_page, record):
    """With no examples.npz, the page draws each class's frames from the committed
    ``events/frames.npz``: the frames of the steps that made its clips, in their order (as
    examples.npz holds them), side by side."""
    events = checkout / "tiny" / "Frostbite" / "aep" / "seed0" / "events"
    assert not (events / "examples.npz").exists()
    with np.load(events / "frames.npz") as saved:
        frames, labels = saved["frames"], saved["events"]
    with np.load(record / "tiny" / "Frostbite" / "aep" / "seed0" / "events" / "examples.npz") as e:
        all_frames, all_labels = e["frames"], e["events"]
    assert checkout_page.problems == []
    shown = {file_of(src).name: (file_of(src), width) for src, width in checkout_page.images}
    for event in np.unique(all_labels):
        kept = frames[labels == event]
        assert len(kept) == len(list(events.glob(f"clips/event_{event:02d}_*.wav")))
        assert np.array_equal(kept, all_frames[all_labels == event][: len(kept)])
        gap = np.full((kept.shape[1], 2), 255)
        strip = np.hstack([part for frame in kept for part in (frame, gap)][:-1])
        png, width = shown[f"frames_{event:02d}.png"]
        assert width == strip.shape[1]
        # Within a grey level: matplotlib's gray colormap rounds some levels down.
        assert np.abs(np.round(imread(png)[..., 0] * 255) - strip).max() <= 1


def test_a_run_that_lost_its_examples_gets_its_frames_back_from_a_checked_replay(record, tmp_path):
    """``experiments/replay_heard_frames.py`` trains the run's config again and writes the
    run's own ``frames.npz`` back, but only where every clip of the replay is the run's, byte for
    byte: with one clip changed, it writes nothing."""
    original = record / "tiny" / "Frostbite" / "aep" / "seed0"
    run = shutil.copytree(original, tmp_path / "run")
    for lost in ("examples.npz", "frames.npz"):
        (run / "events" / lost).unlink()
    changed = shutil.copytree(run, tmp_path / "changed")
    clip = sorted((changed / "events" / "clips").glob("*.wav"))[0]
    pcm = bytearray(clip.read_bytes())
    pcm[-1] ^= 1
    clip.write_bytes(bytes(pcm))
    done = subprocess.run(
        [sys.executable, str(REPLAY), str(run), str(changed), "--python", sys.executable],
        capture_output=True,
        text=True,
        check=True,
    )
    restored, refused = done.stdout.splitlines()
    assert restored.endswith("clips replayed byte for byte; events/frames.npz written")
    assert refused.endswith("nothing written") and "(1 of " in refused
    with (
        np.load(original / "events" / "frames.npz") as kept,
        np.load(run / "events" / "frames.npz") as replayed,
    ):
        assert np.array_equal(kept["events"], replayed["events"])
        assert np.array_equal(kept["frames"], replayed["frames"])
    assert not (changed / "events" / "frames.npz").exists()


def test_the_sound_source_tables_show_the_summarys_shares(checkout, checkout_page):
    """Per class, its phase-1 clips and the share of them with each source; per class over
    phase 2, its steps, their sources and its share of the reward; the reward by source."""
    summary = checkout / "tiny" / "Frostbite" / "aep" / "seed0" / "events" / "summary.json"
    sources = json.loads(summary.read_text())["sound_sources"]
    one, two = sources["phase_one"], sources["phase_two"]
    tables = {
        tuple(table[0]): (table[1:], caption)
        for table, caption in zip(checkout_page.tables, checkout_page.captions, strict=True)
    }

    def shares(values: list[float]) -> list[str]:
        return [f"{value:.1%}" for value in values]

    rows, caption = tables[("class", "clips", *SHOWN_SOURCES)]
    assert rows == [
        [str(event), f"{clips:,}", *shares(row)]
        for event, (clips, row) in enumerate(zip(one["clips"], one["share"], strict=True))
    ]
    assert "can sum above 100%" in caption
    rows, caption = tables[("class", "steps", *SHOWN_SOURCES, "share of the reward")]
    assert rows == [
        [str(event), f"{steps:,}", *shares(row), *shares([reward])]
        for event, (steps, row, reward) in enumerate(
            zip(two["steps"], two["share"], two["reward_share"], strict=True)
        )
    ]
    assert "can sum above 100%" in caption
    rows, caption = tables[("phase 2's reward", *SHOWN_SOURCES)]
    steps, step_share = np.array(two["steps"]), np.array(two["share"])
    steps_with = (steps[:, None] * step_share).sum(axis=0) / steps.sum()
    per_step = np.array(two["reward_share_by_source"]) / steps_with
    assert rows == [
        ["share", *shares(two["reward_share_by_source"])],
        ["per step", *(f"{value:.2f}x" for value in per_step)],
    ]
    assert "earns more than the average step" in caption


def test_a_malformed_sound_sources_entry_is_a_one_line_error(checkout, tmp_path, capsys):
    root = tmp_path / "checkout"
    shutil.copytree(checkout, root)
    path = root / "tiny" / "Frostbite" / "aep" / "seed0" / "events" / "summary.json"
    summary = json.loads(path.read_text())
    shares = summary["sound_sources"]["phase_two"]["share"]
    summary["sound_sources"]["phase_two"]["share"] = shares[1:]  # a class short
    path.write_text(json.dumps(summary))
    assert main(["report", str(root), "--html", str(tmp_path / "site")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    wanted = f"phase_two.share is {len(shares) - 1} x 6, not {len(shares)} x 6"
    assert len(err) == 1 and err[0].startswith(f"error: {path}: ") and wanted in err[0]
    assert not (tmp_path / "site").exists()


def test_a_summary_that_is_not_json_is_a_one_line_error_that_says_what_to_do(
    checkout, tmp_path, capsys
):
    root = tmp_path / "checkout"
    shutil.copytree(checkout, root)
    path = root / "tiny" / "Frostbite" / "aep" / "seed0" / "events" / "summary.json"
    path.write_text(path.read_text()[:40])  # cut off mid-write
    for report in (["--out", str(tmp_path / "report.md")], ["--html", str(tmp_path / "site")]):
        assert main(["report", str(root), *report]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: {path} is not valid JSON (")
        assert err[0].endswith("restore it with git, or delete it")
    assert not (tmp_path / "report.md").exists() and not (tmp_path / "site").exists()


def markdown_tables(text: str) -> list[list[list[str]]]:
    """The cells of every table of a markdown report, bold marks dropped."""
    tables: list[list[list[str]]] = []
    rows: list[list[str]] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            if not re.fullmatch(r"\|(?:-+:?\|)+", line):
                rows.append([cell.strip().replace("**", "") for cell in line[1:-1].split("|")])
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def test_the_index_shows_the_markdown_reports_tables_and_numbers(pages, record, site, tmp_path):
    markdown = write_report(record, tmp_path / "report.md", finished_only=True).read_text()
    assert (site / "report.md").read_text() == markdown
    tables = markdown_tables(markdown)
    assert any(re.search(r"\d\.\d+ \[", c) for t in tables for row in t for c in row)  # intervals
    index = pages["index.html"]
    assert index.tables[: len(tables)] == tables
    # Then the games' table and the runs' table, linking each game's and run's page.
    assert index.tables[len(tables)] == [["sweep", "games"], ["tiny", "Amidar · Frostbite"]]
    assert index.tables[len(tables) + 1][1:] == [
        ["tiny", "Amidar", "random", "seed0"],
        ["tiny", "Frostbite", "aep", "seed0 ♪"],
        ["tiny", "Frostbite", "random", "seed0 seed1"],
    ]
    for page in ("games/tiny/Amidar", "games/tiny/Frostbite", "runs/tiny/Amidar/random/seed0"):
        assert (site / page / "index.html").as_uri() in index.links


def game_section(markdown: str, env: str) -> str:
    """The markdown report's section on ``env`` in a record of one sweep: from its heading
    (``### <env>``) to the next heading at that level or above."""
    lines = markdown.splitlines()
    start = lines.index(f"### {env}") + 1
    end = next(i for i in range(start, len(lines)) if re.match(r"#{1,3} ", lines[i]))
    return "\n".join(lines[start:end])


@pytest.mark.parametrize("env", ["Frostbite", "Amidar"])
def test_a_game_page_shows_its_arms_curves_tables_and_runs(pages, record, site, env, tmp_path):
    """Its curves are the report's plots of the game's runs alone, in the sweep's colours (no
    intrinsic-reward plot where no arm has one: Amidar's random runs); its tables are the
    report's section on the game, cell for cell; it links each of the game's runs."""
    page = pages[f"games/tiny/{env}/index.html"]
    runs = load_runs([record / "tiny"], finished_only=True)
    game = [run for run in runs if run.config.env == env]
    kinds = {"curves.png": "auto", "intrinsic.png": "intrinsic"}
    if env == "Amidar":
        del kinds["intrinsic.png"]
    # The page's own images (the others are the run pages' figures of its classes).
    shown = [file_of(src) for src, _ in page.images if file_of(src).parent == page.path.parent]
    assert [png.name for png in shown] == list(kinds)
    for png, kind in zip(shown, kinds.values(), strict=True):
        drawn = plot_loaded_runs(game, tmp_path / png.name, kind, method_colours(runs))
        assert np.array_equal(imread(png), imread(drawn)), (env, kind)
    tables = markdown_tables(game_section((site / "report.md").read_text(), env))
    assert tables and page.tables[: len(tables)] == tables
    if env == "Frostbite":  # the scores with their intervals, then AEP against the others
        assert re.search(r"\d\.\d+ \[", tables[0][2][1]) and tables[0][2][0] == "random"
        assert tables[1][0][:2] == ["X", "P(aep > X), end [95% CI]"]
    assert page.tables[len(tables)][0] == ["method", "runs"]
    run_pages = {site / "runs" / run.path.relative_to(record) / "index.html" for run in game}
    assert {file_of(link) for link in page.links if "/runs/" in link} == run_pages


def test_a_game_page_plays_its_aep_run_classes_from_the_run_page(pages, site):
    """The game page's players and class figures are the AEP run page's own files, linked: the
    game pages add only their curves to the site."""
    game = pages["games/tiny/Frostbite/index.html"]
    run = pages["runs/tiny/Frostbite/aep/seed0/index.html"]
    assert game.clips and [c["src"] for c in game.clips] == [c["src"] for c in run.clips]
    figures = [src for src, _ in run.images if "/classes/" in src]
    assert figures and [src for src, _ in game.images if "/classes/" in src] == figures
    assert sorted(p.relative_to(site).as_posix() for p in (site / "games").rglob("*.*")) == [
        "games/tiny/Amidar/curves.png",
        "games/tiny/Amidar/index.html",
        "games/tiny/Frostbite/curves.png",
        "games/tiny/Frostbite/index.html",
        "games/tiny/Frostbite/intrinsic.png",
    ]


def test_tensorboard_hears_the_rollouts_and_the_event_classes(record):
    run = record / "tiny" / "Frostbite"
    audio = EventAccumulator(str(run / "aep" / "seed0" / "tb"), size_guidance={"audio": 0})
    audio.Reload()
    clips = sorted(p.stem for p in (run / "aep" / "seed0" / "events" / "clips").glob("*.wav"))
    assert sorted(audio.Tags()["audio"]) == sorted(
        [f"events/{name}" for name in clips] + [f"heard/top_intrinsic_{i}" for i in range(3)]
    )
    heard = audio.Audio("heard/top_intrinsic_0")[-1]
    assert (heard.sample_rate, heard.length_frames, heard.step) == (31_400, 2048, 128)
    for seed, tags in ((0, 3), (1, 0)):  # seed 1 trained with --no-tb-audio
        quiet = EventAccumulator(str(run / "random" / f"seed{seed}" / "tb"))
        quiet.Reload()
        assert len(quiet.Tags()["audio"]) == tags


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "report writes --out F.md, --html DIR or both"),
        (["--out", "r.md", "--sounds", "s"], "--sounds adds pages to the web report"),
        (["--html", "site", "--sounds", "."], "is not a 'noisy-agents sounds' output"),
    ],
)
def test_report_errors_are_one_line(argv, message, record, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report", str(record), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert not (tmp_path / "site").exists()


@pytest.mark.slow
def test_billiard_and_doom_pages_play_at_their_own_sample_rates(browser, tmp_path):
    # Billiard's collisions are rare under a fresh policy: phase 1 needs more steps to hear two.
    billiard = {"collect_steps": 512, "encoder_dim": 32, "hidden_dim": 32}
    root = train_record(tmp_path / "record", [
        ("Billiard", "aep", 0, {"steps": 640, "reward_options": billiard}),
        ("Doom/DefendTheCenter", "aep", 0, {"steps": 128, "vectorization": "sync"}),
    ])  # fmt: skip
    assert main(["report", str(root), "--html", str(tmp_path / "site")]) == 0
    for env, rate in (("Billiard", 44_100), ("Doom-DefendTheCenter", 22_050)):
        run = Path("tiny") / env / "aep" / "seed0"
        with np.load(root / run / "events" / "examples.npz") as saved:
            samples = saved["clips"].shape[1]
        page = visit(
            browser, tmp_path / "site" / "runs" / run / "index.html", tmp_path / f"{env}.png"
        )
        assert page.problems == [] and page.clips
        for clip in page.clips:
            assert clip["error"] is None and clip["rate"] == rate
        for clip in single_clips(page):  # the joined players' length is tested above
            assert abs(clip["duration"] - samples / rate) <= 1 / rate
