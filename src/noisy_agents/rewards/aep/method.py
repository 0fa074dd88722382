"""Auditory Event Prediction (the paper's method) and its ablations, composed of two parts.

Phase 1 (sound clustering, a :class:`~noisy_agents.rewards.aep.clusters.NoveltyCollection`): each
new clip joins online clusters of the clips heard so far, and its reward is its distance to the
nearest centre; the policy acts on that reward, or random actions collect the clips in the
agent's own first steps (scored, with no PPO update on them). Phase 1 ends after
``collect_steps`` (whole rollouts: 10,240 clips at the defaults), or, if ``patience_steps`` is
set, once the number of clusters has not grown for that long. A phase 1 that heard fewer than
two distinct sounds stops the run (:class:`DeafPhaseError`): its event classes would be one, and
the reward zero for the rest of the run.

Phase 2 (a :class:`~noisy_agents.rewards.aep.targets.Target`): a network over the image and
the action predicts the event class of the clip the step produces (K-means classes of phase 1's
clips), or its sound features; the reward is its error, computed before the network trains on
the rollout.

The methods of the family, by the parts :class:`AEPFamily` composes (phase 1; phase 2):

- ``aep``: novelty-driven collection; event classes.
- ``aep-random-collection``: random actions; event classes.
- ``sound-regression``: novelty-driven collection; sound features.
- ``sound-novelty``: novelty-driven collection; none (phase 1 all along).

Each method's options are the options of its parts, no more.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from typing_extensions import override

from noisy_agents.errors import UserError
from noisy_agents.intrinsic.protocol import EnvSpec, IntrinsicReward, Transitions
from noisy_agents.rewards.aep.clusters import CollectionOptions, NoveltyCollection, RandomCollection
from noisy_agents.rewards.aep.regression import SoundFeatureTarget
from noisy_agents.rewards.aep.targets import (
    EventClasses,
    EventClassOptions,
    Target,
    TargetOptions,
)
from noisy_agents.rewards.registry import register
from noisy_agents.rewards.sound import BatchSoundFeatures

COLLECT, PREDICT = 1, 2


class DeafPhaseError(UserError):
    """Phase 1 heard fewer than two distinct sounds: no event classes to predict."""


@dataclass(frozen=True)
class AEPOptions(EventClassOptions, CollectionOptions):
    """The options of ``aep`` and ``aep-random-collection``: phase 1's clustering, phase 2's
    budget, network and event classes; how the defaults were chosen is in ``docs/aep.md``."""


@dataclass(frozen=True)
class SoundRegressionOptions(TargetOptions, CollectionOptions):
    """The options of ``sound-regression``: AEP's, but for the event classes' (``max_events``,
    ``event_count``)."""


class AEPFamily(IntrinsicReward):
    """A two-phase sound reward: a phase-1 :attr:`phase_one` collector, then, if the method has
    one, a phase-2 :attr:`phase_two` target (see the module's table). Subclasses name their
    parts and their :attr:`Options`, which must be exactly the parts' options."""

    Options: ClassVar[type[CollectionOptions]]
    #: Who collects phase 1's clips (the policy on their novelty, or random actions).
    phase_one: ClassVar[type[NoveltyCollection]]
    #: What phase 2 predicts; None: phase 1 never ends.
    phase_two: ClassVar[type[Target] | None]
    uses_sound = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        parts = [cls.phase_one] + ([cls.phase_two] if cls.phase_two else [])
        read = {name for part in parts for name in part.Options.defaults()}
        if not all(issubclass(cls.Options, part.Options) for part in parts) or (
            set(cls.Options.defaults()) != read
        ):
            raise TypeError(f"{cls.__name__}.Options must hold its parts' options and no other")

    @classmethod
    @override
    def saved_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """The options of a saved config.json that this method's parts read: runs saved when
        every method of the family took all of AEP's options hold others, which changed
        nothing and are dropped."""
        unused = set(AEPOptions.defaults()) - set(cls.Options.defaults())
        return {key: value for key, value in options.items() if key not in unused}

    def __init__(self, spec: EnvSpec, device: torch.device, seed: int = 0, **options: Any) -> None:
        super().__init__(spec, device, seed, **options)
        self.sound_features = BatchSoundFeatures(spec, self.options.features, device=device)
        self.collector = self.phase_one(
            self.sound_features.feature_names, self.options, seed, len(spec.sound_sources)
        )
        self.phase = COLLECT
        #: The module's minibatch order (phase 2's), checkpointed with it.
        self.generator = torch.Generator().manual_seed(seed)
        self.target = (
            self.phase_two(spec, device, seed, self.options, self.generator)
            if self.phase_two
            else None
        )

    @property
    def collected_steps(self) -> int:
        """Agent steps phase 1 has heard."""
        return self.collector.steps

    # ------------------------------------------------------------------ the protocol
    @property
    @override
    def acting_randomly(self) -> bool:
        return self.collector.random_policy and self.phase == COLLECT

    @property
    @override
    def reward_stage(self) -> int:
        return self.phase

    @override
    def compute(self, batch: Transitions) -> torch.Tensor:
        features = self.sound_features(batch)
        if self.phase == COLLECT:
            return self.collector.observe(features, batch.sound_sources)
        return self.target.compute(batch, features)

    @override
    def update(self, batch: Transitions) -> dict[str, float]:
        if self.phase == COLLECT:
            if self.target is not None and self._saturated():
                self._end_collection()
            return {"clusters": float(len(self.collector.clusters.centres))}
        return self.target.update(batch, self.sound_features(batch))

    @override
    def metrics(self) -> dict[str, float]:
        """``phase`` after the last update (the rollout that ends phase 1 logs 2);
        ``n_events``: clusters so far in phase 1, then K (0 for the regression target)."""
        if self.phase == COLLECT:
            n_events = len(self.collector.clusters.centres)
        else:
            n_events = self.target.num_events
        return {"phase": float(self.phase), "n_events": float(n_events)}

    # --------------------------------------------------------------------- phases
    def _saturated(self) -> bool:
        options = self.target.options
        patience = options.patience_steps
        return self.collected_steps >= options.collect_steps or (
            patience > 0 and self.collector.clusters.steps_since_growth >= patience
        )

    def _end_collection(self) -> None:
        """Hand phase 1's clusters to the target, which freezes their feature space and defines
        its targets there. Raises :class:`DeafPhaseError` if the clips hold fewer than two
        distinct sounds."""
        clusters = self.collector.clusters
        distinct = len(np.unique(clusters.collected.round(4), axis=0))
        if distinct < 2:
            raise DeafPhaseError(
                f"{self.name} heard {distinct} distinct sound(s) in its {self.collected_steps:,} "
                "phase-1 steps (a silent env, or sounds too quiet to tell apart): with fewer than "
                "2 event classes its reward would be 0 for the rest of the run. Check the env's "
                "sound with 'noisy-agents sounds ENV', or raise --reward-option collect_steps"
            )
        self.target.start(clusters)
        self.phase = PREDICT
        clusters.collected = clusters.collected[:0]  # no longer needed

    # ------------------------------------------------------------------- artefacts
    @override
    def save_artifacts(self, directory: Path) -> None:
        """``events/summary.json``, and the target's results (AEP's: ``events/centres.npy``,
        ``events/examples.npz`` and example clips as ``events/clips/event_<class>_<i>.wav``)."""
        directory.mkdir(parents=True, exist_ok=True)
        summary = {
            "phase": self.phase,
            "online_clusters": len(self.collector.clusters.centres),
            "collected_steps": self.collected_steps,
            "n_events": self.target.num_events if self.target else 0,
            "sample_rate": self.spec.sample_rate,
            **(self.target.summary() if self.target is not None else {}),
        }
        (directory / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if self.target is not None:
            self.target.save_artifacts(directory)

    # ---------------------------------------------------------------- checkpoints
    @override
    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {
            "phase": self.phase,
            "collected_steps": self.collected_steps,
            "clusters": self.collector.clusters.state_dict(),
            "generator": self.generator.get_state(),
        }
        if self.phase == PREDICT:
            state.update(self.target.state_dict())
        return state

    @override
    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.phase = int(state["phase"])
        self.collector.steps = int(state["collected_steps"])
        self.collector.clusters.load_state_dict(state["clusters"])
        self.generator.set_state(state["generator"])
        if self.phase == PREDICT:
            self.target.load_state_dict(state)


@register("aep")
class AuditoryEventPrediction(AEPFamily):
    """The paper's method: novelty-driven phase 1, then event-class prediction
    (:class:`AEPOptions`, ``docs/aep.md``)."""

    Options = AEPOptions
    phase_one = NoveltyCollection
    phase_two = EventClasses


@register("aep-random-collection")
class AEPRandomCollection(AEPFamily):
    """Ablation: phase 1's clips collected by random actions inside the budget (no PPO update),
    then AEP's phase 2 from the same step, with the same updates."""

    Options = AEPOptions
    phase_one = RandomCollection
    phase_two = EventClasses


@register("sound-regression")
class SoundRegression(AEPFamily):
    """Ablation: AEP's phase 1, then phase 2 regresses the clip's sound features
    (:class:`~noisy_agents.rewards.aep.regression.SoundFeatureTarget`)."""

    Options = SoundRegressionOptions
    phase_one = NoveltyCollection
    phase_two = SoundFeatureTarget


@register("sound-novelty")
class SoundNovelty(AEPFamily):
    """Ablation: phase 1's cluster-distance reward for the whole run (no phase 2)."""

    Options = CollectionOptions
    phase_one = NoveltyCollection
    phase_two = None
