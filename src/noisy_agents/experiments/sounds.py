"""What an env's sounds mean, measured from rollouts: the paper's Table 1 from data.

For each env, :func:`record_sounds` plays a policy (uniform random, or a trained run's) and keeps
every step's clip, action, reward, life loss and episode end; :func:`profile_sounds` measures

- **how much sound**: the fraction of steps whose level is above the texture features' gate
  (-45 dBFS re a full-scale sine), onsets per second (a new sound: a rise of 6 dB or more to
  above the gate, or a change of sound larger than :data:`CHANGE_DISTANCE` in AEP's feature
  space), and the mean length of a sounding stretch (a looping background track lasts seconds,
  a discrete event a few steps);
- **what causes it**: the *event share*, the fraction of onsets that come with a reward, a life
  loss or an episode end (in that step or the next) beyond what chance gives, and the *action
  information*, the mutual information between the action and an onset beyond a permutation
  null, as a fraction of the onset's entropy;
- **AEP's event classes** on the same clips (phase 1's online clustering and K-means, the code AEP
  runs), each class's frequency, what it co-occurs with, and how well it is separated from the
  others;
- a **category** (:func:`categorise` documents the rules).

``noisy-agents sounds ENV...`` writes a markdown table, a CSV, and per env a JSON of the numbers,
a figure (level over time with reward, life-loss and action marks; the classes' co-occurrence
bars) and the classes' gallery.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium.vector import VectorEnv  # noqa: E402

from noisy_agents.atomic import replaced_directory  # noqa: E402
from noisy_agents.audio import make_sound_features  # noqa: E402
from noisy_agents.audio.wav import write_wav  # noqa: E402
from noisy_agents.envs import make  # noqa: E402
from noisy_agents.errors import UserError  # noqa: E402
from noisy_agents.gallery import draw_gallery  # noqa: E402
from noisy_agents.intrinsic.actors import Actor, UniformActor  # noqa: E402
from noisy_agents.intrinsic.recorder import TransitionRecorder  # noqa: E402
from noisy_agents.rewards.aep.clusters import OnlineSoundClusters  # noqa: E402
from noisy_agents.rewards.aep.method import AEPOptions  # noqa: E402
from noisy_agents.rewards.aep.targets import (  # noqa: E402
    CLIPS_PER_EVENT,
    event_classes,
    nearest_event,
)

#: The texture features' level gate (``SoundTextures.gate_db``): quieter clips count as silence.
GATE_DB = -45.0
#: A rise of this many dB to above the gate starts a sound.
ONSET_RISE_DB = 6.0
#: So does a change of sound this large in AEP's feature space, where two independent clips lie
#: sqrt(2) apart on average: a sound that starts over a continuous one (FishingDerby's tone).
CHANGE_DISTANCE = 2.0
#: Onset share and action information below these are noise at the default budget (a random
#: policy's 4,096 steps: the permutation null's spread is about 0.01-0.02 on the 20 games).
EVENT_SHARE_MIN = 0.15
ACTION_INFORMATION_MIN = 0.03
#: Sound in more than this fraction of steps, in stretches of seconds, is a background track.
BACKGROUND_FRACTION = 0.5
BACKGROUND_STRETCH_SECONDS = 1.0
#: Below this fraction of sounding steps an env is silent.
SILENT_FRACTION = 0.02
CATEGORIES = ("event-driven", "action-driven", "background", "silent")
#: AEP's defaults, so that the classes here are the ones AEP would define.
AEP_DEFAULTS = AEPOptions()
NOVELTY_THRESHOLD = AEP_DEFAULTS.novelty_threshold
MAX_CLUSTERS = AEP_DEFAULTS.max_clusters
MAX_EVENTS = AEP_DEFAULTS.max_events
EXAMPLES_PER_CLASS = 4
#: Clips of each class kept to hear (``<env>-clips/``), as many as AEP keeps of its own.
CLIPS_PER_CLASS = CLIPS_PER_EVENT
# The table every analysis writes, by which an earlier analysis's folder is known.
TABLE = "sounds.md"


@dataclass
class SoundRecording:
    """One env's rollout, time-major ``(T, E)``; ``frames`` are the last frame of each step's
    next observation, for the gallery."""

    env: str
    sample_rate: int
    step_seconds: float
    num_actions: int
    clips: np.ndarray  #: float32 ``(T, E, n)``
    frames: np.ndarray  #: uint8 ``(T, E, H, W)``
    actions: np.ndarray  #: int ``(T, E)``
    rewards: np.ndarray  #: float ``(T, E)``
    life_lost: np.ndarray  #: bool ``(T, E)``
    episode_ends: np.ndarray  #: bool ``(T, E)``


@dataclass
class SoundClass:
    """One of AEP's event classes in a recording."""

    index: int
    frequency: float  #: fraction of steps whose clip is of this class
    level_db: float  #: median level of its clips
    reward_lift: float  #: P(class | reward in this step or the last) / P(class)
    life_loss_lift: float  #: the same for a life loss or an episode end
    top_action: int  #: the action after which the class is most frequent
    top_action_lift: float  #: P(class | top action) / P(class)
    nearest_distance: float  #: distance to the nearest other centre (AEP's feature space)
    spread: float  #: RMS distance of its clips to its centre
    separation: float  #: nearest_distance / (own spread + the nearest class's spread)


@dataclass
class SoundProfile:
    """The numbers behind an env's category."""

    env: str
    policy: str
    steps: int
    sound_fraction: float
    onset_rate: float  #: onsets per second of game time
    stretch_seconds: float  #: mean length of a stretch of sounding steps
    reward_steps: int
    life_loss_steps: int
    event_share: float
    action_information: float
    action_information_null: float  #: the permutation null's spread (std), for scale
    online_clusters: int
    silhouette_classes: int  #: K that the silhouette criterion picks (``event_count``)
    classes: list[SoundClass] = field(default_factory=list)
    category: str = ""
    reason: str = ""

    @property
    def overlapping_classes(self) -> int:
        """Classes closer to their nearest neighbour than their two spreads reach."""
        return sum(c.separation < 1.0 for c in self.classes)

    def row(self) -> dict[str, object]:
        """The CSV row: every number but the per-class ones."""
        values = {k: v for k, v in asdict(self).items() if k != "classes"}
        separations = [c.separation for c in self.classes]
        values["n_classes"] = len(self.classes)
        values["overlapping_classes"] = self.overlapping_classes
        values["median_separation"] = float(np.median(separations)) if separations else math.nan
        return values


def record_sounds(
    env: str,
    steps: int = 4096,
    num_envs: int = 8,
    seed: int = 0,
    policy_dir: str | Path | None = None,
) -> SoundRecording:
    """Play ``steps`` agent steps (over all envs) of ``env`` with a uniform random policy, or
    with the stochastic policy of the run in ``policy_dir``."""
    if steps < num_envs:
        raise UserError(f"--steps must be at least the number of envs ({num_envs}), got {steps}")
    return record_vector_env(make(env, num_envs=num_envs, seed=seed), env, steps, seed, policy_dir)


def record_vector_env(
    envs: VectorEnv,
    name: str,
    steps: int,
    seed: int = 0,
    policy_dir: str | Path | None = None,
) -> SoundRecording:
    """:func:`record_sounds` of any vector env that hears as :func:`noisy_agents.envs.make`'s
    (``image`` and ``sound`` observations, autoreset SAME_STEP); it is closed after."""
    num_envs = envs.num_envs
    num_actions = int(envs.single_action_space.n)
    env = name
    if policy_dir is None:
        actor: Actor = UniformActor(num_actions, np.random.default_rng(seed))
    else:
        from noisy_agents.evaluation import load_actor
        from noisy_agents.runs import RunDirectory

        # As `evaluate` plays the run (uniform actions for the random-policy reference).
        actor = load_actor(RunDirectory.open(policy_dir), env, num_actions, seed)
    length = steps // num_envs
    obs, info = envs.reset()
    recorder = TransitionRecorder.for_env(envs)
    recorder.start(obs)
    sample_rate = int(envs.metadata["sound_sample_rate"])
    n_samples = obs["sound"].shape[1]
    clips = np.zeros((length, num_envs, n_samples), dtype=np.float32)
    frames = np.zeros((length, num_envs, *obs["image"].shape[2:]), dtype=np.uint8)
    actions = np.zeros((length, num_envs), dtype=np.int64)
    rewards = np.zeros((length, num_envs))
    life_lost = np.zeros((length, num_envs), dtype=bool)
    episode_ends = np.zeros((length, num_envs), dtype=bool)
    lives = np.asarray(info.get("lives", np.zeros(num_envs)))
    for t in range(length):
        action = actor.act(torch.from_numpy(obs["image"])).actions.numpy()
        obs, reward, terminated, truncated, info = envs.step(action)
        step = recorder.record(action, obs, terminated, truncated, info)
        clips[t], frames[t] = step.sounds.numpy(), step.next_observations[:, -1].numpy()
        ended = terminated | truncated
        actions[t], rewards[t], episode_ends[t] = action, reward, ended
        if "lives" in info:
            now = np.asarray(info["lives"])
            life_lost[t] = (now < lives) & ~ended
            lives = now
    envs.close()
    return SoundRecording(
        env=env,
        sample_rate=sample_rate,
        step_seconds=float(envs.metadata.get("sound_clip_seconds", n_samples / sample_rate)),
        num_actions=num_actions,
        clips=clips,
        frames=frames,
        actions=actions,
        rewards=rewards,
        life_lost=life_lost,
        episode_ends=episode_ends,
    )


def level_db(clips: np.ndarray) -> np.ndarray:
    """Each clip's RMS level in dB re a full-scale sine (a full-scale sine reads 0)."""
    return 10.0 * np.log10(2.0 * np.mean(np.square(clips, dtype=np.float64), axis=-1) + 1e-12)


def onsets(levels: np.ndarray, features: np.ndarray, episode_ends: np.ndarray) -> np.ndarray:
    """``(T, E)``: a sound starts. The clip rises by :data:`ONSET_RISE_DB` or more to above the
    gate, or it is above the gate and its ``features`` ``(T, E, dim)`` (AEP's space) lie more than
    :data:`CHANGE_DISTANCE` from the previous clip's. The step before a recording or after an
    episode end counts as silence."""
    floor = GATE_DB - ONSET_RISE_DB
    before = np.vstack([np.full((1, levels.shape[1]), floor), levels[:-1]])
    before[1:][episode_ends[:-1]] = floor
    sounding = levels > GATE_DB
    rise = sounding & (levels - np.maximum(before, floor) >= ONSET_RISE_DB)
    change = np.zeros_like(sounding)
    change[1:] = np.linalg.norm(features[1:] - features[:-1], axis=-1) > CHANGE_DISTANCE
    change[1:][episode_ends[:-1]] = False
    return rise | (sounding & change)


def _within_next(marks: np.ndarray) -> np.ndarray:
    """``(T, E)``: a mark in this step or the one before."""
    shifted = np.vstack([np.zeros((1, marks.shape[1]), dtype=bool), marks[:-1]])
    return marks | shifted


def _mutual_information(actions: np.ndarray, flags: np.ndarray, num_actions: int) -> float:
    """I(action; flag) in bits, from counts."""
    joint = np.zeros((num_actions, 2))
    np.add.at(joint, (actions, flags.astype(int)), 1.0)
    joint /= joint.sum()
    outer = joint.sum(1, keepdims=True) @ joint.sum(0, keepdims=True)
    nonzero = joint > 0
    return float((joint[nonzero] * np.log2(joint[nonzero] / outer[nonzero])).sum())


def _action_information(
    actions: np.ndarray, onset: np.ndarray, recording: SoundRecording, seed: int
) -> tuple[float, float]:
    """I(action; onset) beyond the mean of 20 permutations, as a fraction of the onset's
    entropy; and the permutations' spread on that scale."""
    actions, onset = actions.ravel(), onset.ravel()
    mi = _mutual_information(actions, onset, recording.num_actions)
    rng = np.random.default_rng(seed)
    null = [
        _mutual_information(actions, rng.permutation(onset), recording.num_actions)
        for _ in range(20)
    ]
    entropy = max(_entropy(float(onset.mean())), 1e-12)
    return float((mi - np.mean(null)) / entropy), float(np.std(null) / entropy)


def _entropy(p: float) -> float:
    return 0.0 if p in (0.0, 1.0) else float(-p * math.log2(p) - (1 - p) * math.log2(1 - p))


def _lift(members: np.ndarray, condition: np.ndarray) -> float:
    if not condition.any() or not members.any():
        return math.nan
    return float(members[condition].mean() / members.mean())


def profile_sounds(
    recording: SoundRecording, policy: str = "random", seed: int = 0
) -> tuple[SoundProfile, np.ndarray, np.ndarray]:
    """The env's numbers and category; also each step's class label ``(T, E)`` and the class
    centres (AEP's feature space)."""
    levels = level_db(recording.clips)
    sounding = levels > GATE_DB
    features, online = _feature_space(recording, seed)
    onset = onsets(levels, features, recording.episode_ends)
    steps = sounding.size

    # Stretches of sound, per env along time.
    runs, current = [], np.zeros(sounding.shape[1], dtype=int)
    for t in range(sounding.shape[0]):
        ended = (~sounding[t] | recording.episode_ends[t]) & (current > 0)
        runs.extend(current[ended].tolist())
        current = np.where(sounding[t] & ~recording.episode_ends[t], current + 1, 0)
    runs.extend(current[current > 0].tolist())
    stretch = float(np.mean(runs)) * recording.step_seconds if runs else 0.0

    # Onsets against events: the share beyond chance.
    rewarded = recording.rewards != 0
    ends = recording.life_lost | recording.episode_ends
    near_event = _within_next(rewarded | ends)
    chance = near_event.mean()
    share = onset[near_event].sum() / max(onset.sum(), 1)
    event_share = float((share - chance) / (1 - chance)) if chance < 1 else 0.0

    # Onsets against actions: an action's sound starts in its own step's clip or the next.
    action_information, null_spread = max(
        _action_information(recording.actions[: len(onset) - lag], onset[lag:], recording, seed)
        for lag in (0, 1)
    )

    labels, centres, classes = _event_classes(
        recording, features, online, levels, rewarded, ends, seed
    )
    profile = SoundProfile(
        env=recording.env,
        policy=policy,
        steps=steps,
        sound_fraction=float(sounding.mean()),
        onset_rate=float(onset.mean() / recording.step_seconds),
        stretch_seconds=stretch,
        reward_steps=int(rewarded.sum()),
        life_loss_steps=int(ends.sum()),
        event_share=event_share,
        action_information=action_information,
        action_information_null=null_spread,
        online_clusters=online,
        silhouette_classes=len(
            event_classes(features.reshape(steps, -1), online, MAX_EVENTS, seed, "silhouette")
        ),
        classes=classes,
    )
    profile.category, profile.reason = categorise(profile)
    return profile, labels, centres


def _feature_space(recording: SoundRecording, seed: int) -> tuple[np.ndarray, int]:
    """Every clip's sound textures in AEP's family-weighted space after phase 1's online
    clustering of them (in the order they were heard), ``(T, E, dim)``, and the number of
    online clusters it opened."""
    T, E = recording.actions.shape
    extractor = make_sound_features("textures", recording.sample_rate)
    features = extractor(recording.clips.reshape(T * E, -1))
    clusters = OnlineSoundClusters(
        list(extractor.feature_names), NOVELTY_THRESHOLD, MAX_CLUSTERS, T * E, seed
    )
    clusters.observe(features)
    standardised = clusters.space.standardise(torch.from_numpy(features))
    return standardised.numpy().reshape(T, E, -1), len(clusters.centres)


def _event_classes(
    recording: SoundRecording,
    features: np.ndarray,
    online_clusters: int,
    levels: np.ndarray,
    rewarded: np.ndarray,
    ends: np.ndarray,
    seed: int,
) -> tuple[np.ndarray, np.ndarray, list[SoundClass]]:
    """AEP's K-means classes of the clips, and each class's numbers."""
    T, E = recording.actions.shape
    standardised = features.reshape(T * E, -1)
    centres = event_classes(standardised, online_clusters, MAX_EVENTS, seed)
    clips, centre_rows = torch.from_numpy(standardised), torch.from_numpy(centres)
    labels = nearest_event(clips, centre_rows).numpy()
    distances = torch.cdist(clips, centre_rows).numpy()
    spreads = np.array(
        [
            np.sqrt(np.mean(distances[labels == k, k] ** 2)) if (labels == k).any() else 0.0
            for k in range(len(centres))
        ]
    )
    between = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    np.fill_diagonal(between, np.inf)
    flat_labels = labels.reshape(T, E)
    near_reward, near_end = _within_next(rewarded), _within_next(ends)
    classes = []
    for k in range(len(centres)):
        members = flat_labels == k
        by_action = [_lift(members, recording.actions == a) for a in range(recording.num_actions)]
        top = int(np.nanargmax(by_action)) if np.isfinite(by_action).any() else 0
        nearest = int(between[k].argmin()) if len(centres) > 1 else k
        gap = float(between[k, nearest]) if len(centres) > 1 else math.inf
        classes.append(
            SoundClass(
                index=k,
                frequency=float(members.mean()),
                level_db=float(np.median(levels[members])) if members.any() else math.nan,
                reward_lift=_lift(members, near_reward),
                life_loss_lift=_lift(members, near_end),
                top_action=top,
                top_action_lift=float(by_action[top]),
                nearest_distance=gap,
                spread=float(spreads[k]),
                separation=float(gap / max(spreads[k] + spreads[nearest], 1e-12)),
            )
        )
    return flat_labels, centres, classes


def categorise(profile: SoundProfile) -> tuple[str, str]:
    """The dominant kind of sound, and the numbers that decided it.

    1. **silent**: sound in fewer than :data:`SILENT_FRACTION` of the steps.
    2. **event-driven**: onsets come with rewards, life losses or episode ends well beyond chance
       (event share >= :data:`EVENT_SHARE_MIN`), and more so than with actions (event share >=
       action information). The paper's "emitted when agents achieve a specific condition".
    3. **action-driven**: the action tells whether a sound starts (action information >=
       :data:`ACTION_INFORMATION_MIN`). The paper's "emitted when agents implement a specific
       action".
    4. **background**: neither, whatever plays; the paper's "background noise/music". When sound
       fills over :data:`BACKGROUND_FRACTION` of the steps in stretches of over
       :data:`BACKGROUND_STRETCH_SECONDS`, it is a track; otherwise sporadic unexplained sounds.

    Both measures are fractions (of onsets, of the onset's entropy), so they compare across
    games whatever their loudness. Thresholds sit above what a random policy's 4,096 steps give
    by chance (see :data:`EVENT_SHARE_MIN`).
    """
    numbers = (
        f"sound {profile.sound_fraction:.0%} of steps, event share {profile.event_share:.2f}, "
        f"action information {profile.action_information:.3f}"
    )
    if profile.sound_fraction < SILENT_FRACTION:
        return "silent", numbers
    if profile.event_share >= EVENT_SHARE_MIN and profile.event_share >= (
        profile.action_information
    ):
        return "event-driven", numbers
    if profile.action_information >= ACTION_INFORMATION_MIN:
        return "action-driven", numbers
    if profile.event_share >= EVENT_SHARE_MIN:
        return "event-driven", numbers
    track = (
        profile.sound_fraction > BACKGROUND_FRACTION
        and profile.stretch_seconds > BACKGROUND_STRETCH_SECONDS
    )
    return "background", numbers + ("; a continuous track" if track else "; sporadic")


# ------------------------------------------------------------------------------- outputs
def draw_profile(
    recording: SoundRecording, profile: SoundProfile, labels: np.ndarray, out: Path
) -> Path:
    """Level over time of env 0 (rewards, life losses and actions marked) and the classes'
    frequencies and co-occurrence lifts."""
    levels = level_db(recording.clips)[:, 0]
    seconds = np.arange(len(levels)) * recording.step_seconds
    figure, (timeline, bars) = plt.subplots(2, 1, figsize=(10, 6.5))
    timeline.plot(seconds, levels, lw=0.8, color="black", label="level (dB)")
    timeline.axhline(GATE_DB, color="grey", ls=":", lw=0.8, label="gate")
    low = GATE_DB - 15
    timeline.scatter(
        seconds,
        np.full(len(seconds), low - 4),
        c=recording.actions[:, 0],
        cmap="tab20",
        s=4,
        marker="|",
        label="action",
    )
    for t in np.flatnonzero(recording.rewards[:, 0] != 0):
        timeline.axvline(seconds[t], color="tab:green", lw=0.8, alpha=0.7)
    for t in np.flatnonzero(recording.life_lost[:, 0] | recording.episode_ends[:, 0]):
        timeline.axvline(seconds[t], color="tab:red", lw=1.2, alpha=0.8)
    timeline.set_ylim(low - 8, 5)
    timeline.set_xlabel("game time (s), env 0; green: reward, red: life lost or episode end")
    timeline.set_ylabel("dB re full-scale sine")
    timeline.legend(loc="upper right", fontsize=7)
    timeline.set_title(
        f"{profile.env}: {profile.category} ({profile.reason})", fontsize=9, loc="left"
    )

    order = np.argsort([-c.frequency for c in profile.classes])
    x = np.arange(len(order))
    width = 0.27
    frequency = [profile.classes[k].frequency for k in order]
    reward = [np.nan_to_num(profile.classes[k].reward_lift) for k in order]
    ends = [np.nan_to_num(profile.classes[k].life_loss_lift) for k in order]
    action = [profile.classes[k].top_action_lift for k in order]
    bars.bar(x - width, frequency, width, label="frequency", color="grey")
    lifts = bars.twinx()
    lifts.bar(x, reward, width, label="lift: reward", color="tab:green")
    lifts.bar(x + width, ends, width, label="lift: life loss / end", color="tab:red")
    lifts.plot(x, action, "k^", ms=5, label="lift: top action")
    lifts.axhline(1.0, color="grey", ls=":", lw=0.8)
    bars.set_xticks(x, [f"{order[i]}" for i in range(len(order))])
    bars.set_xlabel("AEP event class (most frequent first)")
    bars.set_ylabel("fraction of steps")
    lifts.set_ylabel("co-occurrence lift (1 = chance)")
    handles = bars.get_legend_handles_labels()[0] + lifts.get_legend_handles_labels()[0]
    bars.legend(handles=handles, fontsize=7, loc="upper right")
    figure.tight_layout()
    figure.savefig(out, dpi=90)
    plt.close(figure)
    return out


def draw_class_gallery(recording: SoundRecording, labels: np.ndarray, out: Path) -> Path:
    """Frames and a spectrogram per class (the event gallery of a run)."""
    frames, clips, events = [], [], []
    flat = labels.ravel()
    all_frames = recording.frames.reshape(flat.size, *recording.frames.shape[2:])
    all_clips = recording.clips.reshape(flat.size, -1)
    for k in np.unique(flat):
        for index in np.flatnonzero(flat == k)[:EXAMPLES_PER_CLASS]:
            frames.append(all_frames[index])
            clips.append(all_clips[index])
            events.append(k)
    return draw_gallery(
        np.stack(frames),
        np.stack(clips),
        np.array(events),
        recording.sample_rate,
        f"AEP's event classes in {recording.env} (random policy)",
        out,
    )


def write_class_clips(recording: SoundRecording, labels: np.ndarray, out: Path) -> Path:
    """The first :data:`CLIPS_PER_CLASS` clips of each class as 16-bit WAV files
    ``out/event_<class>_<i>.wav`` at the env's sample rate, as AEP keeps a run's
    (``events/clips/``); the web report plays them."""
    out.mkdir(parents=True, exist_ok=True)
    flat = labels.ravel()
    clips = recording.clips.reshape(flat.size, -1)
    for k in np.unique(flat):
        for i, index in enumerate(np.flatnonzero(flat == k)[:CLIPS_PER_CLASS]):
            write_wav(out / f"event_{k:02d}_{i}.wav", clips[index], recording.sample_rate)
    return out


def markdown_table(profiles: list[SoundProfile]) -> str:
    """One row per env: the category and the numbers behind it."""
    lines = [
        "| env | category | sound | onsets/s | stretch (s) | event share | action info "
        "| rewards | life losses | clusters | classes | overlapping | silhouette K |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in profiles:
        lines.append(
            f"| {p.env} | {p.category} | {p.sound_fraction:.0%} | {p.onset_rate:.2f} "
            f"| {p.stretch_seconds:.2f} | {p.event_share:.2f} | {p.action_information:.3f} "
            f"| {p.reward_steps} | {p.life_loss_steps} | {p.online_clusters} "
            f"| {len(p.classes)} | {p.overlapping_classes} | {p.silhouette_classes} |"
        )
    return "\n".join(lines) + "\n"


def analyse(
    envs: list[str],
    out_dir: str | Path,
    steps: int = 4096,
    num_envs: int = 8,
    seed: int = 0,
    policy_dir: str | Path | None = None,
) -> list[SoundProfile]:
    """Record, profile and draw every env; writes ``sounds.md``, ``sounds.csv`` and per env
    ``<env>.json``, ``<env>.png``, ``<env>-classes.png`` and ``<env>-clips/`` under ``out_dir``,
    which they replace whole (:func:`~noisy_agents.atomic.replaced_directory`): files of an
    earlier analysis of other envs do not stay beside them."""
    policy = "random" if policy_dir is None else str(policy_dir)
    profiles = []
    with replaced_directory(out_dir, "the sound analysis", TABLE) as out:
        for env in envs:
            recording = record_sounds(env, steps, num_envs, seed, policy_dir)
            profile, labels, _ = profile_sounds(recording, policy, seed)
            name = env.replace("/", "_")
            (out / f"{name}.json").write_text(json.dumps(asdict(profile), indent=2) + "\n")
            draw_profile(recording, profile, labels, out / f"{name}.png")
            draw_class_gallery(recording, labels, out / f"{name}-classes.png")
            write_class_clips(recording, labels, out / f"{name}-clips")
            profiles.append(profile)
        (out / TABLE).write_text(markdown_table(profiles))
        rows = [p.row() for p in profiles]
        with open(out / "sounds.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return profiles
