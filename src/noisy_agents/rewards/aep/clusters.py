"""Phase 1 of AEP and its ablations: online clusters of the clips heard, and who collects them.

Each clip's sound features, standardised by running statistics (:class:`SoundFeatureSpace`), are
compared with online cluster centres; its novelty is the distance to the nearest one
(``min_i ||phi - c_i||``). A clip farther than ``novelty_threshold`` from every centre opens a new
cluster, otherwise it moves its nearest centre. A reservoir keeps a uniform sample of the clips
for phase 2 to define its targets on.

A :class:`NoveltyCollection` holds the clusters: the policy acts and learns from their novelty
(AEP's phase 1), or, as a :class:`RandomCollection`, uniformly random actions collect the clips
in the agent's first steps, with no policy update (the ``aep-random-collection`` ablation).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from typing_extensions import override

from noisy_agents.audio import SOUND_FEATURES
from noisy_agents.errors import UserError
from noisy_agents.intrinsic.options import RewardOptions, option
from noisy_agents.nn import RunningStandardizer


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

    def standardise(self, features: torch.Tensor) -> torch.Tensor:
        """``features`` in the space as it stands now, in float32 (phase 2 freezes the same
        mean and scale: :meth:`~noisy_agents.rewards.aep.targets.Target.start`)."""
        return (features - self.mean().float()) * self.scale().float()


class OnlineSoundClusters:
    """Phase 1's online clustering in a :class:`SoundFeatureSpace`, with a bounded reservoir of
    the raw features it has seen (for K-means), and beside each what made its sound where the
    env says (``source_count`` counts per clip; a row of -1 where the loop did not say)."""

    def __init__(
        self,
        feature_names: list[str],
        threshold: float,
        max_clusters: int,
        max_collected: int,
        seed: int,
        source_count: int = 0,
    ) -> None:
        dim = len(feature_names)
        self.threshold = threshold
        self.max_clusters = max_clusters
        self.max_collected = max_collected
        self.space = SoundFeatureSpace(feature_names)
        self.centres = np.zeros((0, dim), dtype=np.float64)  # raw feature space
        self.counts = np.zeros(0, dtype=np.int64)
        self.collected = np.zeros((0, dim), dtype=np.float32)
        self.collected_sources = np.zeros((0, source_count), dtype=np.int16)
        self.seen = 0
        self.steps_since_growth = 0
        self.rng = np.random.default_rng(seed)

    def observe(self, features: np.ndarray, sources: np.ndarray | None = None) -> np.ndarray:
        """Novelty of each clip in order (distance before it joins), updating the clusters;
        ``sources``: what made each clip's sound, kept with the clips collected."""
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
        if sources is None:
            sources = np.full((len(features), self.collected_sources.shape[1]), -1, np.int16)
        self._collect(features, sources)
        return novelty

    def _open(self, feature: np.ndarray) -> None:
        self.centres = np.vstack([self.centres, feature])
        self.counts = np.append(self.counts, 1)
        self.steps_since_growth = 0

    def _collect(self, features: np.ndarray, sources: np.ndarray) -> None:
        """Reservoir sampling (Vitter's algorithm R) keeps a uniform sample of all clips seen."""
        room = self.max_collected - len(self.collected)
        if room > 0:
            self.collected = np.concatenate([self.collected, features[:room]])
            self.collected_sources = np.concatenate([self.collected_sources, sources[:room]])
            self.seen += len(features[:room])
            features, sources = features[room:], sources[room:]
        for feature, source in zip(features, sources, strict=True):
            self.seen += 1
            slot = int(self.rng.integers(0, self.seen))
            if slot < self.max_collected:
                self.collected[slot] = feature
                self.collected_sources[slot] = source

    def state_dict(self) -> dict[str, Any]:
        """Centres, counts and the collected reservoir, for a checkpoint."""
        return {
            "standardizer": self.space.standardizer.state_dict(),
            "centres": torch.from_numpy(self.centres.copy()),
            "counts": torch.from_numpy(self.counts.copy()),
            "collected": torch.from_numpy(self.collected.copy()),
            "collected_sources": torch.from_numpy(self.collected_sources.copy()),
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
        # Checkpoints from before sources were kept: their clips' sources are unknown.
        unknown = torch.full((len(self.collected), self.collected_sources.shape[1]), -1)
        sources = state.get("collected_sources", unknown.to(torch.int16))
        self.collected_sources = sources.numpy().copy()
        self.seen = int(state["seen"])
        self.steps_since_growth = int(state["steps_since_growth"])
        self.rng.bit_generator.state = state["rng"]


@dataclass(frozen=True)
class CollectionOptions(RewardOptions):
    """What phase 1 hears and how it clusters it (every method of the AEP family)."""

    novelty_threshold: float = option(1.2, "distance beyond which a clip opens a new cluster")
    max_clusters: int = option(64, "cap on online clusters")
    max_collected: int = option(10_240, "clips kept for K-means (a reservoir sample)")
    features: str = option("textures", "sound features: textures or spectrum")

    @override
    def check(self) -> None:
        super().check()
        for name in ("max_clusters", "max_collected"):
            if getattr(self, name) < 1:
                raise UserError(f"{name} must be a positive integer, got {getattr(self, name)}")
        self.positive("novelty_threshold")
        if self.features not in SOUND_FEATURES:
            known = ", ".join(SOUND_FEATURES)
            raise UserError(f"features must be one of {known}, got '{self.features}'")


class NoveltyCollection:
    """Phase 1, novelty-driven: the policy acts, every clip joins the online clusters, and the
    reward is its novelty (AEP's phase 1, and all of ``sound-novelty``)."""

    Options: ClassVar[type[CollectionOptions]] = CollectionOptions
    #: Whether the agent acts uniformly at random (and learns nothing) while collecting.
    random_policy: ClassVar[bool] = False

    def __init__(
        self,
        feature_names: list[str],
        options: CollectionOptions,
        seed: int,
        source_count: int = 0,
    ) -> None:
        self.clusters = OnlineSoundClusters(
            feature_names,
            options.novelty_threshold,
            options.max_clusters,
            options.max_collected,
            seed,
            source_count,
        )
        #: Agent steps heard so far.
        self.steps = 0

    def observe(self, features: torch.Tensor, sources: torch.Tensor | None = None) -> torch.Tensor:
        """The novelty of each clip (float32 ``(N,)``), after which it joins the clusters;
        ``sources``: what made each clip's sound (``Transitions.sound_sources``), if known."""
        novelty = self.clusters.observe(
            features.numpy(), None if sources is None else sources.numpy()
        )
        self.steps += len(features)
        return torch.from_numpy(novelty)


class RandomCollection(NoveltyCollection):
    """Phase 1 by uniformly random actions, inside the budget, clustered as AEP clusters them
    (the ``aep-random-collection`` ablation: the same steps counted, no PPO update in phase 1,
    phase 2 from the same step as AEP's)."""

    random_policy = True
