"""Auditory Event Prediction (the paper's method) and its two ablations that change phase 1.

Phase 1 (sound clustering): each new clip's sound textures, standardised by running statistics
(:class:`SoundFeatureSpace`), are compared with online cluster centres; the reward is the distance
to the nearest one (``min_i ||phi - c_i||``).
A clip farther than ``novelty_threshold`` from every centre opens a new cluster, otherwise it
moves its nearest centre. Phase 1 ends after ``collect_steps`` (whole rollouts: 10,240 clips at
the defaults), or, if ``patience_steps`` is set, once the number of clusters has not grown for
that long; K-means (k-means++) on the collected features then defines the event classes. A
phase 1 that heard fewer than two distinct sounds stops the run (:class:`DeafPhaseError`):
its event classes would be one, and the reward zero for the rest of the run.

Phase 2 (event prediction): a 3-layer CNN encoder of the image and a 2-layer MLP over
[encoding, one-hot action] predict the event class of the clip the step produces; the reward is
the cross-entropy of the observed class, computed before the network trains on the rollout.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from scipy.io import wavfile
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from torch import nn
from typing_extensions import override

from noisy_agents.audio import SOUND_FEATURES
from noisy_agents.errors import UserError
from noisy_agents.nn import FRAME_DTYPES, ConvEncoder, RunningStandardizer, autocast
from noisy_agents.rewards.base import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.rewards.options import NetworkOptions, option
from noisy_agents.rewards.registry import register
from noisy_agents.rewards.sound import BatchSoundFeatures

COLLECT, PREDICT = 1, 2


class DeafPhaseError(UserError):
    """Phase 1 heard fewer than two distinct sounds: no event classes to predict."""


EXAMPLES_PER_EVENT = 6
#: Example clips per event class kept as WAV files (``events/clips/``), small enough to commit
#: with a run (16-bit PCM: about 4 KB a clip) and to play in any browser.
CLIPS_PER_EVENT = 3
#: Half the widths of the policy's torso: a third of its cost, so AEP trains at >= 0.85 x PPO's
#: speed (docs/aep.md has the measurements).
ENCODER_CHANNELS = (16, 32, 32)


class EventClassifier(nn.Module):
    """Image encoder + 2-layer MLP over [encoding, one-hot action] -> event-class logits."""

    def __init__(
        self,
        in_channels: int,
        num_actions: int,
        num_events: int,
        encoder_dim: int,
        hidden_dim: int,
        encoder_channels: tuple[int, int, int] = ENCODER_CHANNELS,
    ) -> None:
        super().__init__()
        self.num_actions = num_actions
        self.encoder = ConvEncoder(in_channels, encoder_dim, channels=tuple(encoder_channels))
        self.head = nn.Sequential(
            nn.Linear(encoder_dim + num_actions, hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, num_events),
        )

    @override
    def forward(self, images: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        encoding = F.relu(self.encoder(images))
        return self.head(torch.cat([encoding, F.one_hot(actions, self.num_actions).float()], dim=1))


class SoundFeatureSpace:
    """Where sound clips are compared: running standardisation with one scale per statistic
    family (``env_corr``, ``mod_power``...), each family weighted equally.

    Per-dimension standardisation lets the 189 envelope correlations, which are nearly random
    for noisy 65 ms clips, outweigh loudness and spectral shape: two noise bursts then lie as far
    apart as noise and a tone (measured in docs/aep.md). With equal family weights, the expected
    squared distance between two independent clips is 2 whatever ``dim`` is.
    """

    def __init__(self, feature_names: list[str]) -> None:
        families = [re.sub(r"\[.*", "", name) for name in feature_names]
        self.family_names = list(dict.fromkeys(families))
        self.family = torch.tensor([self.family_names.index(f) for f in families])
        self.standardizer = RunningStandardizer(len(feature_names))

    def update(self, features: np.ndarray) -> None:
        """Add a batch of sound features to the running statistics."""
        self.standardizer.update(features)

    def scale(self) -> torch.Tensor:
        """Per-dimension weight: 1 / (family's pooled std x sqrt(family size x families))."""
        n_families = len(self.family_names)
        sizes = torch.bincount(self.family, minlength=n_families).double()
        pooled_var = (
            torch.zeros(n_families, dtype=torch.float64).index_add_(
                0, self.family, self.standardizer.var
            )
            / sizes
        )
        pooled_std = pooled_var.sqrt().clamp_min(self.standardizer.min_std)
        return 1.0 / (pooled_std * (sizes * n_families).sqrt())[self.family]

    def mean(self) -> torch.Tensor:
        """The features' running mean, as a tensor."""
        return self.standardizer.mean


#: How AEP chooses K, the number of event classes (``event_count``).
EVENT_COUNT_RULES = ("clusters", "silhouette")
#: Clips the silhouette criterion scores (a uniform subsample: its cost grows with the square).
SILHOUETTE_SAMPLE = 2048


def event_classes(
    features: np.ndarray,
    online_clusters: int,
    max_events: int,
    seed: int,
    rule: str = "clusters",
) -> np.ndarray:
    """AEP's event classes: K-means (k-means++) centres of phase 1's clips, ``(K, dim)``.

    ``features`` are in the :class:`SoundFeatureSpace`. K is at most the number of online
    clusters phase 1 opened, ``max_events`` and the number of distinct clips, and at least 2.
    ``rule="clusters"`` takes that bound; ``rule="silhouette"`` the K in [2, bound] whose K-means
    has the largest mean silhouette (on a subsample of :data:`SILHOUETTE_SAMPLE` clips), so that
    one sound is not split into several classes.
    """
    if rule not in EVENT_COUNT_RULES:
        raise ValueError(f"rule must be one of {EVENT_COUNT_RULES}, got '{rule}'")
    distinct = len(np.unique(features.round(4), axis=0))
    bound = max(1, min(max_events, max(2, online_clusters), distinct))

    def fit(k: int, n_init: int = 4) -> KMeans:
        return KMeans(n_clusters=k, init="k-means++", n_init=n_init, random_state=seed).fit(
            features
        )

    if rule == "silhouette" and bound > 2:
        # The search fits each K once; the chosen K is then fitted as the other rule fits.
        rng = np.random.default_rng(seed)
        sample = rng.choice(len(features), min(SILHOUETTE_SAMPLE, len(features)), replace=False)
        scores = {}
        for k in range(2, bound + 1):
            labels = fit(k, n_init=1).labels_[sample]
            if len(np.unique(labels)) > 1:
                scores[k] = silhouette_score(features[sample], labels)
        bound = max(scores, key=scores.get, default=bound)
    return fit(bound).cluster_centers_


class OnlineSoundClusters:
    """Phase 1's online clustering in a :class:`SoundFeatureSpace`, with a bounded reservoir of
    the raw features it has seen (for K-means)."""

    def __init__(
        self,
        feature_names: list[str],
        threshold: float,
        max_clusters: int,
        max_collected: int,
        seed: int,
    ) -> None:
        dim = len(feature_names)
        self.threshold = threshold
        self.max_clusters = max_clusters
        self.max_collected = max_collected
        self.space = SoundFeatureSpace(feature_names)
        self.centres = np.zeros((0, dim), dtype=np.float64)  # raw feature space
        self.counts = np.zeros(0, dtype=np.int64)
        self.collected = np.zeros((0, dim), dtype=np.float32)
        self.seen = 0
        self.steps_since_growth = 0
        self.rng = np.random.default_rng(seed)

    def observe(self, features: np.ndarray) -> np.ndarray:
        """Novelty of each clip in order (distance before it joins), updating the clusters."""
        self.space.update(features)
        scale = self.space.scale().numpy()
        novelty = np.zeros(len(features), dtype=np.float32)
        for i, feature in enumerate(features.astype(np.float64)):
            self.steps_since_growth += 1
            if len(self.centres) == 0:
                self._open(feature)
                continue
            distances = np.linalg.norm((self.centres - feature) * scale, axis=1)
            nearest = int(distances.argmin())
            novelty[i] = distances[nearest]
            if distances[nearest] > self.threshold and len(self.centres) < self.max_clusters:
                self._open(feature)
            else:
                self.counts[nearest] += 1
                self.centres[nearest] += (feature - self.centres[nearest]) / self.counts[nearest]
        self._collect(features)
        return novelty

    def _open(self, feature: np.ndarray) -> None:
        self.centres = np.vstack([self.centres, feature])
        self.counts = np.append(self.counts, 1)
        self.steps_since_growth = 0

    def _collect(self, features: np.ndarray) -> None:
        """Reservoir sampling (Vitter's algorithm R) keeps a uniform sample of all clips seen."""
        room = self.max_collected - len(self.collected)
        if room > 0:
            self.collected = np.concatenate([self.collected, features[:room]])
            self.seen += len(features[:room])
            features = features[room:]
        for feature in features:
            self.seen += 1
            slot = int(self.rng.integers(0, self.seen))
            if slot < self.max_collected:
                self.collected[slot] = feature

    def state_dict(self) -> dict[str, Any]:
        """Centres, counts and the collected reservoir, for a checkpoint."""
        return {
            "standardizer": self.space.standardizer.state_dict(),
            "centres": torch.from_numpy(self.centres.copy()),
            "counts": torch.from_numpy(self.counts.copy()),
            "collected": torch.from_numpy(self.collected.copy()),
            "seen": self.seen,
            "steps_since_growth": self.steps_since_growth,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved."""
        self.space.standardizer.load_state_dict(state["standardizer"])
        self.centres = state["centres"].numpy().copy()
        self.counts = state["counts"].numpy().copy()
        self.collected = state["collected"].numpy().copy()
        self.seen = int(state["seen"])
        self.steps_since_growth = int(state["steps_since_growth"])
        self.rng.bit_generator.state = state["rng"]


@dataclass(frozen=True)
class AEPOptions(NetworkOptions):
    """AEP's options; how the defaults were chosen is in ``docs/aep.md``."""

    collect_steps: int = option(10_000, "phase-1 budget in agent steps (the paper: about 10K)")
    patience_steps: int = option(
        0, "end phase 1 once the clusters stop growing this long (0: never, as the paper)"
    )
    novelty_threshold: float = option(1.2, "distance beyond which a clip opens a new cluster")
    max_clusters: int = option(64, "cap on online clusters")
    max_events: int = option(16, "cap on K, the number of event classes (>= 2)")
    event_count: str = option("clusters", "K: the bound (clusters) or the best silhouette")
    max_collected: int = option(10_240, "clips kept for K-means (a reservoir sample)")
    features: str = option("textures", "sound features: textures or spectrum")
    encoder_dim: int = option(256, "event classifier's encoder features")
    hidden_dim: int = option(256, "event classifier's hidden width")
    learning_rate: float = option(1e-3, "event classifier's Adam step")
    epochs: int = option(1, "classifier passes over each rollout")
    minibatches: int = option(4, "classifier minibatches per pass")

    @override
    def check(self) -> None:
        super().check()
        counts = (
            "collect_steps",
            "max_clusters",
            "max_collected",
            "encoder_dim",
            "hidden_dim",
            "epochs",
            "minibatches",
        )
        for name in counts:
            if getattr(self, name) < 1:
                raise UserError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.patience_steps < 0:
            raise UserError(f"patience_steps must be >= 0 (0: off), got {self.patience_steps}")
        if self.max_events < 2:
            raise UserError(f"max_events must be at least 2, got {self.max_events}")
        self.positive("novelty_threshold", "learning_rate")
        if self.features not in SOUND_FEATURES:
            known = ", ".join(SOUND_FEATURES)
            raise UserError(f"features must be one of {known}, got '{self.features}'")
        if self.event_count not in EVENT_COUNT_RULES:
            known = ", ".join(EVENT_COUNT_RULES)
            raise UserError(f"event_count must be one of {known}, got '{self.event_count}'")


@register("aep")
class AuditoryEventPrediction(IntrinsicReward):
    """The paper's two-phase intrinsic reward; options: :class:`AEPOptions` (``docs/aep.md``)."""

    Options: ClassVar[type[AEPOptions]] = AEPOptions
    uses_sound = True
    #: The name of phase 2's loss in the logged metrics.
    loss_name = "classifier_loss"
    #: Collect phase-1 clips with a uniform random policy (the ``aep-random-collection`` ablation).
    collect_randomly = False
    #: Switch to event prediction after phase 1 (``sound-novelty`` never does).
    predicts_events = True

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        o = self.options
        self.sound_features = BatchSoundFeatures(spec, o.features, device=device)
        self.clusters = OnlineSoundClusters(
            self.sound_features.feature_names,
            o.novelty_threshold,
            o.max_clusters,
            o.max_collected,
            seed,
        )
        self.phase = COLLECT
        self.collected_steps = 0
        self.event_centres = torch.zeros(0)  # in the feature space frozen at the switch
        self.event_mean = torch.zeros(0)
        self.event_scale = torch.zeros(0)
        self.classifier: EventClassifier | None = None
        self.optimizer: torch.optim.Optimizer | None = None
        self.generator = torch.Generator().manual_seed(seed)
        self.examples: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._last: dict[str, float] = {}

    # ------------------------------------------------------------------ the protocol
    @property
    @override
    def random_actions(self) -> bool:
        return self.collect_randomly and self.phase == COLLECT

    @property
    @override
    def reward_stage(self) -> int:
        return self.phase

    @override
    def compute(self, batch: Transitions) -> torch.Tensor:
        features = self.sound_features(batch)
        if self.phase == COLLECT:
            novelty = self.clusters.observe(features.numpy())
            self.collected_steps += len(batch)
            return torch.from_numpy(novelty)
        targets = self._targets(features)
        batch.derived["aep/targets"] = targets
        frames = batch.frames(self.device, FRAME_DTYPES[self.options.precision])
        with torch.no_grad(), autocast(self.device, self.options.precision):
            outputs = self.classifier(frames.all(), batch.actions.to(self.device))
        outputs = outputs.float()
        errors = self._errors(outputs, targets.to(self.device)).cpu()
        self._last = self._rollout_metrics(batch, outputs.cpu(), targets)
        return errors

    @override
    def update(self, batch: Transitions) -> dict[str, float]:
        if self.phase == COLLECT:
            if self.predicts_events and self._saturated():
                self._end_collection()
            return {"clusters": float(len(self.clusters.centres))}
        targets = batch.derived.get("aep/targets")
        if targets is None:  # compute saw this batch in pieces (a per-step loop): label it now
            targets = self._targets(self.sound_features(batch))
        frames = batch.frames(self.device, FRAME_DTYPES[self.options.precision])
        losses = []
        for _ in range(self.options.epochs):
            for index in batch.minibatches(len(batch) // self.options.minibatches, self.generator):
                with autocast(self.device, self.options.precision):
                    outputs = self.classifier(
                        frames.rows(index), batch.actions[index].to(self.device)
                    )
                loss = self._errors(outputs.float(), targets[index].to(self.device)).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                losses.append(loss.item())
        return {self.loss_name: float(np.mean(losses)), **self._last}

    @override
    def metrics(self) -> dict[str, float]:
        """``phase`` after the last update (the rollout that ends phase 1 logs 2);
        ``n_events``: clusters so far in phase 1, then K."""
        n_events = len(self.clusters.centres) if self.phase == COLLECT else len(self.event_centres)
        return {"phase": float(self.phase), "n_events": float(n_events)}

    # --------------------------------------------------------------------- phases
    def _saturated(self) -> bool:
        patience = self.options.patience_steps
        return self.collected_steps >= self.options.collect_steps or (
            patience > 0 and self.clusters.steps_since_growth >= patience
        )

    def _end_collection(self) -> None:
        """Freeze the sound-feature space, define the targets in it, build the predictor.

        Raises :class:`DeafPhaseError` if phase 1's clips hold fewer than two distinct sounds."""
        distinct = len(np.unique(self.clusters.collected.round(4), axis=0))
        if distinct < 2:
            raise DeafPhaseError(
                f"{self.name} heard {distinct} distinct sound(s) in its {self.collected_steps:,} "
                "phase-1 steps (a silent env, or sounds too quiet to tell apart): with fewer than "
                "2 event classes its reward would be 0 for the rest of the run. Check the env's "
                "sound with 'noisy-agents sounds ENV', or raise --reward-option collect_steps"
            )
        space = self.clusters.space
        self.event_mean = space.mean().float()
        self.event_scale = space.scale().float()
        self._define_targets(self._standardise(torch.from_numpy(self.clusters.collected)))
        self._build_classifier(self._num_outputs())
        self.phase = PREDICT
        self.clusters.collected = self.clusters.collected[:0]  # no longer needed

    def _standardise(self, features: torch.Tensor) -> torch.Tensor:
        """Features in the family-weighted space frozen at the end of phase 1."""
        return (features - self.event_mean) * self.event_scale

    # The four methods below are what phase 2 predicts; :class:`SoundRegression` overrides them.
    def _define_targets(self, collected: torch.Tensor) -> None:
        """K-means on the collected clips; its centres are the event classes."""
        centres = event_classes(
            collected.numpy(),
            len(self.clusters.centres),
            self.options.max_events,
            self.seed,
            self.options.event_count,
        )
        self.event_centres = torch.from_numpy(centres).float()

    def _num_outputs(self) -> int:
        return len(self.event_centres)

    def _targets(self, features: torch.Tensor) -> torch.Tensor:
        """The event class of each clip: the nearest K-means centre."""
        return torch.cdist(self._standardise(features), self.event_centres).argmin(dim=1)

    def _errors(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the observed class, per row."""
        return F.cross_entropy(outputs, targets, reduction="none")

    def _rollout_metrics(
        self, batch: Transitions, outputs: torch.Tensor, targets: torch.Tensor
    ) -> dict[str, float]:
        """Accuracy and class frequencies to log; keeps gallery examples."""
        self._keep_examples(batch, targets)
        return {
            "accuracy": (outputs.argmax(1) == targets).float().mean().item(),
            **{f"event_freq_{k}": v for k, v in enumerate(self._frequencies(targets))},
        }

    def _build_classifier(self, num_outputs: int) -> None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.classifier = EventClassifier(
                self.spec.observation_shape[0],
                self.spec.num_actions,
                num_outputs,
                self.options.encoder_dim,
                self.options.hidden_dim,
            ).to(self.device)
        self.optimizer = torch.optim.Adam(
            self.classifier.parameters(), lr=self.options.learning_rate
        )

    def _frequencies(self, labels: torch.Tensor) -> list[float]:
        counts = torch.bincount(labels, minlength=len(self.event_centres)).float()
        return (counts / counts.sum()).tolist()

    def _keep_examples(self, batch: Transitions, labels: torch.Tensor) -> None:
        """A few (frame, clip) pairs per event class for the gallery (not checkpointed)."""
        for event in torch.unique(labels).tolist():
            kept = self.examples.setdefault(event, [])
            for index in torch.nonzero(labels == event).flatten()[: EXAMPLES_PER_EVENT - len(kept)]:
                kept.append(
                    (
                        batch.next_observations[index, -1].numpy().copy(),
                        batch.sounds[index].numpy().copy(),
                    )
                )

    # ------------------------------------------------------------------- artefacts
    def save_artifacts(self, directory: Path) -> None:
        """``events/centres.npy``, ``events/summary.json``, ``events/examples.npz`` and the
        first :data:`CLIPS_PER_EVENT` example clips of each class as
        ``events/clips/event_<class>_<i>.wav`` at the env's sample rate."""
        directory.mkdir(parents=True, exist_ok=True)
        summary = {
            "phase": self.phase,
            "online_clusters": len(self.clusters.centres),
            "collected_steps": self.collected_steps,
            "n_events": len(self.event_centres),
            "sample_rate": self.spec.sample_rate,
        }
        (directory / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if len(self.event_centres):
            np.save(directory / "centres.npy", self.event_centres.numpy())
        if self.examples:
            frames, clips, events = [], [], []
            for event, pairs in sorted(self.examples.items()):
                for frame, clip in pairs:
                    frames.append(frame)
                    clips.append(clip)
                    events.append(event)
            clip_dir = directory / "clips"
            clip_dir.mkdir(exist_ok=True)
            for event, pairs in sorted(self.examples.items()):
                for i, (_, clip) in enumerate(pairs[:CLIPS_PER_EVENT]):
                    pcm = np.round(np.clip(clip, -1.0, 1.0) * 32767).astype(np.int16)
                    wavfile.write(
                        clip_dir / f"event_{event:02d}_{i}.wav", self.spec.sample_rate, pcm
                    )
            np.savez_compressed(
                directory / "examples.npz",
                frames=np.stack(frames),
                clips=np.stack(clips),
                events=np.array(events),
                sample_rate=self.spec.sample_rate,
            )

    # ---------------------------------------------------------------- checkpoints
    @override
    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {
            "phase": self.phase,
            "collected_steps": self.collected_steps,
            "clusters": self.clusters.state_dict(),
            "generator": self.generator.get_state(),
        }
        if self.phase == PREDICT:
            state.update(
                event_centres=self.event_centres,
                event_mean=self.event_mean,
                event_scale=self.event_scale,
                classifier=self.classifier.state_dict(),
                optimizer=self.optimizer.state_dict(),
            )
        return state

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.phase = int(state["phase"])
        self.collected_steps = int(state["collected_steps"])
        self.clusters.load_state_dict(state["clusters"])
        self.generator.set_state(state["generator"])
        if self.phase == PREDICT:
            self.event_centres = state["event_centres"]
            self.event_mean, self.event_scale = state["event_mean"], state["event_scale"]
            self._build_classifier(self._num_outputs())
            self.classifier.load_state_dict(state["classifier"])
            self.optimizer.load_state_dict(state["optimizer"])


@register("aep-random-collection")
class AEPRandomCollection(AuditoryEventPrediction):
    """Ablation: phase 1 collects its clips with a random policy (same budget), then AEP."""

    collect_randomly = True


@register("sound-novelty")
class SoundNovelty(AuditoryEventPrediction):
    """Ablation: the phase-1 cluster-distance reward for the whole run (no phase 2)."""

    predicts_events = False
