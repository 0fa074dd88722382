"""Reading the ``sound_sources`` entry of a run's ``events/summary.json`` (which
:mod:`noisy_agents.rewards.aep.sources` writes) for the markdown and web reports."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from noisy_agents.errors import UserError


@dataclass(frozen=True)
class SoundSources:
    """What made the sounds of a run's event classes, where the env says (Billiard's contacts,
    by kind): the ``sound_sources`` entry of its ``events/summary.json``.

    A class's shares are the fractions of its steps that had each source ("none": no source, so
    the clip holds earlier impacts' tails or silence); a step can have several sources, so a
    class's shares can sum above 1. The phase-2 fields are ``None`` where the run never reached
    phase 2.
    """

    names: tuple[str, ...]  #: each source as shown: ``agent-object``, ..., ``none``
    clips: np.ndarray  #: ``(K,)`` phase 1's clips (those K-means ran on) of each class
    clip_share: np.ndarray  #: ``(K, S)`` the share of a class's phase-1 clips with each source
    steps: np.ndarray | None  #: ``(K,)`` phase 2's steps of each (observed) class
    step_share: np.ndarray | None  #: ``(K, S)`` as ``clip_share``, over phase 2's steps
    reward_share: np.ndarray | None  #: ``(K,)`` phase 2's intrinsic reward earned on each class
    reward_by_source: np.ndarray | None  #: ``(S,)`` ... earned on steps with each source

    @classmethod
    def read(cls, summary: Path) -> SoundSources | None:
        """The entry of the ``summary`` file; ``None`` where it or the entry is missing."""
        if not summary.is_file():
            return None
        try:
            contents = json.loads(summary.read_text())
        except json.JSONDecodeError as error:
            raise UserError(
                f"{summary} is not valid JSON ({error}): restore it with git, or delete it"
            ) from None
        try:
            entry = contents.get("sound_sources")
            if entry is None:
                return None
            names = tuple(
                str(name).removesuffix("_contacts").replace("_", "-") for name in entry["names"]
            )
            one, two = entry["phase_one"], entry.get("phase_two")
            classes = (len(one["clips"]),)
            grid = (*classes, len(names))
            phase_two = (None,) * 4
            if two is not None:
                phase_two = (
                    _shaped(two, "steps", classes, "phase_two"),
                    _shaped(two, "share", grid, "phase_two"),
                    _shaped(two, "reward_share", classes, "phase_two"),
                    _shaped(two, "reward_share_by_source", (len(names),), "phase_two"),
                )
            return cls(
                names,
                _shaped(one, "clips", classes, "phase_one"),
                _shaped(one, "share", grid, "phase_one"),
                *phase_two,
            )
        except KeyError as error:
            raise UserError(f"{summary}: its sound_sources entry has no {error}") from None
        except (TypeError, ValueError, AttributeError) as error:
            raise UserError(f"{summary}: a malformed sound_sources entry ({error})") from None

    def reward_per_step(self) -> np.ndarray | None:
        """``(S,)`` the mean phase-2 reward of a step with each source over that of all phase-2
        steps (its share of the reward over its share of the steps: above 1, the source earns
        more than the average step); NaN where no step had it, ``None`` without a phase 2."""
        if self.steps is None or self.step_share is None or self.reward_by_source is None:
            return None
        steps_with = (self.steps[:, None] * self.step_share).sum(axis=0) / self.steps.sum()
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(steps_with > 0, self.reward_by_source / steps_with, np.nan)


def _shaped(entry: Mapping[str, Any], key: str, shape: tuple[int, ...], phase: str) -> np.ndarray:
    """``entry[key]`` as a float array of ``shape``; a ``ValueError`` that names it otherwise."""
    array = np.asarray(entry[key], dtype=float)
    if array.shape != shape:
        sizes = " x ".join(map(str, array.shape)) or "a number"
        raise ValueError(f"{phase}.{key} is {sizes}, not {' x '.join(map(str, shape))}")
    return array
