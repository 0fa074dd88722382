"""Phase 2 of AEP and its ablations: a network predicts something of the clip a step produces.

At the end of phase 1 the sound-feature space of the online clusters is frozen and a
:class:`Target` defines what to predict in it from phase 1's clips. An :class:`EventClassifier`
(a 3-layer CNN encoder of the image and a 2-layer MLP over [encoding, one-hot action]) predicts
it from ``s_t`` and ``a_t``; the reward is its error, computed before the network trains on the
rollout. :class:`EventClasses` is AEP's target: K-means (k-means++) on phase 1's clips defines
the event classes, and the error is the cross-entropy of the observed class.
(``rewards/aep/regression.py`` has the other target, the sound features themselves.)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from torch import nn
from typing_extensions import override

from noisy_agents.audio.wav import write_wav
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import NetworkOptions, option
from noisy_agents.intrinsic.protocol import EnvSpec, Transitions
from noisy_agents.nn import FRAME_DTYPES, ConvEncoder, autocast, train_minibatches
from noisy_agents.rewards.aep.clusters import OnlineSoundClusters
from noisy_agents.rewards.aep.sources import SourceShares

EXAMPLES_PER_EVENT = 6
#: Example clips per event class kept as WAV files (``events/clips/``), small enough to commit
#: with a run (16-bit PCM: about 4 KB a clip) and to play in any browser.
CLIPS_PER_EVENT = 3
#: Half the widths of the policy's torso: a third of its cost, so AEP trains at >= 0.85 x PPO's
#: speed (docs/aep.md has the measurements).
ENCODER_CHANNELS = (16, 32, 32)
#: Where a batch keeps the targets ``compute`` labelled, for ``update`` to train on.
TARGETS_KEY = "aep/targets"


class EventClassifier(nn.Module):
    """Image encoder + 2-layer MLP over [encoding, one-hot action] -> one output per event class
    (or per sound feature, for the regression target)."""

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


@dataclass(frozen=True)
class TargetOptions(NetworkOptions):
    """When phase 1 ends, and how phase 2's network is built and trained (every target)."""

    collect_steps: int = option(10_000, "phase-1 budget in agent steps (the paper: about 10K)")
    patience_steps: int = option(
        0, "end phase 1 once the clusters stop growing this long (0: never, as the paper)"
    )
    encoder_dim: int = option(256, "phase-2 network's encoder features")
    hidden_dim: int = option(256, "phase-2 network's hidden width")
    learning_rate: float = option(1e-3, "phase-2 network's Adam step")
    epochs: int = option(1, "phase-2 network's passes over each rollout")
    minibatches: int = option(4, "phase-2 network's minibatches per pass")

    @override
    def check(self) -> None:
        super().check()
        for name in ("collect_steps", "encoder_dim", "hidden_dim", "epochs", "minibatches"):
            if getattr(self, name) < 1:
                raise UserError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.patience_steps < 0:
            raise UserError(f"patience_steps must be >= 0 (0: off), got {self.patience_steps}")
        self.positive("learning_rate")


class Target(ABC):
    """What phase 2 predicts of the clip a step produces, and the network that predicts it.

    :meth:`start` freezes the online clusters' feature space (``event_mean``, ``event_scale``),
    defines the targets on phase 1's clips there and builds the network. Then, per rollout,
    :meth:`compute` gives the network's error on each transition and :meth:`update` trains it on
    them. Subclasses say what a clip's target is and how an error is measured.
    """

    Options: ClassVar[type[TargetOptions]] = TargetOptions
    #: The name of the network's loss in the logged metrics.
    loss_name: ClassVar[str]

    def __init__(
        self,
        spec: EnvSpec,
        device: torch.device,
        seed: int,
        options: TargetOptions,
        generator: torch.Generator,
    ) -> None:
        self.spec = spec
        self.device = device
        self.seed = seed
        self.options = options
        self.generator = generator  # draws the minibatches
        #: The event classes' centres in the frozen space (none for a target without classes).
        self.event_centres = torch.zeros(0)
        self.event_mean = torch.zeros(0)
        self.event_scale = torch.zeros(0)
        self.classifier: EventClassifier | None = None
        self.optimizer: torch.optim.Optimizer | None = None
        self._last: dict[str, float] = {}

    @property
    def num_events(self) -> int:
        """K, the number of event classes (0 for a target without classes)."""
        return len(self.event_centres)

    def start(self, clusters: OnlineSoundClusters) -> None:
        """Freeze the clusters' feature space, define the targets in it, build the network."""
        self.event_mean = clusters.space.mean().float()
        self.event_scale = clusters.space.scale().float()
        collected = self.standardise(torch.from_numpy(clusters.collected))
        self._define(collected, len(clusters.centres))
        self._build_classifier()

    def standardise(self, features: torch.Tensor) -> torch.Tensor:
        """Features in the family-weighted space frozen at the end of phase 1."""
        return (features - self.event_mean) * self.event_scale

    def compute(self, batch: Transitions, features: torch.Tensor) -> torch.Tensor:
        """The network's error on each transition (float32 ``(N,)``), before it trains."""
        targets = self._targets(self.standardise(features))
        batch.derived[TARGETS_KEY] = targets
        frames = batch.frames(self.device, FRAME_DTYPES[self.options.precision])
        with torch.no_grad(), autocast(self.device, self.options.precision):
            outputs = self.classifier(frames.all(), batch.actions.to(self.device))
        outputs = outputs.float()
        errors = self._errors(outputs, targets.to(self.device)).cpu()
        self._last = self._rollout_metrics(batch, outputs.cpu(), targets, errors)
        return errors

    def update(self, batch: Transitions, features: torch.Tensor) -> dict[str, float]:
        """Train the network on ``batch``; its mean loss and the last rollout's metrics."""
        targets = batch.derived.get(TARGETS_KEY)
        if targets is None:  # compute saw this batch in pieces (a per-step loop): label it now
            targets = self._targets(self.standardise(features))
        frames = batch.frames(self.device, FRAME_DTYPES[self.options.precision])

        def minibatches() -> list[torch.Tensor]:
            return batch.minibatches(len(batch) // self.options.minibatches, self.generator)

        def losses(index: torch.Tensor) -> dict[str, torch.Tensor]:
            with autocast(self.device, self.options.precision):
                outputs = self.classifier(frames.rows(index), batch.actions[index].to(self.device))
            loss = self._errors(outputs.float(), targets[index].to(self.device)).mean()
            return {self.loss_name: loss}

        history = train_minibatches(self.optimizer, self.options.epochs, minibatches, losses)
        # The steps' float32 losses averaged in float64 (the baselines average theirs in float32
        # on the device: the two differ in the last bits, and each module's logged loss is its own).
        loss = float(np.mean(history[self.loss_name].cpu().numpy().astype(np.float64)))
        return {self.loss_name: loss, **self._last}

    def save_artifacts(self, directory: Path) -> None:  # noqa: B027 - most targets have none
        """Write the target's human-facing results under the run's ``events/``."""

    def summary(self) -> dict[str, Any]:
        """Entries of the run's ``events/summary.json`` (none by default)."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """The frozen space, the targets, the network and its optimiser."""
        return {
            "event_centres": self.event_centres,
            "event_mean": self.event_mean,
            "event_scale": self.event_scale,
            "classifier": self.classifier.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved."""
        self.event_centres = state["event_centres"]
        self.event_mean, self.event_scale = state["event_mean"], state["event_scale"]
        self._build_classifier()
        self.classifier.load_state_dict(state["classifier"])
        self.optimizer.load_state_dict(state["optimizer"])

    def _build_classifier(self) -> None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.classifier = EventClassifier(
                self.spec.observation_shape[0],
                self.spec.num_actions,
                self._num_outputs(),
                self.options.encoder_dim,
                self.options.hidden_dim,
            ).to(self.device)
        self.optimizer = torch.optim.Adam(
            self.classifier.parameters(), lr=self.options.learning_rate
        )

    # What a target defines.
    def _define(self, collected: torch.Tensor, online_clusters: int) -> None:  # noqa: B027
        """Define the targets on phase 1's ``collected`` clips (in the frozen space), if they
        need defining."""

    @abstractmethod
    def _num_outputs(self) -> int:
        """The network's outputs: one per class, or per feature."""

    @abstractmethod
    def _targets(self, features: torch.Tensor) -> torch.Tensor:
        """The target of each clip, from its features in the frozen space."""

    @abstractmethod
    def _errors(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The error of each row's prediction: its reward, and its loss."""

    def _rollout_metrics(
        self,
        batch: Transitions,
        outputs: torch.Tensor,
        targets: torch.Tensor,
        errors: torch.Tensor,
    ) -> dict[str, float]:
        """Scalars to log of a rollout's predictions and their ``errors`` (none by default)."""
        return {}


def nearest_event(features: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Each clip's event class: the index of its nearest centre (both in the frozen space)."""
    return torch.cdist(features, centres).argmin(dim=1)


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

    ``features`` are in the :class:`~noisy_agents.rewards.aep.clusters.SoundFeatureSpace`. K
    is at most the number of online clusters phase 1 opened, ``max_events`` and the number of
    distinct clips, and at least 2. ``rule="clusters"`` takes that bound; ``rule="silhouette"``
    the K in [2, bound] whose K-means has the largest mean silhouette (on a subsample of
    :data:`SILHOUETTE_SAMPLE` clips), so that one sound is not split into several classes.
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


@dataclass(frozen=True)
class EventClassOptions(TargetOptions):
    """AEP's phase 2: how many event classes K-means defines."""

    max_events: int = option(16, "cap on K, the number of event classes (>= 2)")
    event_count: str = option("clusters", "K: the bound (clusters) or the best silhouette")

    @override
    def check(self) -> None:
        super().check()
        if self.max_events < 2:
            raise UserError(f"max_events must be at least 2, got {self.max_events}")
        if self.event_count not in EVENT_COUNT_RULES:
            known = ", ".join(EVENT_COUNT_RULES)
            raise UserError(f"event_count must be one of {known}, got '{self.event_count}'")


class EventClasses(Target):
    """AEP's target: the event class of the clip, the nearest of the K-means centres
    (:func:`event_classes`) of phase 1's clips; the error is the cross-entropy of the observed
    class. Logged: ``accuracy`` and ``event_freq_<k>``; a few (frame, clip) pairs per class are
    kept for the gallery."""

    Options = EventClassOptions
    loss_name = "classifier_loss"
    options: EventClassOptions

    def __init__(
        self,
        spec: EnvSpec,
        device: torch.device,
        seed: int,
        options: EventClassOptions,
        generator: torch.Generator,
    ) -> None:
        super().__init__(spec, device, seed, options, generator)
        self.examples: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        #: What made the sounds of each class, where the env says (Billiard's contacts).
        self.sources: SourceShares | None = None

    @override
    def start(self, clusters: OnlineSoundClusters) -> None:
        """AEP's start; then, where the env says what made each sound, the sources of each
        class's collected clips."""
        super().start(clusters)
        if self.spec.sound_sources:
            self.sources = SourceShares(self.spec.sound_sources, self.num_events)
            collected = self.standardise(torch.from_numpy(clusters.collected))
            self.sources.count_phase_one(
                self._targets(collected), torch.from_numpy(clusters.collected_sources)
            )

    @override
    def _define(self, collected: torch.Tensor, online_clusters: int) -> None:
        """K-means on the collected clips; its centres are the event classes."""
        centres = event_classes(
            collected.numpy(),
            online_clusters,
            self.options.max_events,
            self.seed,
            self.options.event_count,
        )
        self.event_centres = torch.from_numpy(centres).float()

    @override
    def _num_outputs(self) -> int:
        return self.num_events

    @override
    def _targets(self, features: torch.Tensor) -> torch.Tensor:
        return nearest_event(features, self.event_centres)

    @override
    def _errors(self, outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return F.cross_entropy(outputs, targets, reduction="none")

    @override
    def _rollout_metrics(
        self,
        batch: Transitions,
        outputs: torch.Tensor,
        targets: torch.Tensor,
        errors: torch.Tensor,
    ) -> dict[str, float]:
        """Accuracy and class frequencies to log; keeps gallery examples, and tallies the
        reward by class and sound source."""
        self._keep_examples(batch, targets)
        if self.sources is not None and batch.sound_sources is not None:
            self.sources.observe(targets, batch.sound_sources, errors)
        counts = torch.bincount(targets, minlength=self.num_events).float()
        frequencies = (counts / counts.sum()).tolist()
        return {
            "accuracy": (outputs.argmax(1) == targets).float().mean().item(),
            **{f"event_freq_{k}": v for k, v in enumerate(frequencies)},
        }

    @override
    def summary(self) -> dict[str, Any]:
        """``sound_sources``, where the env says what made each sound
        (:meth:`SourceShares.summary`)."""
        return {"sound_sources": self.sources.summary()} if self.sources is not None else {}

    @override
    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        if self.sources is not None:
            state["sound_sources"] = self.sources.state_dict()
        return state

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if self.spec.sound_sources and "sound_sources" in state:
            self.sources = SourceShares(self.spec.sound_sources, self.num_events)
            self.sources.load_state_dict(state["sound_sources"])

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

    @override
    def save_artifacts(self, directory: Path) -> None:
        """``centres.npy``; ``examples.npz`` (every kept example's frame, clip and class); the
        first :data:`CLIPS_PER_EVENT` example clips of each class as
        ``clips/event_<class>_<i>.wav`` at the env's sample rate; and ``frames.npz``, the frames
        of the steps that made those clips, in their order (``frames``, ``events``).

        ``examples.npz`` is too large to commit with a run; ``frames.npz`` is small enough, so
        that the web report of a fresh checkout's record shows each class's frames too."""
        if self.num_events:
            np.save(directory / "centres.npy", self.event_centres.numpy())
        if not self.examples:
            return
        frames, clips, events = [], [], []
        clip_dir = directory / "clips"
        clip_dir.mkdir(exist_ok=True)
        for event, pairs in sorted(self.examples.items()):
            for i, (frame, clip) in enumerate(pairs):
                if i < CLIPS_PER_EVENT:
                    write_wav(clip_dir / f"event_{event:02d}_{i}.wav", clip, self.spec.sample_rate)
                frames.append(frame)
                clips.append(clip)
                events.append(event)
        np.savez_compressed(
            directory / "examples.npz",
            frames=np.stack(frames),
            clips=np.stack(clips),
            events=np.array(events),
            sample_rate=self.spec.sample_rate,
        )
        write_heard_frames(directory, np.stack(frames), np.array(events))


def write_heard_frames(directory: Path, frames: np.ndarray, events: np.ndarray) -> None:
    """``directory/frames.npz``: of the examples (``frames`` and ``events`` in
    ``examples.npz``'s order), the frames of each class's first :data:`CLIPS_PER_EVENT`, whose
    clips are kept as WAV files (``frames``, ``events``). Also makes it for a run saved before
    ``frames.npz`` was, from its ``examples.npz``."""
    rank = np.array([np.sum(events[:i] == event) for i, event in enumerate(events)], dtype=int)
    heard = rank < CLIPS_PER_EVENT
    np.savez_compressed(directory / "frames.npz", frames=frames[heard], events=events[heard])
