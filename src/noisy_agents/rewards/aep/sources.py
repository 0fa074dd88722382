"""What AEP's event classes hear, in an env that says what made each step's sound.

An env names per-step ``info`` counts in ``metadata["sound_sources"]`` (Billiard: its contact
kinds), and every loop records them with the step (``Transitions.sound_sources``). For each event
class, :class:`SourceShares` counts the clips whose step had each source, and over phase 2 it
adds up where the agent's reward came from. This is how one asks whether AEP's classes tell the
agent hitting an object from a ball hitting a cushion, or whether cushion sounds fill them.
"""

from __future__ import annotations

from typing import Any

import torch

#: The column of the steps whose clip no source made (earlier impacts' tails, or silence).
NO_SOURCE = "none"


def tally(
    classes: torch.Tensor, sources: torch.Tensor, weights: torch.Tensor, num_events: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per class, the weights summed over its rows (``(K,)``) and over its rows with each source
    (``(K, L + 1)``, the last column: rows with no source). A row may have several sources, so
    it counts in several columns; rows of -1 (unknown sources) count nowhere."""
    known = (sources >= 0).all(dim=1)
    classes, sources, weights = classes[known], sources[known], weights[known].double()
    present = torch.cat([sources > 0, (sources.sum(dim=1) == 0)[:, None]], dim=1).double()
    total = torch.zeros(num_events, dtype=torch.float64).index_add_(0, classes, weights)
    with_source = torch.zeros((num_events, sources.shape[1] + 1), dtype=torch.float64)
    with_source.index_add_(0, classes, present * weights[:, None])
    return total, with_source


class SourceShares:
    """The sound sources of each event class: in phase 1's clips (those K-means defined the
    classes on), and over phase 2's steps by the class observed, with the reward earned there.

    Args:
        names: the env's sound sources (``EnvSpec.sound_sources``).
        num_events: K.
    """

    def __init__(self, names: tuple[str, ...], num_events: int) -> None:
        self.names = names
        self.phase_one = _zeros(num_events, len(names) + 1)
        self.phase_two_steps = _zeros(num_events, len(names) + 1)
        self.phase_two_reward = _zeros(num_events, len(names) + 1)

    def count_phase_one(self, classes: torch.Tensor, sources: torch.Tensor) -> None:
        """Phase 1's collected clips: their event classes (``(M,)``) and sources
        (``OnlineSoundClusters.collected_sources``, ``(M, L)``)."""
        self.phase_one = tally(classes, sources, torch.ones(len(classes)), len(self.phase_one[0]))

    def observe(self, classes: torch.Tensor, sources: torch.Tensor, rewards: torch.Tensor) -> None:
        """Add phase-2 steps: their observed classes, sources and intrinsic rewards (the
        classifier's errors, before any normalisation)."""
        num_events = len(self.phase_one[0])
        for tallied, weights in (
            (self.phase_two_steps, torch.ones(len(classes))),
            (self.phase_two_reward, rewards),
        ):
            added = tally(classes, sources, weights, num_events)
            for kept, part in zip(tallied, added, strict=True):
                kept.add_(part)

    def summary(self) -> dict[str, Any]:
        """``events/summary.json``'s ``sound_sources``: per class, the share of its clips (and
        of its phase-2 steps) with each source, and the shares of phase 2's reward by class and
        by source (each a share of the whole; a step with two sources counts in both)."""

        def shares(counts: torch.Tensor, whole: torch.Tensor) -> list:
            return (counts / whole.clamp_min(1e-12)).round(decimals=4).tolist()

        clips, clips_with = self.phase_one
        summary: dict[str, Any] = {
            "names": [*self.names, NO_SOURCE],
            "phase_one": {
                "clips": clips.long().tolist(),
                "share": shares(clips_with, clips[:, None]),
            },
        }
        steps, steps_with = self.phase_two_steps
        if steps.sum() > 0:
            reward, reward_with = self.phase_two_reward
            summary["phase_two"] = {
                "steps": steps.long().tolist(),
                "share": shares(steps_with, steps[:, None]),
                "reward_share": shares(reward, reward.sum()),
                "reward_share_by_source": shares(reward_with.sum(dim=0), reward.sum()),
            }
        return summary

    def state_dict(self) -> dict[str, Any]:
        """The tallies, for a checkpoint."""
        return {
            "phase_one": list(self.phase_one),
            "phase_two_steps": list(self.phase_two_steps),
            "phase_two_reward": list(self.phase_two_reward),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved."""
        self.phase_one = tuple(state["phase_one"])
        self.phase_two_steps = tuple(state["phase_two_steps"])
        self.phase_two_reward = tuple(state["phase_two_reward"])


def _zeros(num_events: int, columns: int) -> tuple[torch.Tensor, torch.Tensor]:
    return (
        torch.zeros(num_events, dtype=torch.float64),
        torch.zeros((num_events, columns), dtype=torch.float64),
    )
